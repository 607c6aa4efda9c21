"""The mixer of the ``gtnn`` variant (conf/model/gtnn.yaml): a graph transformer layer
(PyG ``PointTransformerConv``, vector attention).

Blocks use the registered mixer ``point_transformer`` at k = 16 (edge_index built
from the stage's ``gmnn.ops.knn`` map); down is FPS + kNN + max-pool
(``maxpool``); up is kNN interpolation with k = 3 (``interpolate``).
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
from torch import nn

from gmnn.models.layers import check_channels, make_norm
from gmnn.models.neighbourhood import Neighbourhood
from gmnn.models.registries import MIXERS


def knn_edge_index(nbrs: Neighbourhood, k: int) -> torch.Tensor:
    """edge_index [2, E] (source = neighbour, target = query) of the first k neighbours,
    padded slots dropped; cached on the neighbourhood."""
    key = ("edge_index", k)
    if key not in nbrs.cache:
        idx = nbrs.level(k)
        valid = nbrs.valid[:, :k]
        dst = torch.arange(idx.shape[0], device=idx.device).unsqueeze(1).expand_as(idx)
        nbrs.cache[key] = torch.stack([idx[valid], dst[valid]])
    return nbrs.cache[key]


@MIXERS.register("point_transformer")
class PointTransformerMixer(nn.Module):
    """Vector self-attention over the k nearest neighbours (``torch_geometric.nn.PointTransformerConv``).

    pos_nn: Linear(3, C) - norm - ReLU - Linear(C, C); attn_nn: Linear(C, C/s) - norm - ReLU -
    Linear(C/s, C) with s = share_planes (the attention MLP at reduced width).
    Self loops come from kNN (a node is its own first neighbour).
    """

    def __init__(self, channels: int, levels: Sequence[int] = (16,), share_planes: int = 8, norm: str = "batch",
                 k: Optional[int] = None):
        super().__init__()
        from torch_geometric.nn import PointTransformerConv

        self.k = check_channels("k", k) if k is not None else max(levels)
        mid = max(1, channels // check_channels("share_planes", share_planes))
        pos_nn = nn.Sequential(nn.Linear(3, channels), make_norm(norm, channels), nn.ReLU(inplace=True),
                               nn.Linear(channels, channels))
        attn_nn = nn.Sequential(nn.Linear(channels, mid), make_norm(norm, mid), nn.ReLU(inplace=True),
                                nn.Linear(mid, channels))
        self.conv = PointTransformerConv(channels, channels, pos_nn=pos_nn, attn_nn=attn_nn, add_self_loops=False)

    @property
    def k_max(self) -> int:
        return self.k

    def forward(self, x: torch.Tensor, nbrs: Neighbourhood) -> torch.Tensor:
        return self.conv(x, nbrs.pos, knn_edge_index(nbrs, self.k))
