"""A user's plugin module: a new mixing operator and a new score network, registered
by name and selected from YAML with ``plugins: [plugin_example]`` (docs/models.md)."""

import torch
from torch import nn

from gmnn.models.registries import MIXERS, SCORING


@MIXERS.register("mean_mixer")
class MeanMixer(nn.Module):
    """Average of a linear map of the k nearest neighbours' features."""

    def __init__(self, channels, levels, k=None, **kwargs):  # kwargs: weights, share_planes, norm, ...
        super().__init__()
        self.k_max = int(k or max(levels))       # neighbours read from the stage's kNN map
        self.lin = nn.Linear(channels, channels)

    def forward(self, x, nbrs):
        idx = nbrs.level(self.k_max)              # [N, k], sorted, self first
        n, k = idx.shape
        return self.lin(x).index_select(0, idx.reshape(-1)).view(n, k, -1).mean(1)


@SCORING.register("distance_score")
class DistanceScore(nn.Module):
    """Scores that only look at distances: s = -a_h * |e_i - e_j|^2 (one learned a per head)."""

    def __init__(self, channels, heads, **kwargs):
        super().__init__()
        self.a = nn.Parameter(torch.ones(heads))

    def prepare(self, x_src, x_dst, nbrs):
        return None

    def forward(self, prep, nbrs, rows, k):
        d2 = nbrs.rel[rows, :k].pow(2).sum(-1)     # [n, k]
        return -self.a.view(-1, 1, 1) * d2.unsqueeze(0) * 100.0   # [heads, n, k]
