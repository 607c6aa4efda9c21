"""Transitions between resolutions, each in a small registry of its own.

Down contract: ``Down(in_channels, out_channels, levels, ...its own arguments)`` with ``k_max``
(neighbours it reads from the fine stage's kNN map) and
``forward(x, nbrs_fine) -> (x_coarse, down)``, ``down`` the
:class:`Neighbourhood` of the kept nodes among the fine nodes (the index map
it used; its ``pos``/``batch`` are the coarse graph's).

Of the backbone's shared ``weights``, ``share_planes``, ``learnable_weights`` (down only),
``norm`` (node-wise units) and ``mix_norm`` (units on aggregated or coarse features) each
gets those its signature names (gmnn.models.nodes); the node's keys are checked against it.

Up contract: ``Up(coarse_channels, fine_channels, levels, ...its own arguments)`` with
``forward(x_coarse, x_skip, down, nbrs_fine) -> x_fine``.
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
from torch import nn

from gmnn import ops
from gmnn.models.layers import EdgeNorm, LinearUnit, check_channels, heads_for, make_norm
from gmnn.models.levels import LevelWeights
from gmnn.models.mixers import IntraSet, InverseMixing
from gmnn.models.neighbourhood import Neighbourhood
from gmnn.models.registries import DOWN, UP  # noqa: F401  (their home; re-exported here)


class _Sampling(nn.Module):
    def __init__(self, ratio: float, sampler: str, sampler_backend: str):
        super().__init__()
        self.ratio = ops.check_ratio(ratio)
        if not isinstance(sampler, str) or not sampler:
            raise ValueError(f"sampler: expected a sampler name such as 'fps', got {sampler!r}")
        if sampler != "fps":
            ops.SAMPLERS.get(sampler)  # unknown: raises now, listing the registered samplers
        self.sampler, self.sampler_backend = sampler, sampler_backend

    def keep(self, nbrs: Neighbourhood) -> torch.Tensor:
        return ops.sample(nbrs.pos, self.ratio, nbrs.batch, self.sampler, self.sampler_backend)


@DOWN.register("mix")
class MixDown(_Sampling):
    """Sampler (FPS, ratio 1/4) + the mixer's scoring and aggregation, fine -> kept nodes.

    The kept nodes' neighbours at the levels are rows of the fine stage's kNN
    map (no new query); the map is returned for the matching transition up.
    """

    def __init__(self, in_channels: int, out_channels: int, levels: Sequence[int],
                 weights: Optional[Sequence[float]] = None, ratio: float = 0.25, sampler: str = "fps",
                 sampler_backend: str = "auto", norm: str = "batch", share_planes: int = 8, score: str = "ccm",
                 score_args: Optional[dict] = None, learnable_weights: bool = False, impl: str = "fused",
                 mask_padding: bool = True, chunk_edges: int = 16384, aggregation: str = "auto",
                 mix_norm: str = "layer", value_pos: bool = False):
        super().__init__(ratio, sampler, sampler_backend)
        self.pre = LinearUnit(in_channels, out_channels, norm)
        self.agg = IntraSet(out_channels, levels, weights, learnable_weights, share_planes, score, score_args,
                            impl, mask_padding, chunk_edges, aggregation, value_pos)
        self.post = nn.Sequential(make_norm(mix_norm, out_channels), nn.ReLU(inplace=True))

    @property
    def k_max(self) -> int:
        return self.agg.k_max

    def forward(self, x, nbrs):
        keep = self.keep(nbrs)
        down = nbrs.rows(keep, self.k_max)
        h = self.pre(x)
        return self.post(self.agg(h, h.index_select(0, keep), down)), down


@DOWN.register("maxpool")
class MaxPoolDown(_Sampling):
    """Point-Transformer transition down: sampler + kNN + Linear([x_j; e_j - e_i]) + norm + ReLU + max-pool."""

    def __init__(self, in_channels: int, out_channels: int, levels: Sequence[int] = (16,), ratio: float = 0.25,
                 sampler: str = "fps", sampler_backend: str = "auto", norm: str = "batch", k: Optional[int] = None):
        super().__init__(ratio, sampler, sampler_backend)
        self.k = check_channels("k", k) if k is not None else max(levels)
        self.node = nn.Linear(in_channels, out_channels)
        self.pos = nn.Linear(3, out_channels, bias=False)
        self.norm = EdgeNorm(norm, out_channels)

    @property
    def k_max(self) -> int:
        return self.k

    def forward(self, x, nbrs):
        keep = self.keep(nbrs)
        down = nbrs.rows(keep, self.k)
        n, k = down.idx.shape
        h = self.node(x).index_select(0, down.idx.reshape(-1)).view(n, k, -1) - self.pos(down.rel)
        # padded slots repeat a real neighbour: the max is unchanged by them
        return torch.relu(self.norm(h)).amax(dim=1), down


@UP.register("reuse")
class ReuseUp(nn.Module):
    """GMNN transition up: the matching down map, inverted; no new kNN.

    Fine node j gathers from the coarse nodes q whose down set held j, with a
    softmax over that group of pairs (q, slot) (:class:`InverseMixing`: score
    W ReLU(a(h_q) + D (e_q - e_j)) + log level prior of the slot, message
    h_q = Linear(x_coarse)_q), plus the skip features of the encoder stage.
    Fine nodes in no down set get the skip features alone.
    """

    def __init__(self, coarse_channels: int, fine_channels: int, levels: Sequence[int],
                 weights: Optional[Sequence[float]] = None, share_planes: int = 8, norm: str = "batch",
                 hidden: Optional[int] = None, prior: bool = True, pos_scale: float = 10.0, mix_norm: str = "layer"):
        super().__init__()
        self.coarse = LinearUnit(coarse_channels, fine_channels, mix_norm)
        self.skip = LinearUnit(fine_channels, fine_channels, norm)
        lv = LevelWeights(levels, weights)
        with torch.no_grad():
            prior_w = lv.slot_prior(lv.k_max) if prior else None
        self.mix = InverseMixing(fine_channels, heads_for(fine_channels, share_planes), hidden, pos_scale, prior_w)

    k_max = 0

    def forward(self, x_coarse, x_skip, down: Neighbourhood, nbrs_fine: Neighbourhood):
        h = self.coarse(x_coarse)
        return self.skip(x_skip) + self.mix(h, h, down)


@UP.register("knn")
class KNNUp(nn.Module):
    """Each fine node's kNN among the coarse nodes (k neighbours, a new query) and the
    intra-set aggregation, plus the skip. Not PointMixer's symmetric up (that is
    ``symmetric``, in gmnn/models/pointmixer_layers.py: each coarse node's kNN among
    the fine nodes, normalised over the inverse set)."""

    def __init__(self, coarse_channels: int, fine_channels: int, levels: Sequence[int] = (16,), k: int = 16,
                 share_planes: int = 8, norm: str = "batch", score: str = "ccm",
                 score_args: Optional[dict] = None, mask_padding: bool = True, chunk_edges: int = 16384,
                 aggregation: str = "auto", mix_norm: str = "layer"):
        super().__init__()
        self.k = check_channels("k", k)
        self.coarse = LinearUnit(coarse_channels, fine_channels, mix_norm)
        self.skip = LinearUnit(fine_channels, fine_channels, norm)
        self.agg = IntraSet(fine_channels, [self.k], None, False, share_planes, score, score_args, "single",
                            mask_padding, chunk_edges, aggregation)

    k_max = 0

    def forward(self, x_coarse, x_skip, down: Neighbourhood, nbrs_fine: Neighbourhood):
        nb = Neighbourhood.query(nbrs_fine.pos, nbrs_fine.batch, self.k, down.pos, down.batch,
                                 backend=nbrs_fine.backend)
        s = self.skip(x_skip)
        return s + self.agg(self.coarse(x_coarse), s, nb)


@UP.register("interpolate")
class InterpolateUp(nn.Module):
    """kNN interpolation (k = 3, inverse squared distance weights) of the coarse
    features at the fine nodes, plus the skip (Point Transformer's transition up)."""

    def __init__(self, coarse_channels: int, fine_channels: int, levels: Sequence[int] = (16,), k: int = 3,
                 norm: str = "batch", mix_norm: str = "layer"):
        super().__init__()
        self.k = check_channels("k", k)
        self.coarse = LinearUnit(coarse_channels, fine_channels, mix_norm)
        self.skip = LinearUnit(fine_channels, fine_channels, norm)

    k_max = 0

    def forward(self, x_coarse, x_skip, down: Neighbourhood, nbrs_fine: Neighbourhood):
        nb = Neighbourhood.query(nbrs_fine.pos, nbrs_fine.batch, self.k, down.pos, down.batch,
                                 backend=nbrs_fine.backend)
        w = 1.0 / nb.rel.pow(2).sum(-1).clamp_min(1e-16)
        w = w * nb.valid.to(w.dtype)
        w = w / w.sum(1, keepdim=True)
        h = self.coarse(x_coarse)
        n, k = nb.idx.shape
        up = (h.index_select(0, nb.idx.reshape(-1)).view(n, k, -1) * w.unsqueeze(-1)).sum(1)
        return self.skip(x_skip) + up
