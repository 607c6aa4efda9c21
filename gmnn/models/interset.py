"""Inter-set mixing operators, in the ``INTER_SETS`` registry (``mixer_args.inter`` selects one).

* ``edges`` (:class:`EdgeInterSet`, GMNN's default and PointMixer's): PointMixer's
  inter-set mixing through the inverse map. Every per-edge term of the intra-set
  mixing (the term m_is that pair (i, slot s) adds to u_i) is sent back to the
  neighbour j = idx[i, s] it came from, and j sums the terms of its inverse set
  M^-1_j = {(i, s) | idx[i, s] = j} with a softmax over that set.
* ``summary`` (:class:`gmnn.models.mixers.InterSet`, the earlier GMNN operator): node
  j gathers g4(u_i), the summary of every set i that holds it, over the inverse map of
  the first ``inter_k`` neighbours.

Contract: ``Op(channels, heads, ...)``; of ``k``, ``hidden``, ``pos_scale``, ``slot_prior``
and ``norm`` the mixer passes those the signature names (gmnn.models.nodes.offered). An operator with ``needs_edges = True``
provides ``edge_features(terms, offsets)`` and ``combine(scores, values, inverse,
num_source)`` and is driven by :func:`mix_through_edges`; any other one is called as
``op(x, u, nbrs) -> [N, C]`` with the intra-set output u.
"""

from __future__ import annotations

from typing import Callable, Optional, Tuple

import torch
from torch import nn
from torch.nn import functional as F

from gmnn import ops
from gmnn.models.layers import EdgeNorm, check_channels, linear_norm, row_chunks
from gmnn.models.neighbourhood import Neighbourhood
from gmnn.models.registries import INTER_SETS  # noqa: F401  (its home; re-exported here)

EDGE_IMPLS = ("auto", "kernel", "torch", "grouped")


def inter_name(inter) -> str:
    """The operator name of a ``mixer_args.inter`` value.

    ``false`` / ``null`` / ``"none"``: no inter-set mixing; ``true`` keeps the meaning it had
    before ``edges`` existed (``summary``), so configs stored in older checkpoints rebuild
    the model they were trained with.
    """
    if inter is None or inter is False:
        return "none"
    if inter is True:
        return "summary"
    if not isinstance(inter, str) or not inter:
        raise ValueError(f"inter: expected an inter-set operator name ({', '.join(INTER_SETS.names())}) "
                         f"or none, got {inter!r}")
    if inter != "none":
        INTER_SETS.get(inter)  # unknown: raises, listing the registered operators
    return inter


def edge_terms(values: torch.Tensor, idx: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Per-edge terms of a weighted gather-sum: [n, k, C] with terms.sum(1) = the sum.

    values [Ns, C], idx [n, k], weights [H, n, k] (head h weights channels h*C/H ... (h+1)*C/H - 1).
    """
    n, k = idx.shape
    h = weights.shape[0]
    g = values.index_select(0, idx.reshape(-1)).view(n, k, h, -1)
    return (g * weights.permute(1, 2, 0).unsqueeze(-1)).view(n, k, -1)


def mix_through_edges(op: "EdgeInterSet", terms_of: Callable[[slice], torch.Tensor], nbrs: Neighbourhood, k: int,
                      chunk_edges: int = 16384, with_sum: bool = True, repeats: int = 0) -> torch.Tensor:
    """u + inter-set(u) for a self map ``nbrs`` whose intra-set terms over its first ``k``
    neighbours ``terms_of(rows)`` returns ([n_rows, k, C], summing to u over the slots);
    ``with_sum=False``: the inter-set part alone. ``repeats``: padded slots past k that the
    caller trimmed (:meth:`EdgeInterSet.position_scores`).

    With gradients (or in training mode) one pass; in eval mode without gradients, row
    chunks of about ``chunk_edges`` edges, so only the per-edge scores and values
    ([N, k, H]) are kept whole, never the [N, k, C] terms.
    """
    n = nbrs.num_query
    offsets = -nbrs.rel[:, :k]                      # p_j - p_i, as PointMixer's p_r
    # chunks only in eval mode without gradients: in training mode the per-edge BatchNorms
    # take their statistics over all edges at once
    whole = torch.is_grad_enabled() or op.training
    rows = [slice(0, n)] if whole else row_chunks(n, k, chunk_edges)
    if len(rows) == 1:
        terms = terms_of(rows[0])
        u = terms.sum(1) if with_sum else 0
        scores, vals = op.edge_features(terms, offsets, repeats)
    else:
        u = scores = vals = None
        for r in rows:
            terms = terms_of(r)
            s, v = op.edge_features(terms, offsets[r])
            if scores is None:
                u = terms.new_empty(n, terms.shape[2]) if with_sum else 0
                scores, vals = s.new_empty(n, k, s.shape[2]), v.new_empty(n, k, v.shape[2])
            if with_sum:
                u[r] = terms.sum(1)
            scores[r], vals[r] = s, v
    return u + op.combine(scores, vals, nbrs.inverse(k), nbrs.num_source)


def mix_weighted_edges(op: "EdgeInterSet", values: torch.Tensor, idx: torch.Tensor, weights: torch.Tensor,
                       nbrs: Neighbourhood, chunk_edges: int = 16384, aggregate=None,
                       impl: str = "auto", inter_k: Optional[int] = None, repeats: int = 0) -> torch.Tensor:
    """:func:`mix_through_edges` for terms of the form m_is = W[h, i, s] * values[idx[i, s]]
    (CCM's: head h's channels scaled by its weight), the same numbers.

    ``inter_k``: only the terms of the first ``inter_k`` slots go through the inter-set
    (the inverse map of that prefix); u still sums all k. None: all k (PointMixer's).
    ``repeats``: padded slots past the inter-set's that the caller trimmed from the map
    (:meth:`EdgeInterSet.position_scores`).

    The inter-set's per-edge maps are linear in m, so A m_is = sum_h W_his (A_h values_j,h):
    per node a projection [Ns, H, H] once, per edge a gather and an H x H contraction
    instead of the [k, C] terms; used where that is smaller (H * H < C: the fine
    resolutions, where the edges are many). ``aggregate(values, idx, weights)`` gives u.

    ``impl``: ``kernel`` runs the softmax and sum of every head through
    :func:`gmnn.ops.edge_softmax_sum` (CPU; any H: nothing per edge is
    materialised there); ``grouped`` the factored form with the contraction as one batched
    product per source node (:func:`grouped_contraction`: no [n, k, H, H] gather, no [n, k, C]
    terms; any device); ``torch`` the tensor code below (the reference, and any device);
    ``auto`` the kernel where it applies and measured faster (:func:`gmnn.ops.edge_softmax_sum_pays`:
    few heads, i.e. the fine resolutions), else ``grouped``.
    """
    if impl not in EDGE_IMPLS:
        raise ValueError(f"impl: expected one of {EDGE_IMPLS}, got {impl!r}")
    k_all = idx.shape[1]
    k = k_all if inter_k is None else int(inter_k)
    if not 1 <= k <= k_all:
        raise ValueError(f"inter_k: expected 1 ... {k_all} (the map's neighbours), got {inter_k!r}")
    h = weights.shape[0]
    C = values.shape[1]
    if impl == "auto":
        impl = "torch" if aggregate is None else \
            "kernel" if ops.edge_softmax_sum_supported(values, weights) and ops.edge_softmax_sum_pays(h, k) else "grouped"
    if impl == "torch" and (h * h >= C or aggregate is None):
        # the [n, k, C] terms themselves; their sum is u when they cover every slot
        def terms_of(r):
            return edge_terms(values, idx[r, :k], weights[:, r, :k])

        if k == k_all:
            return mix_through_edges(op, terms_of, nbrs, k, chunk_edges, repeats=repeats)
        if aggregate is None:
            raise ValueError("inter_k: a prefix of the map needs aggregate (u sums every slot)")
        return aggregate(values, idx, weights) + mix_through_edges(op, terms_of, nbrs, k, chunk_edges,
                                                                   with_sum=False, repeats=repeats)
    u = aggregate(values, idx, weights)
    if k < k_all:
        idx, weights = idx[:, :k].contiguous(), weights[:, :, :k].contiguous()
    n = idx.shape[0]
    proj = project_values(op, values, h)
    inv = nbrs.inverse(k)
    if impl == "kernel":
        # the same numbers, receiver by receiver without per-edge tensors (gmnn.ops.edge_mix)
        pos = op.position_scores(-nbrs.rel[:, :k], repeats).reshape(n * k, h)
        r = ops.edge_softmax_sum(weights.reshape(h, n * k), proj, pos, op.score_term.bias, op.value.bias,
                                      inv.target, k)
        return u + op.spread(r)
    if impl == "grouped" and not grouped_is_larger(idx, nbrs, h, proj.shape[2]):
        lin = grouped_contraction(weights, proj, idx, nbrs)                          # [n, k, 2H']
    else:
        g = proj.index_select(0, idx.reshape(-1)).view(n, k, h, -1)                 # [n, k, H, 2H']
        lin = torch.matmul(weights.permute(1, 2, 0).unsqueeze(-2), g).squeeze(-2)   # [n, k, 2H']
    s_term, v = lin.split(op.heads, dim=-1)
    scores = torch.relu(op.position_scores(-nbrs.rel[:, :k], repeats) + s_term + op.score_term.bias)
    vals = torch.relu(v + op.value.bias)
    return u + op.combine(scores, vals, inv, nbrs.num_source)


def project_values(op: "EdgeInterSet", values: torch.Tensor, heads: int) -> torch.Tensor:
    """P [Ns, H, 2H']: the values [Ns, C] of each head through the inter-set's score and value maps
    (they are linear in the terms m = W * values, so the per-node projection serves every pair)."""
    c = values.shape[1] // heads
    return torch.einsum("nhc,ohc->nho", values.view(-1, heads, c),
                        torch.cat([op.score_term.weight, op.value.weight]).view(-1, heads, c))


def grouped_is_larger(idx: torch.Tensor, nbrs: Neighbourhood, heads: int, out: int) -> bool:
    """Whether the by-source layout ([Ns, D] rows of H + O) would hold more than the gather it
    replaces ([n, k, H, O]): only where a few sources are picked far more often than the rest."""
    n, k = idx.shape
    d = ops.source_slots(idx, nbrs.num_source, nbrs.cache, nbrs.valid_or_none(k)).d
    return nbrs.num_source * d * (heads + out) > n * k * heads * out


def grouped_contraction(weights: torch.Tensor, proj: torch.Tensor, idx: torch.Tensor, nbrs: Neighbourhood):
    """lin[i, s] = weights[:, i, s] @ proj[idx[i, s]] ([n, k, O]) for weights [H, n, k] and
    proj [Ns, H, O], as one batched product per source node over its pairs, so that no
    [n, k, H, O] gather is formed (:func:`gmnn.ops.contract_by_source`, the layout cached in
    ``nbrs``). Padded slots of ``nbrs`` are left out and get 0 (the inter-set discards them)."""
    k = idx.shape[1]
    lay = ops.source_slots(idx, proj.shape[0], nbrs.cache, nbrs.valid_or_none(k))
    return ops.contract_by_source(weights, proj, lay)


@INTER_SETS.register("edges")
class EdgeInterSet(nn.Module):
    """PointMixer's inter-set mixing over the per-edge terms of an intra-set mixing.

    For the pair (i, s) with neighbour j = idx[i, s], intra-set term m_is [C] and offset
    p_is = e_j - e_i (PointMixer's layer, per head h of H = C / share_planes):

        a_is = ReLU(A [delta(p_is); m_is])        delta = Linear(3, 3)-norm-ReLU-Linear(3, C)
        b_is = ReLU(B m_is)
        r_j  = sum_{(i, s) in M^-1_j} softmax_{M^-1_j}(a)_is * b_is        [H]

    and channel c of node j receives r_j of the head that owns c. Nodes in no set
    receive 0; padded slots go to the inverse map's sink group.
    """

    needs_edges = True

    def __init__(self, channels: int, heads: int, norm: str = "batch"):
        super().__init__()
        check_channels("channels", channels)
        self.heads = check_channels("heads", heads)
        if channels % heads:
            raise ValueError(f"heads: {heads} must divide the width {channels}")
        self.pos = nn.Sequential(nn.Linear(3, 3, bias=False), EdgeNorm(norm, 3), nn.ReLU(inplace=True),
                                 nn.Linear(3, channels))
        # PointMixer's Linear(2C, H) on [delta; m], as two halves (no [E, 2C] concatenation)
        self.score_pos = nn.Linear(channels, heads, bias=False)
        self.score_term = nn.Linear(channels, heads)
        self.value = nn.Linear(channels, heads)

    def edge_features(self, terms: torch.Tensor, offsets: torch.Tensor,
                      repeats: int = 0) -> Tuple[torch.Tensor, torch.Tensor]:
        """(scores a, values b), each [n, k, H], of the terms [n, k, C] at offsets [n, k, 3]."""
        a = torch.relu(self.position_scores(offsets, repeats) + self.score_term(terms))
        return a, torch.relu(self.value(terms))

    def position_scores(self, offsets: torch.Tensor, repeats: int = 0) -> torch.Tensor:
        """score_pos(delta(p)) [n, k, H], delta's last linear folded into score_pos: the same
        map without the [n, k, C] embedding (per edge 3 -> H instead of 3 -> C -> H).

        ``repeats``: the map had that many more slots per row, padding (copies of its last
        slot) trimmed off (:meth:`Neighbourhood.width`); delta's batch norm still counts
        them in training, so trimming leaves every number as it was."""
        last = self.pos[3]
        h = torch.relu(linear_norm(self.pos[0], self.pos[1], offsets, repeats))
        w = self.score_pos.weight
        return F.linear(h, w @ last.weight, w @ last.bias)

    def combine(self, scores: torch.Tensor, values: torch.Tensor, inverse, num_source: int) -> torch.Tensor:
        """[num_source, C]: the softmax over each receiver's inverse set, summed into it."""
        a = inverse.softmax(scores)
        return self.spread(inverse.scatter_sum(a * values)[:num_source])    # [Ns, H] -> [Ns, C]

    def spread(self, r: torch.Tensor) -> torch.Tensor:
        """[N, H] per-head results -> [N, C]: channel c gets the result of the head owning it."""
        return r.repeat_interleave(self.score_pos.in_features // self.heads, dim=1)
