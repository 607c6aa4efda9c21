"""PointMixer's layers (Choe et al., ECCV 2022; its public sem_seg code), written for this framework.

* mixer ``pointmixer`` (:class:`PointMixerMixer`): intra-set mixing (channel-mixing MLPs
  on [p_j - p_i; x_j], a bilinear layer, the relative-position embedding summed into k
  groups, softmax over the set; values g(x_j) + delta(p_j - p_i)) followed by the
  inter-set mixing of :class:`~gmnn.models.interset.EdgeInterSet` over its per-edge terms;
* down ``symmetric`` (:class:`SymmetricDown`): FPS, kNN of each kept node among the fine
  nodes, one score per pair from [p_j - p_q; x_j], softmax over the set;
* up ``symmetric`` (:class:`SymmetricUp`): each coarse node's kNN among the fine nodes,
  one score per pair from [p_j - p_q; x_q], softmax over each fine node's inverse set;
* :class:`GlobalMid` (``mid: global``): the coarsest resolution's features concatenated
  with a transform of their per-graph mean (PointMixer's first decoder transition).

Channel layout: head h (of H = C / share_planes) owns the channels h*C/H ... (h+1)*C/H - 1,
as everywhere in gmnn; PointMixer's code interleaves them (channel c -> head c mod H).
The two are the same function class (a fixed channel permutation absorbed by the
linear layers around them).
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
from torch import nn
from torch.nn import functional as F

from gmnn import ops
from gmnn.models.interset import EdgeInterSet, inter_name, mix_through_edges
from gmnn.models.layers import EdgeNorm, LinearUnit, check_channels, heads_for, linear_norm
from gmnn.models.neighbourhood import Neighbourhood
from gmnn.models.transitions import DOWN, UP, _Sampling
from gmnn.models.registries import MIXERS


def one_k(name: str, levels: Sequence[int], k: Optional[int]) -> int:
    """The single neighbourhood size of a PointMixer layer: ``k``, else the one level."""
    if k is not None:
        return check_channels(f"{name}: k", k)
    ks = sorted(set(int(v) for v in levels))
    if len(ks) != 1:
        raise ValueError(f"{name}: PointMixer uses one k per resolution, got levels {list(levels)} "
                         f"(set stage_levels, or k)")
    return check_channels(f"{name}: k", ks[0])


def _pair_linear(layer: nn.Linear, node: torch.Tensor, offsets: torch.Tensor, idx: Optional[torch.Tensor],
                 offsets_first: bool = True) -> torch.Tensor:
    """layer([offsets; node features]) per pair without building the concatenation.

    The layer's input is [3 offsets; C features] (``offsets_first``) as in PointMixer's
    ``queryandgroup(use_xyz=True)``; the feature part runs once per node, then is gathered
    by ``idx`` [n, k] (None: ``node`` is already [n, C], broadcast over the k slots).
    """
    w = layer.weight
    w_pos, w_node = (w[:, :3], w[:, 3:]) if offsets_first else (w[:, -3:], w[:, :-3])
    a = F.linear(node, w_node)
    if idx is not None:
        n, k = idx.shape
        a = a.index_select(0, idx.reshape(-1)).view(n, k, -1)
    else:
        a = a.unsqueeze(1)
    return a + F.linear(offsets, w_pos, layer.bias)


class PointMixerIntraSet(nn.Module):
    """PointMixer's intra-set mixing over the first ``k`` neighbours of a self map.

    Per pair (i, j), with p = p_j - p_i:
        e     = Bilinear(ReLU(Linear_{3+C -> k}([p; x_j])))           [k]   channel mixing
        delta = Linear(3, C)(ReLU(norm(Linear(3, 3)(p))))              [C]   position embedding
        d     = delta summed over k groups of C/k channels            [k]
        s     = MLP_{2k -> C -> H -> H}([e; d])                        [H]
        w     = softmax over the k neighbours of s                     (per head)
        m_ij  = w_ij * (g(x_j) + delta_ij)                             [C]   per-edge term
    and u_i = sum_j m_ij. Needs C divisible by k (the position embedding's groups).
    """

    def __init__(self, channels: int, k: int, share_planes: int = 8, norm: str = "batch"):
        super().__init__()
        check_channels("channels", channels)
        self.k = check_channels("k", k)
        if channels % k:
            raise ValueError(f"pointmixer: the width {channels} must be divisible by k = {k} (PointMixer "
                             f"sums its {channels}-channel position embedding into k groups)")
        self.heads = heads = heads_for(channels, share_planes)
        self.energy = nn.Linear(3 + channels, k)
        self.bilinear = nn.Bilinear(k, k, k)
        self.pos = nn.Sequential(nn.Linear(3, 3, bias=False), EdgeNorm(norm, 3), nn.ReLU(inplace=True),
                                 nn.Linear(3, channels))
        self.score = nn.Sequential(nn.Linear(2 * k, channels, bias=False), EdgeNorm(norm, channels),
                                   nn.ReLU(inplace=True), nn.Linear(channels, heads, bias=False),
                                   EdgeNorm(norm, heads), nn.ReLU(inplace=True), nn.Linear(heads, heads))
        self.value = nn.Linear(channels, channels)

    def terms(self, x: torch.Tensor, idx: torch.Tensor, offsets: torch.Tensor,
              valid: Optional[torch.Tensor]) -> torch.Tensor:
        """Per-edge terms m [n, k, C] of the rows ``idx`` [n, k] at ``offsets`` p_j - p_i [n, k, 3]."""
        n, k = idx.shape
        if k != self.k:
            raise ValueError(f"pointmixer: built for k = {self.k} neighbours, got {k}")
        e = torch.relu(_pair_linear(self.energy, x, offsets, idx))
        e = self.bilinear(e, e)                                               # [n, k, k]
        delta = self.pos[3](torch.relu(linear_norm(self.pos[0], self.pos[1], offsets)))   # [n, k, C]
        d = delta.view(n, k, -1, k).sum(2)                                    # [n, k, k]
        s = self.score(torch.cat([e, d], -1))                                 # [n, k, H]
        if valid is not None:
            s = s.masked_fill(~valid.unsqueeze(-1), float("-inf"))
        w = s.softmax(1)
        v = self.value(x).index_select(0, idx.reshape(-1)).view(n, k, self.heads, -1)
        return ((v + delta.view(n, k, self.heads, -1)) * w.unsqueeze(-1)).view(n, k, -1)


@MIXERS.register("pointmixer")
class PointMixerMixer(nn.Module):
    """PointMixer's mixer: intra-set mixing, then inter-set mixing of its per-edge terms.

    ``levels`` holds the one k of the resolution (PointMixer: 8 at full resolution, 16
    elsewhere, through the model's ``stage_levels``). ``inter``: ``edges`` (PointMixer's
    inter-set layer) or ``none`` (its NoInterSetLayer ablation).
    """

    def __init__(self, channels: int, levels: Sequence[int] = (16,), share_planes: int = 8, norm: str = "batch",
                 inter="edges", k: Optional[int] = None, chunk_edges: int = 16384):
        super().__init__()
        self.k = one_k("pointmixer mixer", levels, k)
        self.intra = PointMixerIntraSet(channels, self.k, share_planes, norm)
        name = inter_name(inter)
        if name not in ("edges", "none"):
            raise ValueError(f"inter: the pointmixer mixer takes 'edges' (PointMixer's inter-set layer) or "
                             f"'none', got {inter!r}")
        self.inter = EdgeInterSet(channels, self.intra.heads, norm) if name == "edges" else None
        self.chunk_edges = int(chunk_edges)

    @property
    def k_max(self) -> int:
        return self.k

    def forward(self, x: torch.Tensor, nbrs: Neighbourhood) -> torch.Tensor:
        k = self.k
        idx, offsets, valid = nbrs.level(k), -nbrs.rel[:, :k], nbrs.valid_or_none(k)

        def terms_of(r):
            return self.intra.terms(x, idx[r], offsets[r], None if valid is None else valid[r])

        if self.inter is None:
            return terms_of(slice(None)).sum(1)
        return mix_through_edges(self.inter, terms_of, nbrs, k, self.chunk_edges)


class _PairScore(nn.Sequential):
    """PointMixer's ``channel_shrinker``: Linear(3 + C -> C, no bias)-norm-ReLU-Linear(C -> 1) on a pair."""

    def __init__(self, channels: int, norm: str):
        super().__init__(nn.Linear(3 + channels, channels, bias=False), EdgeNorm(norm, channels),
                         nn.ReLU(inplace=True), nn.Linear(channels, 1))

    def pairs(self, node, offsets, idx=None, offsets_first=True):
        h = _pair_linear(self[0], node, offsets, idx, offsets_first)
        return self[3](self[2](self[1](h))).squeeze(-1)                     # [n, k]


@DOWN.register("symmetric")
class SymmetricDown(_Sampling):
    """PointMixer's symmetric transition down (its ``SymmetricTransitionDownBlock``).

    FPS keeps ``ratio`` of the nodes; kept node q takes its ``k`` nearest fine nodes (rows
    of the fine stage's map); score t_qj = shrinker([p_j - p_q; x_j]), softmax over the
    set; out_q = sum_j softmax(t)_qj * proj(x_j) (proj: Linear-norm-ReLU). Returns the
    map it used, for the matching transition up.
    """

    def __init__(self, in_channels: int, out_channels: int, levels: Sequence[int] = (16,), ratio: float = 0.25,
                 sampler: str = "fps", sampler_backend: str = "auto", norm: str = "batch", k: Optional[int] = None,
                 mask_padding: bool = True):
        super().__init__(ratio, sampler, sampler_backend)
        self.k = one_k("symmetric down", levels, k)
        self.proj = LinearUnit(in_channels, out_channels, norm)
        self.shrink = _PairScore(in_channels, norm)
        self.mask_padding = bool(mask_padding)

    @property
    def k_max(self) -> int:
        return self.k

    def forward(self, x, nbrs):
        keep = self.keep(nbrs)
        down = nbrs.rows(keep, self.k)
        idx = down.idx
        t = self.shrink.pairs(x, -down.rel, idx)                                # [n, k]
        a = ops.masked_softmax(t.unsqueeze(0), down.valid_or_none() if self.mask_padding else None)[0]
        n, k = idx.shape
        y = self.proj(x).index_select(0, idx.reshape(-1)).view(n, k, -1)
        return (y * a.unsqueeze(-1)).sum(1), down


@UP.register("symmetric")
class SymmetricUp(nn.Module):
    """PointMixer's symmetric transition up (its ``SymmetricTransitionUpBlock``).

    Each coarse node q takes its ``k`` nearest fine nodes (the first k columns of the
    matching down map when it holds that many: the same query; else a new one); score
    t_qj = shrinker([p_j - p_q; x_q]); fine node j gathers
    sum_{(q, s) in M^-1_j} softmax_{M^-1_j}(t) * coarse(x_q), plus skip(x_j). Fine nodes
    that no coarse node picked get skip(x_j) alone.
    """

    k_max = 0

    def __init__(self, coarse_channels: int, fine_channels: int, levels: Sequence[int] = (16,),
                 k: Optional[int] = None, norm: str = "batch", mix_norm: str = "layer"):
        super().__init__()
        self.k = one_k("symmetric up", levels, k)
        self.skip = LinearUnit(fine_channels, fine_channels, norm)
        self.coarse = LinearUnit(coarse_channels, fine_channels, mix_norm)
        self.shrink = _PairScore(coarse_channels, norm)

    def coarse_to_fine(self, down: Neighbourhood, nbrs_fine: Neighbourhood) -> Neighbourhood:
        """Each coarse node's k nearest fine nodes."""
        if down.k >= self.k:
            return down if down.k == self.k else down.rows(torch.arange(down.num_query, device=down.idx.device),
                                                           self.k)
        return Neighbourhood.query(down.pos, down.batch, self.k, nbrs_fine.pos, nbrs_fine.batch,
                                   backend=nbrs_fine.backend)

    def forward(self, x_coarse, x_skip, down: Neighbourhood, nbrs_fine: Neighbourhood):
        nb = self.coarse_to_fine(down, nbrs_fine)
        t = self.shrink.pairs(x_coarse, -nb.rel, None)                          # [nq, k]
        inv = nb.inverse(self.k)
        a = inv.softmax(t)
        h = self.coarse(x_coarse)
        up = inv.scatter_sum(a.unsqueeze(-1) * h.unsqueeze(1))[: nb.num_source]
        return self.skip(x_skip) + up


class GlobalMid(nn.Module):
    """PointMixer's first decoder transition: [x; glob(mean of x over its graph)] -> Linear-norm-ReLU."""

    def __init__(self, channels: int, norm: str = "batch"):
        super().__init__()
        self.glob = nn.Sequential(nn.Linear(channels, channels), nn.ReLU(inplace=True))
        self.out = LinearUnit(2 * channels, channels, norm)

    def forward(self, x: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
        graphs = int(batch.max()) + 1 if batch.numel() else 0
        count = torch.bincount(batch, minlength=graphs).clamp_min(1).to(x.dtype).unsqueeze(1)
        mean = x.new_zeros(graphs, x.shape[1]).index_add(0, batch, x) / count
        return self.out(torch.cat([x, self.glob(mean).index_select(0, batch)], 1))
