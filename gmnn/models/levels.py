"""Multi-level softmax weights of Collaborative Contextual Mixing (CCM).

For levels k_1 < ... < k_L over neighbours sorted by distance, level l's softmax
runs over the first k_l scores and the outputs are mixed with weights w_l:

    u_i = sum_l w_l sum_{j < k_l} softmax_{j < k_l}(s_ij) v_j = sum_j W_ij v_j,
    W_ij = sum_{l : j < k_l} w_l exp(s_ij - m_l) / Z_l,  Z_l = sum_{j < k_l} exp(s_ij - m_l).

:func:`fold_level_weights` computes W in one pass over the scores (see
docs/models.md, "fused algorithm"); :func:`masked_softmax` is the per-level
softmax the reference implementation uses.
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Tuple

import torch
from torch import nn
from torch.autograd.function import once_differentiable


def check_levels(levels, weights=None) -> Tuple[List[int], List[float]]:
    """Validate a level list and its weights; default weights are proportional to k.

    With levels (16, 32, 48, 64) the default is the paper's (0.1, 0.2, 0.3, 0.4).
    Repeated levels are allowed (the ablation set (3, 3, 9, 12) has one).
    """
    if isinstance(levels, int) and not isinstance(levels, bool):
        levels = [levels]
    try:
        levels = list(levels)
    except TypeError:
        raise ValueError(f"levels: expected a list of positive integers, got {levels!r}") from None
    if not levels or any(isinstance(k, bool) or not isinstance(k, int) or k <= 0 for k in levels):
        raise ValueError(f"levels: expected a non-empty list of positive integers, got {levels!r}")
    if weights is None:
        total = float(sum(levels))
        weights = [k / total for k in levels]
    else:
        try:
            weights = [float(w) for w in weights]
        except (TypeError, ValueError):
            raise ValueError(f"weights: expected a list of numbers, got {weights!r}") from None
        if len(weights) != len(levels):
            raise ValueError(f"weights: expected {len(levels)} values (one per level {levels}), got {len(weights)}")
    return [int(k) for k in levels], weights


class LevelWeights(nn.Module):
    """The level set and its weights (a buffer, or a parameter when ``learnable``).

    ``unique_levels`` is the sorted set of distinct k; :meth:`folded` gives one
    weight per distinct level, summing the weights of repeated levels (a level
    listed twice is the same softmax, so its outputs add).
    """

    def __init__(self, levels: Sequence[int], weights: Optional[Sequence[float]] = None, learnable: bool = False):
        super().__init__()
        self.levels, w = check_levels(levels, weights)
        self.unique_levels = sorted(set(self.levels))
        self.learnable = bool(learnable)
        w = torch.tensor(w, dtype=torch.get_default_dtype())
        if self.learnable:
            self.weight = nn.Parameter(w)
        else:  # config is authoritative for fixed weights: keep them out of the state dict
            self.register_buffer("weight", w, persistent=False)
        self.register_buffer("slot", torch.tensor([self.unique_levels.index(k) for k in self.levels]),
                             persistent=False)

    @property
    def k_max(self) -> int:
        return self.unique_levels[-1]

    def folded(self) -> torch.Tensor:
        """[U] weights of the distinct levels (duplicates summed)."""
        out = self.weight.new_zeros(len(self.unique_levels))
        return out.index_add(0, self.slot, self.weight)

    def clamped(self, width: int) -> Tuple[List[int], torch.Tensor]:
        """(levels, [U'] weights) over the first ``width`` slots of a map whose later slots are
        all masked padding (:meth:`Neighbourhood.width`): a level past ``width`` then has the
        softmax of the level at ``width``, so those levels merge into it, weights summed."""
        if width >= self.k_max:
            return self.unique_levels, self.folded()
        ks = sorted({min(k, width) for k in self.unique_levels})
        slot = torch.tensor([ks.index(min(k, width)) for k in self.unique_levels], device=self.weight.device)
        return ks, self.weight.new_zeros(len(ks)).index_add(0, slot, self.folded())

    def slot_prior(self, k: int) -> torch.Tensor:
        """[k] sum of the weights of the levels that contain each slot (for pair priors)."""
        ks = torch.tensor(self.unique_levels, device=self.weight.device)
        member = torch.arange(k, device=ks.device).unsqueeze(1) < ks.unsqueeze(0)  # [k, U]
        return (member.to(self.weight.dtype) * self.folded().unsqueeze(0)).sum(1)

    def extra_repr(self) -> str:
        return f"levels={self.levels}, learnable={self.learnable}"


def _segment_sums(e: torch.Tensor, bounds: List[int], sizes: List[int]) -> torch.Tensor:
    """[H, N, K] -> [H, N, L] sums over the slot segments [bounds[t], bounds[t+1])."""
    h, n, K = e.shape
    if all(sz == sizes[0] for sz in sizes):
        return e.view(h, n, len(sizes), sizes[0]).sum(3)
    return torch.stack([e[..., a:b].sum(2) for a, b in zip(bounds[:-1], bounds[1:])], 2)


def _scale_segments(e: torch.Tensor, coef: torch.Tensor, sizes: List[int], out: Optional[torch.Tensor]):
    """e [H, N, K] times coef [H, N, L] broadcast over each segment's slots."""
    h, n, K = e.shape
    L = len(sizes)
    if all(sz == sizes[0] for sz in sizes):
        if out is not None:
            torch.mul(e.view(h, n, L, sizes[0]), coef.unsqueeze(3), out=out.view(h, n, L, sizes[0]))
            return out
        return (e.view(h, n, L, sizes[0]) * coef.unsqueeze(3)).view(h, n, K)
    seg = torch.repeat_interleave(torch.arange(L, device=e.device), torch.tensor(sizes, device=e.device))
    res = e * coef.index_select(2, seg)
    return res if out is None else out.copy_(res)


def fold_level_weights(scores: torch.Tensor, ks: Sequence[int], weights: torch.Tensor,
                       valid: Optional[torch.Tensor] = None, out: Optional[torch.Tensor] = None) -> torch.Tensor:
    """One weight per neighbour that folds every level's softmax and weight.

    scores [H, N, K] (head-major) with K = ks[-1]; ks strictly increasing;
    weights [L]; valid [N, K] bool (False slots get weight 0; slot 0 must be
    valid). Returns W [H, N, K] with u_i = sum_j W_ij v_j (written into ``out``
    if given, e.g. a row slice of a larger buffer; not for autograd).

    With e_j = exp(s_j - M) (M the row maximum, so e_j <= 1), S_t the sums of
    e over the slot segments t = [k_{t-1}, k_t), Z_l = S_1 + ... + S_l, the
    weight of a slot in segment t is e_j * sum_{l >= t} w_l / Z_l: one exp, one
    segment sum, two cumulative sums over the L levels and one product per
    neighbour. Z_1 <= Z_2 <= ... <= Z_L and Z_L >= 1 (it holds the maximum), so
    only the first levels can underflow, when all their scores lie ~70 (float32)
    below the row maximum; rows with Z_1 that small are redone by
    :func:`_fold_stable`, which never underflows.
    The maximum is detached: the result does not depend on it.
    """
    h, n, K = scores.shape
    if K != ks[-1]:
        raise ValueError(f"scores: expected {ks[-1]} neighbours (the largest level), got {K}")
    bounds = [0] + list(ks)
    sizes = [b - a for a, b in zip(bounds[:-1], bounds[1:])]
    if valid is not None:
        scores = scores.masked_fill(~valid.unsqueeze(0), float("-inf"))
    tiny = torch.finfo(scores.dtype).tiny * 2.0 ** 24  # far above the subnormals
    if out is None and torch.is_grad_enabled() and (scores.requires_grad or weights.requires_grad):
        # training: the same arithmetic with a hand-written backward that keeps 3 tensors, not ~8
        res, Z = _FoldFast.apply(scores, weights, bounds, sizes)
    else:
        res, Z = _fold_fast(scores, weights, bounds, sizes, out)
    with torch.no_grad():
        bad = (Z[..., 0] < tiny).any(0).nonzero().view(-1)               # rows to redo
    if bad.numel():
        redo = _fold_stable(scores.index_select(1, bad), bounds, sizes, weights)
        if out is not None:
            out.index_copy_(1, bad, redo)
        else:
            res = res.index_copy(1, bad, redo)
    return res


def _fold_fast(scores, weights, bounds, sizes, out=None):
    """(W, Z): the one-exponential fold and the level sums Z [H, N, L] (see fold_level_weights)."""
    tiny = torch.finfo(scores.dtype).tiny * 2.0 ** 24
    with torch.no_grad():
        top = scores.amax(2, keepdim=True)
    e = (scores - top).exp()
    Z = _segment_sums(e, bounds, sizes).cumsum(2)                        # [H, N, L]
    # The clamp only touches rows that are redone (stable path); without it their w / Z is inf
    # and the backward of the discarded product is 0 * inf = NaN, which reaches every parameter.
    coef = (weights / Z.clamp_min(tiny)).flip(2).cumsum(2).flip(2)       # sum_{l >= t} w_l / Z_l
    return _scale_segments(e, coef, sizes, out), Z


class _FoldFast(torch.autograd.Function):
    """:func:`_fold_fast` with its backward written out; saves e, Z and the coefficients.

    With W_j = e_j c_t (slot j in segment t), c_t = sum_{l >= t} w_l / Z_l and
    Z_l = sum_{j < k_l} e_j: P_l = sum_{j < k_l} gW_j e_j, dL/dZ_l = -(w_l / Z_l)(P_l / Z_l),
    G_t = sum_{l >= t} dL/dZ_l, and dL/ds_j = gW_j W_j + e_j G_t (the row maximum cancels);
    dL/dw_l = sum over rows of P_l / Z_l.
    """

    @staticmethod
    def forward(ctx, scores, weights, bounds, sizes):
        tiny = torch.finfo(scores.dtype).tiny * 2.0 ** 24
        top = scores.amax(2, keepdim=True)
        e = (scores - top).exp_()
        Z = _segment_sums(e, bounds, sizes).cumsum(2)
        Zc = Z.clamp_min(tiny)
        coef = (weights / Zc).flip(2).cumsum(2).flip(2)
        res = _scale_segments(e, coef, sizes, None)
        ctx.save_for_backward(e, Zc, coef, weights)
        ctx.bounds, ctx.sizes = bounds, sizes
        ctx.mark_non_differentiable(Z)
        return res, Z

    @staticmethod
    @once_differentiable
    def backward(ctx, g_res, g_z):
        e, Zc, coef, weights = ctx.saved_tensors
        bounds, sizes = ctx.bounds, ctx.sizes
        q = (g_res * e).contiguous()
        P = _segment_sums(q, bounds, sizes).cumsum(2)                     # [H, N, L]
        pz = P / Zc
        G = (-(weights / Zc) * pz).flip(2).cumsum(2).flip(2)
        g_s = _scale_segments(q, coef, sizes, None)
        g_s += _scale_segments(e, G, sizes, None)
        g_w = pz.sum((0, 1)) if ctx.needs_input_grad[1] else None
        return g_s, g_w, None, None


def _fold_stable(scores: torch.Tensor, bounds: List[int], sizes: List[int], weights: torch.Tensor) -> torch.Tensor:
    """The same weights, exponentiating segment t against m_t = max of the first k_t scores.

    Every exponential is <= 1; level sums are rebuilt from segment sums with
    factors exp(m_t - m_l) <= 1 (t <= l), and Z_l >= 1 because it holds its own
    maximum, so nothing underflows to 0/0. Costs L x L terms per row.
    """
    L = len(sizes)
    segs = [scores[..., a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    with torch.no_grad():
        m = torch.stack([sg.amax(2) for sg in segs], 2).cummax(2).values  # [H, N, L]
    e = torch.cat([(sg - m[..., t:t + 1]).exp() for t, sg in enumerate(segs)], 2)
    seg_sum = _segment_sums(e, bounds, sizes)
    tri = torch.ones(L, L, dtype=torch.bool, device=scores.device).triu()  # [t, l]: t <= l
    gap = m.unsqueeze(3) - m.unsqueeze(2)                                 # [H, N, t, l]
    D = torch.where(tri, gap, gap.new_zeros(())).exp() * tri
    Z = (D * seg_sum.unsqueeze(3)).sum(2)                                 # [H, N, L]
    coef = (D * (weights / Z).unsqueeze(2)).sum(3)                        # [H, N, L(t)]
    return _scale_segments(e, coef, sizes, None)


def masked_softmax(scores: torch.Tensor, valid: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Softmax over the last dim of [H, N, k] scores, ignoring slots where ``valid`` [N, k] is False."""
    if valid is not None:
        scores = scores.masked_fill(~valid.unsqueeze(0), float("-inf"))
    return scores.softmax(dim=-1)
