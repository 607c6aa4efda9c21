"""PointMixer's inter-set softmax and sum over the inverse map of a weighted gather, fused (numba, CPU).

For a CCM intra-set mixing with per-edge terms m_e = W[h, e] * values[j] (pair e = (i, s),
neighbour j = idx[i, s], head h owning its channels), the edge inter-set
(:class:`gmnn.models.interset.EdgeInterSet`) needs, per pair and head o,

    a_e = ReLU(pos_e + sum_h W[h, e] P[j, h, o]     + bs)     (score)
    b_e = ReLU(        sum_h W[h, e] P[j, h, H + o] + bv)     (value)
    r_j = sum_{e in M^-1_j} softmax_{M^-1_j}(a)_e * b_e       [H]

with P [Ns, H, 2H] the per-node projection of the values by the score and value maps
(the maps are linear in m). :func:`edge_softmax_sum` computes r with no [E, H] or [E, C]
tensor: one pass over the pairs in their own order (row-major, so W and pos are read
sequentially; reading them in receiver order, through the inverse map's permutation,
measured 3x slower from cache misses) with an online softmax per receiver (running
maximum, rescaled sums; receivers' states are [Ns, H], which stay in cache). Its backward
recomputes a and b from the inputs and the saved per-receiver maximum and sum instead of
saving per-pair tensors. Threads take whole rows, each with its own receiver states, merged
at the end (the merge of online softmaxes is exact).

Compiled kernels release the GIL; work is split over ``torch.get_num_threads()``
Python threads (as :mod:`gmnn.ops.knn_grid`). CPU tensors, float32 or float64.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import torch
from torch.autograd.function import once_differentiable

from gmnn.threads import run_ranges

# reassoc/contract let LLVM vectorise the head loops; no nnan/ninf (the softmax starts at -inf)
_NB = dict(nopython=True, nogil=True, cache=True, fastmath={"reassoc", "contract", "nsz"})

# Below this many pairs one thread runs the whole call (thread hand-off costs ~50 us).
PARALLEL_PAIRS = 1 << 14
def pays(heads: int, k: int = 64) -> bool:
    """Whether :func:`edge_softmax_sum` is the faster path for ``heads`` heads and ``k``
    inter-set slots per row, with or without gradients, against the grouped tensor path
    (:func:`gmnn.models.interset.grouped_contraction`): H <= 4 (resolution 0), or H = 8
    (resolution 1) when the inter-set takes all 64 slots. Measured one CCM block per
    resolution at the training batch's node counts on the idle 2-core machine, 2 threads
    (docs/benchmarks.md, 2026-12-20): at H >= 16, and at H = 8 over 16 slots, the grouped path
    is the faster (1.1-1.4x over the kernel); at H = 4, and H = 8 over 64 slots, two runs
    disagreed (the kernel 0.8-1.3x the grouped path's speed), and the kernel is kept there
    since it builds nothing per edge. Its head loops cost H x 2H per pair where the batched
    products grow better with H."""
    return heads <= 4 or (heads <= 8 and k >= 64)


# Head counts whose kernels are compiled with H as a constant (loops unrolled): at H = 4
# (resolution 0) that measured 1.4x forward, 1.3x backward over the generic kernels, at H = 8
# no gain (docs/benchmarks.md).
SPECIALISED_HEADS = (1, 2, 4)


@numba.jit(**_NB)
def _project(W, P, e, j, lin, H):
    """lin [2H] = sum_h W[h, e] P[j, h, :] (score and value halves of pair e)."""
    for o in range(2 * H):
        lin[o] = 0.0
    for h in range(H):
        w = W[h, e]
        for o in range(2 * H):
            lin[o] += w * P[j, h, o]


def _make_kernels(heads: int):
    """(forward, backward) row kernels; ``heads`` > 0 compiles them for that H (a constant to
    numba, so its loops unroll), 0 for any H (read from W). Cached on disk per value."""

    @numba.jit(**_NB)
    def forward_rows(W, P, pos, bs, bv, recv, e0, e1, m, den, num):
        """Online softmax over pairs [e0, e1) in pair order (sequential in W and pos): per
        receiver j and head o the running maximum m, sum of exp(a - m) den and of exp(a - m) b num."""
        H = heads if heads > 0 else W.shape[0]
        ns = P.shape[0]
        lin = np.empty(2 * H, P.dtype)
        for e in range(e0, e1):
            j = recv[e]
            if j >= ns:   # a sink pair (padded slot): in no receiver's set
                continue
            _project(W, P, e, j, lin, H)
            for o in range(H):
                sa = lin[o] + pos[e, o] + bs[o]
                sb = lin[H + o] + bv[o]
                a = sa if sa > 0 else 0.0
                b = sb if sb > 0 else 0.0
                mo = m[j, o]
                if a > mo:
                    f = math.exp(mo - a)      # 0 for the first pair (mo = -inf)
                    den[j, o] = den[j, o] * f + 1.0
                    num[j, o] = num[j, o] * f + b
                    m[j, o] = a
                else:
                    ex = math.exp(a - mo)
                    den[j, o] += ex
                    num[j, o] += ex * b

    @numba.jit(**_NB)
    def backward_rows(W, P, pos, bs, bv, recv, m, den, r, gr, e0, e1, gW, gP, gpos, gbias):
        """Gradients for pairs [e0, e1): gW [H, E] and gpos [E, H] rows of these pairs, gP
        [Ns, H, 2H] and gbias [2, H] this thread's own sums. m, den, r: the forward's, merged."""
        H = heads if heads > 0 else W.shape[0]
        ns = P.shape[0]
        g2 = np.empty(2 * H, P.dtype)         # [ga; gb] of the pair
        lin = np.empty(2 * H, P.dtype)
        for e in range(e0, e1):
            j = recv[e]
            if j >= ns:
                continue
            _project(W, P, e, j, lin, H)
            for o in range(H):
                sa = lin[o] + pos[e, o] + bs[o]
                sb = lin[H + o] + bv[o]
                g = gr[j, o] * math.exp((sa if sa > 0 else 0.0) - m[j, o]) / den[j, o]    # gr_j * p_e
                bval = sb if sb > 0 else 0.0
                ga = g * (bval - r[j, o]) if sa > 0 else 0.0                   # d r / d a_e = p_e (b_e - r)
                gb = g if sb > 0 else 0.0                                      # d r / d b_e = p_e
                g2[o] = ga
                g2[H + o] = gb
                gpos[e, o] = ga
                gbias[0, o] += ga
                gbias[1, o] += gb
            for h in range(H):
                w = W[h, e]
                acc = 0.0
                for o in range(2 * H):
                    acc += g2[o] * P[j, h, o]
                    gP[j, h, o] += w * g2[o]
                gW[h, e] = acc

    return forward_rows, backward_rows


_KERNELS = {}


def _kernels(heads: int):
    """The row kernels for ``heads`` heads (specialised for :data:`SPECIALISED_HEADS`)."""
    key = heads if heads in SPECIALISED_HEADS else 0
    if key not in _KERNELS:
        _KERNELS[key] = _make_kernels(key)
    return _KERNELS[key]


def _ranges(num_pairs: int, k: int, workers: int):
    """Pair ranges of whole rows, one per worker (one range below PARALLEL_PAIRS pairs)."""
    if workers <= 1 or num_pairs < PARALLEL_PAIRS:
        return [(0, num_pairs)]
    rows = num_pairs // k
    b = np.linspace(0, rows, workers + 1).astype(np.int64) * k
    return [(int(x), int(y)) for x, y in zip(b[:-1], b[1:]) if y > x]


def _run(kernel, ranges, args_of):
    run_ranges(lambda a, b: kernel(*args_of(a, b)), ranges)


def merge_online(m: torch.Tensor, den: torch.Tensor, num: torch.Tensor, dtype: torch.dtype):
    """(r in ``dtype``, m, den, r in float64), each [Ns, H], from the threads' online softmax states
    m, den, num [T, Ns, H] (float64; the merge is exact). Receivers in no set get r = 0, den = 1."""
    if m.shape[0] > 1:
        M = m.amax(0)
        f = torch.where(m == float("-inf"), 0.0, torch.exp(m - M.clamp_min(torch.finfo(M.dtype).min)))
        den, num, m = (den * f).sum(0), (num * f).sum(0), M
    else:
        den, num, m = den[0], num[0], m[0]
    empty = den == 0
    r64 = torch.where(empty, 0.0, num / torch.where(empty, 1.0, den))
    return r64.to(dtype), m, torch.where(empty, 1.0, den), r64


class EdgeSoftmaxSum(torch.autograd.Function):
    """r [Ns, H] of the module docstring; inputs W [H, E], P [Ns, H, 2H], pos [E, H], bs [H], bv [H],
    recv [E] (each pair's receiver; >= Ns: a sink, in no set), k (pairs per row: threads split whole rows).

    Forward | backward | saved: the kernel ``forward_rows`` (:func:`_make_kernels`) over pair
    ranges, the threads' online softmaxes merged here | ``backward_rows``, which recomputes each
    pair's a and b | the inputs and per receiver the maximum, the sum and r ([Ns, H] each)."""

    @staticmethod
    def forward(ctx, W, P, pos, bs, bv, recv, k):
        ns, H = P.shape[0], W.shape[0]
        W, P, pos, bs, bv = (t.detach().contiguous() for t in (W, P, pos, bs, bv))
        ranges = _ranges(W.shape[1], k, torch.get_num_threads())
        T = len(ranges)
        m = torch.full((T, ns, H), float("-inf"), dtype=torch.float64)
        den = torch.zeros(T, ns, H, dtype=torch.float64)
        num = torch.zeros(T, ns, H, dtype=torch.float64)
        npa = [t.numpy() for t in (W, P, pos, bs, bv, recv)]
        bufs = [t.numpy() for t in (m, den, num)]
        slot = {rg: i for i, rg in enumerate(ranges)}
        _run(_kernels(H)[0], ranges, lambda a, b: (*npa, a, b, *(x[slot[(a, b)]] for x in bufs)))
        r, m, den, r64 = merge_online(m, den, num, W.dtype)
        ctx.save_for_backward(W, P, pos, bs, bv, recv, m, den, r64)
        ctx.k = k
        return r

    @staticmethod
    @once_differentiable
    def backward(ctx, gr):
        W, P, pos, bs, bv, recv, m, den, r = ctx.saved_tensors
        H = r.shape[1]
        gr = gr.contiguous().to(torch.float64)
        ranges = _ranges(W.shape[1], ctx.k, torch.get_num_threads())
        T = len(ranges)
        gW = torch.zeros_like(W)   # sink pairs get 0
        gpos = torch.zeros_like(pos)
        gP = torch.zeros(T, *P.shape, dtype=P.dtype)   # float64 sums: twice the cache footprint, ~1.4x slower here
        gbias = torch.zeros(T, 2, H, dtype=torch.float64)
        npa = [t.numpy() for t in (W, P, pos, bs, bv, recv, m, den, r, gr)]
        outs = [t.numpy() for t in (gW, gP, gpos, gbias)]
        slot = {rg: i for i, rg in enumerate(ranges)}
        _run(_kernels(H)[1], ranges,
             lambda a, b: (*npa, a, b, outs[0], outs[1][slot[(a, b)]], outs[2], outs[3][slot[(a, b)]]))
        dt = W.dtype
        gbias = gbias.sum(0).to(dt)
        return gW, gP.sum(0).to(dt), gpos, gbias[0], gbias[1], None, None


def supported(*tensors: torch.Tensor) -> bool:
    """Whether :func:`edge_softmax_sum` runs these tensors (CPU, float32/float64)."""
    return all(t.device.type == "cpu" and t.dtype in (torch.float32, torch.float64) for t in tensors)


def edge_softmax_sum(W: torch.Tensor, P: torch.Tensor, pos: torch.Tensor, bs: torch.Tensor, bv: torch.Tensor,
                     recv: torch.Tensor, k: int) -> torch.Tensor:
    """r [Ns, H] (module docstring); differentiable in W, P, pos, bs and bv. ``recv`` [E]: the
    receiver of each pair (row-major pairs i * k + s; a value >= Ns sends the pair nowhere)."""
    H = W.shape[0]
    if P.dim() != 3 or P.shape[1:] != (H, 2 * H) or pos.shape != (W.shape[1], H) or recv.shape != (W.shape[1],):
        raise ValueError(f"edge_softmax_sum: shapes W {tuple(W.shape)}, P {tuple(P.shape)}, pos {tuple(pos.shape)}, "
                         f"recv {tuple(recv.shape)} do not fit W [H, E], P [Ns, H, 2H], pos [E, H], recv [E]")
    if not supported(W, P, pos, bs, bv):
        raise ValueError("edge_softmax_sum: expects CPU float32/float64 tensors")
    dt = W.dtype
    return EdgeSoftmaxSum.apply(W, P.to(dt), pos.to(dt), bs.to(dt), bv.to(dt), recv.contiguous().long(), int(k))


__all__ = ["edge_softmax_sum", "EdgeSoftmaxSum", "merge_online", "supported", "pays", "PARALLEL_PAIRS"]
