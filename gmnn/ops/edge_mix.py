"""PointMixer's inter-set softmax and sum over the inverse map of a weighted gather, fused (numba, CPU).

For a CCM intra-set mixing with per-edge terms m_e = W[h, e] * values[j] (pair e = (i, s),
neighbour j = idx[i, s], head h owning its channels), the edge inter-set
(:class:`gmnn.models.interset.EdgeInterSet`) needs, per pair and head o,

    a_e = ReLU(pos_e + sum_h W[h, e] P[j, h, o]     + bs)     (score)
    b_e = ReLU(        sum_h W[h, e] P[j, h, H + o] + bv)     (value)
    r_j = sum_{e in M^-1_j} softmax_{M^-1_j}(a)_e * b_e       [H]

with P [Ns, H, 2H] the per-node projection of the values by the score and value maps
(the maps are linear in m). The receiver of pair e is the very j whose projection it
reads, so one receiver's whole inverse set works with one P[j]: :func:`edge_softmax_sum`
runs receiver by receiver over the receiver-sorted pairs (the inverse map's ``perm`` /
``ptr``), with no [E, H] or [E, C] tensor in the forward, and its backward recomputes
a and b instead of saving them (it saves only the inputs and r). Each receiver's pairs
are its own, so the receivers split over threads without write conflicts.

Compiled kernels release the GIL; work is split over ``torch.get_num_threads()``
Python threads (as :mod:`gmnn.ops.knn_grid`). CPU tensors, float32 or float64.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from torch.autograd.function import once_differentiable

from gmnn.ops.knn_grid import _executor

_NB = dict(nopython=True, nogil=True, cache=True, fastmath=False)

# Below this many pairs one thread runs the whole call (thread hand-off costs ~50 us).
PARALLEL_PAIRS = 1 << 14


@numba.jit(**_NB)
def _forward_range(W, P, pos, bs, bv, perm, ptr, j0, j1, r):
    """r[j] for receivers j in [j0, j1) (W [H, E], P [Ns, H, 2H], pos [E, H])."""
    H = W.shape[0]
    mmax = 0
    for j in range(j0, j1):
        mmax = max(mmax, ptr[j + 1] - ptr[j])
    a = np.empty((mmax, H), W.dtype)
    b = np.empty((mmax, H), W.dtype)
    for j in range(j0, j1):
        p0 = ptr[j]
        m = ptr[j + 1] - p0
        if m == 0:
            for o in range(H):
                r[j, o] = 0.0
            continue
        for t in range(m):
            e = perm[p0 + t]
            for o in range(H):
                sa = pos[e, o] + bs[o]
                sb = bv[o]
                for h in range(H):
                    w = W[h, e]
                    sa += w * P[j, h, o]
                    sb += w * P[j, h, H + o]
                a[t, o] = sa if sa > 0 else 0.0
                b[t, o] = sb if sb > 0 else 0.0
        for o in range(H):
            mx = a[0, o]
            for t in range(1, m):
                if a[t, o] > mx:
                    mx = a[t, o]
            den = 0.0
            num = 0.0
            for t in range(m):
                ex = np.exp(a[t, o] - mx)
                den += ex
                num += ex * b[t, o]
            r[j, o] = num / den


@numba.jit(**_NB)
def _backward_range(W, P, pos, bs, bv, perm, ptr, r, gr, j0, j1, gW, gP, gpos, gbias):
    """Gradients of r for receivers [j0, j1): gW [H, E], gP [Ns, H, 2H], gpos [E, H]
    (pairs of these receivers only) and gbias [2, H] (this range's sums)."""
    H = W.shape[0]
    mmax = 0
    for j in range(j0, j1):
        mmax = max(mmax, ptr[j + 1] - ptr[j])
    a = np.empty((mmax, H), W.dtype)
    b = np.empty((mmax, H), W.dtype)
    for j in range(j0, j1):
        p0 = ptr[j]
        m = ptr[j + 1] - p0
        if m == 0:
            continue
        for t in range(m):
            e = perm[p0 + t]
            for o in range(H):
                sa = pos[e, o] + bs[o]
                sb = bv[o]
                for h in range(H):
                    w = W[h, e]
                    sa += w * P[j, h, o]
                    sb += w * P[j, h, H + o]
                # keep the pre-activations' signs: ReLU's gradient is 0 at and below 0
                a[t, o] = sa if sa > 0 else -1.0
                b[t, o] = sb if sb > 0 else -1.0
        for o in range(H):
            mx = 0.0  # a >= 0 after the ReLU and every set holds a pair: the maximum is >= 0
            for t in range(m):
                if a[t, o] > mx:
                    mx = a[t, o]
            den = 0.0
            for t in range(m):
                den += np.exp(max(a[t, o], 0.0) - mx)
            g = gr[j, o]
            rj = r[j, o]
            for t in range(m):
                e = perm[p0 + t]
                bt = max(b[t, o], 0.0)
                p = np.exp(max(a[t, o], 0.0) - mx) / den
                gb = g * p if b[t, o] > 0 else 0.0                 # d r / d b_e = p_e
                ga = g * p * (bt - rj) if a[t, o] > 0 else 0.0    # d r / d a_e = p_e (b_e - r)
                gpos[e, o] = ga
                gbias[0, o] += ga
                gbias[1, o] += gb
                for h in range(H):
                    w = W[h, e]
                    gW[h, e] += ga * P[j, h, o] + gb * P[j, h, H + o]
                    gP[j, h, o] += w * ga
                    gP[j, h, H + o] += w * gb


def _ranges(ptr: np.ndarray, num_receivers: int, workers: int):
    """Receiver ranges of about equal pair counts, one per worker."""
    total = int(ptr[num_receivers])
    if workers <= 1 or total < PARALLEL_PAIRS:
        return [(0, num_receivers)]
    cuts = np.searchsorted(ptr[: num_receivers + 1], np.linspace(0, total, workers + 1)[1:-1])
    bounds = [0] + [int(c) for c in cuts] + [num_receivers]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def _run(kernel, ranges, *args):
    if len(ranges) == 1:
        kernel(*args[0](*ranges[0]))
        return
    jobs = [_executor(len(ranges)).submit(kernel, *args[0](a, b)) for a, b in ranges]
    for j in jobs:
        j.result()


class EdgeSoftmaxSum(torch.autograd.Function):
    """r [Ns, H] of the module docstring; inputs W [H, E], P [Ns, H, 2H], pos [E, H], bs [H], bv [H],
    perm [E'] / ptr [>= Ns + 1] of the receiver-sorted pairs (receivers >= Ns, e.g. a sink, are skipped)."""

    @staticmethod
    def forward(ctx, W, P, pos, bs, bv, perm, ptr):
        ns = P.shape[0]
        W, P, pos, bs, bv = (t.detach().contiguous() for t in (W, P, pos, bs, bv))
        r = W.new_empty(ns, W.shape[0])
        npa = [t.numpy() for t in (W, P, pos, bs, bv, perm, ptr)]
        ranges = _ranges(npa[6], ns, torch.get_num_threads())
        rn = r.numpy()
        _run(_forward_range, ranges, lambda a, b: (*npa, a, b, rn))
        ctx.save_for_backward(W, P, pos, bs, bv, perm, ptr, r)
        return r

    @staticmethod
    @once_differentiable
    def backward(ctx, gr):
        W, P, pos, bs, bv, perm, ptr, r = ctx.saved_tensors
        ns, H = r.shape
        gr = gr.contiguous().to(W.dtype)
        gW = torch.zeros_like(W)   # pairs in no receiver's set (the sink) get 0
        gP = torch.zeros_like(P)
        gpos = torch.zeros_like(pos)
        npa = [t.numpy() for t in (W, P, pos, bs, bv, perm, ptr, r, gr)]
        ranges = _ranges(npa[6], ns, torch.get_num_threads())
        gbias = torch.zeros(len(ranges), 2, H, dtype=W.dtype)
        outs = [t.numpy() for t in (gW, gP, gpos)]
        gb = gbias.numpy()
        idx = {rg: i for i, rg in enumerate(ranges)}
        _run(_backward_range, ranges, lambda a, b: (*npa, a, b, *outs, gb[idx[(a, b)]]))
        gbias = gbias.sum(0)
        return gW, gP, gpos, gbias[0], gbias[1], None, None


def supported(*tensors: torch.Tensor) -> bool:
    """Whether :func:`edge_softmax_sum` runs these tensors (CPU, float32/float64)."""
    return all(t.device.type == "cpu" and t.dtype in (torch.float32, torch.float64) for t in tensors)


def edge_softmax_sum(W: torch.Tensor, P: torch.Tensor, pos: torch.Tensor, bs: torch.Tensor, bv: torch.Tensor,
                     perm: torch.Tensor, ptr: torch.Tensor) -> torch.Tensor:
    """r [Ns, H] (module docstring); differentiable in W, P, pos, bs and bv."""
    H = W.shape[0]
    if P.dim() != 3 or P.shape[1:] != (H, 2 * H) or pos.shape != (W.shape[1], H):
        raise ValueError(f"edge_softmax_sum: shapes W {tuple(W.shape)}, P {tuple(P.shape)}, pos {tuple(pos.shape)} "
                         f"do not fit W [H, E], P [Ns, H, 2H], pos [E, H]")
    if not supported(W, P, pos, bs, bv):
        raise ValueError("edge_softmax_sum: expects CPU float32/float64 tensors")
    dt = W.dtype
    return EdgeSoftmaxSum.apply(W, P.to(dt), pos.to(dt), bs.to(dt), bv.to(dt), perm.contiguous(), ptr.contiguous())


__all__ = ["edge_softmax_sum", "EdgeSoftmaxSum", "supported", "PARALLEL_PAIRS"]
