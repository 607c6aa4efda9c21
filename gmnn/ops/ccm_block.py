"""A CCM block's whole edge stage in one pass over its pairs, forward and backward (numba, CPU).

For query row i, slot s (neighbour j = idx[i, s]) and head h of a CCM mixer with the ``edges``
inter-set (:class:`gmnn.models.mixers.CCMMixer`), the stage computes

    s_his = bo[h] + sum_c Wo[h, c] ReLU(member[j, c] + owner[i, c])       pair scores
    W_his = sum_{l : s < k_l} w_l softmax_{s' < k_l}(s_hi.)_s              the level fold
    u[i, h]   = sum_s W_his values[j, h]                                   the intra-set sum
    off[i, h] = sum_s W_his rel[i, s]                                      the values' position term
    a_is = ReLU(pos[i, s] + sum_h W_his P[j, h, :H] + bs),  b_is = ReLU(sum_h W_his P[j, h, H:] + bv)
    r[j]  = sum_{(i, s) in M^-1_j} softmax_{M^-1_j}(a)_is * b_is              the edges inter-set

(the tensor path: :class:`gmnn.models.scoring.PairScore`, :func:`gmnn.ops.fold_level_weights`,
:func:`gmnn.ops.gather_sum`, :func:`gmnn.ops.edge_softmax_sum` or the grouped products of
:mod:`gmnn.models.interset`: a dozen operators and several [H, n, K] tensors between them). Here a
row is scored, folded, summed and sent to its receivers in one go, with nothing per pair kept:
the receivers' softmax runs online (running maximum and sums per receiver and head, one state
per thread, merged exactly at the end, as :mod:`gmnn.ops.edge_mix`). The backward recomputes each
row from the inputs and the receivers' saved maximum, sum and result, then runs the inter-set's,
the sum's, the fold's and the score's gradients for that row in the same pass. Only the first
``kin`` slots of a row go to the inter-set; invalid (padded) slots are out of the fold when
``valid`` masks it and always out of the inter-set.

Rows split over ``torch.get_num_threads()`` Python threads (the kernels release the GIL); each
thread sums the gradients of shared tensors into its own buffer. CPU, float32 or float64.
"""

from __future__ import annotations

import math
from typing import Optional

import numba
import numpy as np
import torch
from torch.autograd.function import once_differentiable

from gmnn.ops.edge_mix import _run, merge_online
from gmnn.ops.score_fold import _row_fold, _row_levels, _row_ranges

_NB = dict(nopython=True, nogil=True, cache=True, fastmath={"reassoc", "contract", "nsz"})


@numba.jit(**_NB)
def _row_weights(sc, bounds, lw, ex, Z, coef, ok, pl, wr):
    """wr [H, K]: the folded weights of the row scored in sc; per head its fold state
    (ex, Z, coef; ok False: the level-by-level form, pl, was taken)."""
    H, K = sc.shape
    L = lw.shape[0]
    for h in range(H):
        ok[h] = _row_fold(sc, h, bounds, lw, ex[h], Z[h], coef[h])
        if ok[h]:
            for l in range(L):
                for s in range(bounds[l], bounds[l + 1]):
                    wr[h, s] = ex[h, s] * coef[h, l]
        else:
            _row_levels(sc, h, bounds, lw, pl)
            for s in range(K):
                acc = 0.0
                for l in range(L):
                    acc += lw[l] * pl[l, s]
                wr[h, s] = acc


@numba.jit(**_NB)
def _forward_range(member, owner, Wo, bo, bounds, lw, idx, valid, vfold, vrecv, v, rel, use_off, P, pos, bs, bv,
                   kin, order, r0, r1, u, off, m, den, num):
    """Rows order[r0:r1]: u and off of those rows; m, den, num [Ns, H] this thread's receiver states."""
    H, d = Wo.shape
    K = idx.shape[1]
    L = lw.shape[0]
    C = v.shape[1]
    c = C // H
    hid = np.empty(d, np.float64)
    sc = np.empty((H, K), np.float64)
    ex = np.empty((H, K), np.float64)
    Z = np.empty((H, L), np.float64)
    coef = np.empty((H, L), np.float64)
    ok = np.empty(H, np.bool_)
    pl = np.empty((L, K), np.float64)
    wr = np.empty((H, K), np.float64)
    acc = np.empty(C, np.float64)
    lin = np.empty(2 * H, np.float64)
    for t in range(r0, r1):
        i = order[t]
        for s in range(K):      # the pair scores (invalid slots -inf)
            if vfold and not valid[i, s]:
                for h in range(H):
                    sc[h, s] = -np.inf
                continue
            j = idx[i, s]
            for q in range(d):
                x = member[j, q] + owner[i, q]
                hid[q] = x if x > 0 else 0.0
            for h in range(H):
                a = 0.0
                for q in range(d):
                    a += Wo[h, q] * hid[q]
                sc[h, s] = a + bo[h]
        _row_weights(sc, bounds, lw, ex, Z, coef, ok, pl, wr)
        for q in range(C):
            acc[q] = 0.0
        for s in range(K):
            j = idx[i, s]
            for h in range(H):
                w = wr[h, s]
                o = h * c
                for q in range(c):
                    acc[o + q] += w * v[j, o + q]
        for q in range(C):
            u[i, q] = acc[q]
        if use_off:
            for h in range(H):
                x0 = 0.0
                x1 = 0.0
                x2 = 0.0
                for s in range(K):
                    w = wr[h, s]
                    x0 += w * rel[i, s, 0]
                    x1 += w * rel[i, s, 1]
                    x2 += w * rel[i, s, 2]
                off[i, h, 0] = x0
                off[i, h, 1] = x1
                off[i, h, 2] = x2
        for s in range(kin):
            if vrecv and not valid[i, s]:
                continue        # a padded slot: in no receiver's set
            j = idx[i, s]
            for o in range(2 * H):
                lin[o] = 0.0
            for h in range(H):
                w = wr[h, s]
                for o in range(2 * H):
                    lin[o] += w * P[j, h, o]
            e = i * kin + s
            for o in range(H):
                sa = lin[o] + pos[e, o] + bs[o]
                sb = lin[H + o] + bv[o]
                a = sa if sa > 0 else 0.0
                b = sb if sb > 0 else 0.0
                mo = m[j, o]
                if a > mo:
                    f = math.exp(mo - a)      # 0 for the receiver's first pair (mo = -inf)
                    den[j, o] = den[j, o] * f + 1.0
                    num[j, o] = num[j, o] * f + b
                    m[j, o] = a
                else:
                    f = math.exp(a - mo)
                    den[j, o] += f
                    num[j, o] += f * b


@numba.jit(**_NB)
def _backward_range(member, owner, Wo, bo, bounds, lw, idx, valid, vfold, vrecv, v, rel, use_off, P, pos, bs, bv,
                    kin, m, den, r, gu, goff, gr, order, r0, r1,
                    gmember, gowner, gWo, gbo, glw, gv, gP, gpos, gbias):
    """Gradients for rows order[r0:r1]: gowner and gpos rows of these rows; gmember, gWo, gbo, glw,
    gv, gP and gbias [2, H] this thread's own sums. m, den, r: the forward's receivers, merged."""
    H, d = Wo.shape
    K = idx.shape[1]
    L = lw.shape[0]
    C = v.shape[1]
    c = C // H
    hid = np.empty((K, d), np.float64)
    sc = np.empty((H, K), np.float64)
    ex = np.empty((H, K), np.float64)
    Z = np.empty((H, L), np.float64)
    coef = np.empty((H, L), np.float64)
    ok = np.empty(H, np.bool_)
    pl = np.empty((L, K), np.float64)
    wr = np.empty((H, K), np.float64)
    gw = np.empty((H, K), np.float64)      # d loss / d W of the row
    gs = np.empty((H, K), np.float64)      # d loss / d scores of the row
    lin = np.empty(2 * H, np.float64)
    g2 = np.empty(2 * H, np.float64)
    Pp = np.empty(L, np.float64)
    G = np.empty(L, np.float64)
    gh = np.empty(d, np.float64)
    for t in range(r0, r1):
        i = order[t]
        for s in range(K):      # the forward's scores and hidden features, recomputed
            j = idx[i, s]
            for q in range(d):
                x = member[j, q] + owner[i, q]
                hid[s, q] = x if x > 0 else 0.0
            if vfold and not valid[i, s]:
                for h in range(H):
                    sc[h, s] = -np.inf
                continue
            for h in range(H):
                a = 0.0
                for q in range(d):
                    a += Wo[h, q] * hid[s, q]
                sc[h, s] = a + bo[h]
        _row_weights(sc, bounds, lw, ex, Z, coef, ok, pl, wr)
        # d/dW of the intra-set sum and the position term; the sum's gradient to the values
        for s in range(K):
            j = idx[i, s]
            for h in range(H):
                o = h * c
                a = 0.0
                w = wr[h, s]
                for q in range(c):
                    a += gu[i, o + q] * v[j, o + q]
                    gv[j, o + q] += w * gu[i, o + q]
                if use_off:
                    a += goff[i, h, 0] * rel[i, s, 0] + goff[i, h, 1] * rel[i, s, 1] \
                        + goff[i, h, 2] * rel[i, s, 2]
                gw[h, s] = a
        # the inter-set's pairs
        for s in range(kin):
            if vrecv and not valid[i, s]:
                continue
            j = idx[i, s]
            for o in range(2 * H):
                lin[o] = 0.0
            for h in range(H):
                w = wr[h, s]
                for o in range(2 * H):
                    lin[o] += w * P[j, h, o]
            e = i * kin + s
            for o in range(H):
                sa = lin[o] + pos[e, o] + bs[o]
                sb = lin[H + o] + bv[o]
                g = gr[j, o] * math.exp((sa if sa > 0 else 0.0) - m[j, o]) / den[j, o]   # gr_j * p_e
                bval = sb if sb > 0 else 0.0
                ga = g * (bval - r[j, o]) if sa > 0 else 0.0                         # p_e (b_e - r_j)
                gb = g if sb > 0 else 0.0
                g2[o] = ga
                g2[H + o] = gb
                gpos[e, o] = ga
                gbias[0, o] += ga
                gbias[1, o] += gb
            for h in range(H):
                w = wr[h, s]
                a = 0.0
                for o in range(2 * H):
                    a += g2[o] * P[j, h, o]
                    gP[j, h, o] += w * g2[o]
                gw[h, s] += a
        # the fold's backward (as gmnn.ops.score_fold's), per head
        for h in range(H):
            if ok[h]:
                a = 0.0
                for l in range(L):
                    for s in range(bounds[l], bounds[l + 1]):
                        a += gw[h, s] * ex[h, s]
                    Pp[l] = a
                a = 0.0
                for l in range(L - 1, -1, -1):
                    pz = Pp[l] / Z[h, l]
                    glw[l] += pz
                    a += -(lw[l] / Z[h, l]) * pz
                    G[l] = a
                for l in range(L):
                    for s in range(bounds[l], bounds[l + 1]):
                        gs[h, s] = ex[h, s] * (gw[h, s] * coef[h, l] + G[l])
            else:
                _row_levels(sc, h, bounds, lw, pl)
                for s in range(K):
                    gs[h, s] = 0.0
                for l in range(L):
                    dot = 0.0
                    for s in range(bounds[l + 1]):
                        dot += pl[l, s] * gw[h, s]
                    glw[l] += dot
                    for s in range(bounds[l + 1]):
                        gs[h, s] += lw[l] * pl[l, s] * (gw[h, s] - dot)
        # the score's backward
        for s in range(K):
            if vfold and not valid[i, s]:
                continue
            j = idx[i, s]
            for q in range(d):
                gh[q] = 0.0
            for h in range(H):
                g = gs[h, s]
                gbo[h] += g
                for q in range(d):
                    gWo[h, q] += g * hid[s, q]
                    gh[q] += g * Wo[h, q]
            for q in range(d):
                if hid[s, q] > 0:
                    gmember[j, q] += gh[q]
                    gowner[i, q] += gh[q]


class CCMEdges(torch.autograd.Function):
    """(u [n, C], off [n, H, 3], r [Ns, H]) of the module docstring (forward | backward | saved):
    :func:`_forward_range` over row ranges, the threads' receiver states merged | :func:`_backward_range`,
    which recomputes every row | the inputs and per receiver the maximum, the sum and r ([Ns, H])."""

    @staticmethod
    def forward(ctx, member, owner, Wo, bo, lw, values, P, pos, bs, bv, idx, valid, rel, bounds, kin, vfold, order):
        dt = member.dtype
        member, owner, Wo, bo, values, P, pos, bs, bv = (
            t.detach().to(dt).contiguous() for t in (member, owner, Wo, bo, values, P, pos, bs, bv))
        n, K = idx.shape
        H = Wo.shape[0]
        ns, C = P.shape[0], values.shape[1]
        use_valid = valid is not None
        vv = valid.contiguous() if use_valid else torch.ones(1, 1, dtype=torch.bool)
        use_off = rel is not None
        rr = rel.detach().to(dt).contiguous() if use_off else member.new_zeros(1, 1, 3)
        lw64 = lw.detach().to(torch.float64).contiguous()
        ranges = _row_ranges(n, K, torch.get_num_threads())
        T = len(ranges)
        u = member.new_empty(n, C)
        off = member.new_zeros(n if use_off else 1, H, 3)
        m = torch.full((T, ns, H), float("-inf"), dtype=torch.float64)
        den = torch.zeros(T, ns, H, dtype=torch.float64)
        num = torch.zeros(T, ns, H, dtype=torch.float64)
        ins = [t.numpy() for t in (member, owner, Wo, bo)] + [bounds, lw64.numpy(), idx.numpy(), vv.numpy(),
                                                               bool(vfold and use_valid), use_valid]
        order = torch.arange(n) if order is None else order.contiguous().long()
        ins += [values.numpy(), rr.numpy(), use_off] + [t.numpy() for t in (P, pos, bs, bv)] + [int(kin), order.numpy()]
        outs = [u.numpy(), off.numpy()]
        bufs = [t.numpy() for t in (m, den, num)]
        slot = {rg: t for t, rg in enumerate(ranges)}
        _run(_forward_range, ranges, lambda a, b: (*ins, a, b, *outs, *(x[slot[(a, b)]] for x in bufs)))
        r, m, den, r64 = merge_online(m, den, num, dt)
        ctx.save_for_backward(member, owner, Wo, bo, lw, values, P, pos, bs, bv, idx, vv, rr, m, den, r64, order)
        ctx.flags = (bounds, int(kin), bool(vfold and use_valid), use_valid, use_off)
        return u, (off if use_off else None), r

    @staticmethod
    @once_differentiable
    def backward(ctx, gu, goff, gr):
        member, owner, Wo, bo, lw, values, P, pos, bs, bv, idx, vv, rr, m, den, r, order = ctx.saved_tensors
        bounds, kin, vfold, vrecv, use_off = ctx.flags
        dt = member.dtype
        n, K = idx.shape
        H, d = Wo.shape
        ns, C = P.shape[0], values.shape[1]
        gu = torch.zeros(n, C, dtype=dt) if gu is None else gu.to(dt).contiguous()
        goff = goff.to(dt).contiguous() if use_off and goff is not None else member.new_zeros(n if use_off else 1, H, 3)
        gr = torch.zeros(ns, H, dtype=torch.float64) if gr is None else gr.to(torch.float64).contiguous()
        ranges = _row_ranges(n, K, torch.get_num_threads())
        T = len(ranges)
        gmember = torch.zeros(T, *member.shape, dtype=dt)
        gowner = torch.zeros_like(owner)
        gWo = torch.zeros(T, H, d, dtype=torch.float64)
        gbo = torch.zeros(T, H, dtype=torch.float64)
        glw = torch.zeros(T, lw.shape[0], dtype=torch.float64)
        gv = torch.zeros(T, ns, C, dtype=dt)
        gP = torch.zeros(T, *P.shape, dtype=dt)
        gpos = torch.zeros_like(pos)        # padded slots' pairs get 0
        gbias = torch.zeros(T, 2, H, dtype=torch.float64)
        ins = [t.numpy() for t in (member, owner, Wo, bo)] + [bounds, lw.detach().to(torch.float64).numpy(),
                                                               idx.numpy(), vv.numpy(), vfold, vrecv]
        ins += [values.numpy(), rr.numpy(), use_off] + [t.numpy() for t in (P, pos, bs, bv)] + [kin]
        ins += [t.numpy() for t in (m, den, r, gu, goff, gr, order)]
        per = [t.numpy() for t in (gmember, gowner, gWo, gbo, glw, gv, gP, gpos, gbias)]
        slot = {rg: t for t, rg in enumerate(ranges)}

        def args_of(a, b):
            t = slot[(a, b)]
            return (*ins, a, b, per[0][t], per[1], per[2][t], per[3][t], per[4][t], per[5][t], per[6][t], per[7],
                    per[8][t])

        _run(_backward_range, ranges, args_of)
        gbias = gbias.sum(0).to(dt)
        return (gmember.sum(0), gowner, gWo.sum(0).to(dt), gbo.sum(0).to(dt), glw.sum(0).to(lw.dtype),
                gv.sum(0), gP.sum(0), gpos, gbias[0], gbias[1], None, None, None, None, None, None, None)


def supported(*tensors: torch.Tensor) -> bool:
    """Whether :func:`ccm_edges` runs these tensors (CPU, float32/float64)."""
    return all(t.device.type == "cpu" and t.dtype in (torch.float32, torch.float64) for t in tensors)


def ccm_edges(member, owner, Wo, bo, ks, level_weights, values, P, pos, bs, bv, idx, valid=None, rel=None,
              kin=None, mask_fold: bool = True, order=None):
    """(u [n, C], off [n, H, 3] or None, r [Ns, H]) of the module docstring.

    member [Ns, d], owner [n, d], Wo [H, d], bo [H]: the pair score (:class:`~gmnn.models.scoring.PairScore`'s
    node terms and output layer); levels ``ks`` (increasing, ks[-1] = K) with ``level_weights`` [L];
    values [Ns, C]; P [Ns, H, 2H] the values' projection by the inter-set's score and value maps;
    pos [n * kin, H] its position scores; bs, bv [H] its biases; idx [n, K]; valid [n, K] bool or None
    (no padding); rel [n, K, 3] the offsets whose weighted sum is ``off`` (None: off is None);
    ``kin`` (default K): the slots per row that go to the inter-set; ``mask_fold``: the fold leaves
    out invalid slots (the inter-set always does). ``order`` [n]: the order in which the rows are
    processed (a permutation; None: 0 ... n - 1): an order that keeps neighbouring rows together
    (:func:`locality_order`) keeps the rows they gather in cache (the same numbers up to rounding).
    Differentiable in every float tensor but rel.
    """
    ks = [int(k) for k in ks]
    n, K = idx.shape
    H = Wo.shape[0]
    kin = K if kin is None else int(kin)
    ns, C = values.shape
    if (K != ks[-1] or owner.shape[0] != n or member.shape[1] != owner.shape[1] or member.shape[1] != Wo.shape[1]
            or P.shape != (ns, H, 2 * H) or C % H or not 1 <= kin <= K or pos.shape != (n * kin, H)
            or (valid is not None and valid.shape != (n, K)) or (rel is not None and rel.shape != (n, K, 3))):
        raise ValueError(f"ccm_edges: shapes member {tuple(member.shape)}, owner {tuple(owner.shape)}, Wo "
                         f"{tuple(Wo.shape)}, values {tuple(values.shape)}, P {tuple(P.shape)}, pos "
                         f"{tuple(pos.shape)}, idx {tuple(idx.shape)}, levels {ks}, kin {kin} do not fit member "
                         "[Ns, d], owner [n, d], Wo [H, d], values [Ns, C], P [Ns, H, 2H], pos [n * kin, H], "
                         "idx [n, K = the largest level], valid [n, K], rel [n, K, 3]")
    if not supported(member, owner, Wo, bo, values, P, pos, bs, bv):
        raise ValueError("ccm_edges: expects CPU float32/float64 tensors")
    bounds = np.array([0] + ks, np.int64)
    return CCMEdges.apply(member, owner, Wo, bo, level_weights, values, P, pos, bs, bv, idx.contiguous().long(),
                          None if valid is None else valid.contiguous(), rel, bounds, kin, bool(mask_fold), order)


def locality_order(pos: torch.Tensor, batch: Optional[torch.Tensor] = None, bits: int = 10) -> torch.Tensor:
    """[N] a permutation of the nodes along a Morton (Z-order) curve of their positions, graph by
    graph: nodes close in space come close in the order, so a kernel that walks its rows in it
    finds the neighbours' rows in cache. pos [N, 3] (any range; scaled to the batch's box)."""
    if pos.shape[0] == 0:
        return torch.zeros(0, dtype=torch.long)
    p = pos.detach().to(torch.float64)
    lo, hi = p.amin(0), p.amax(0)
    q = ((p - lo) / (hi - lo).clamp_min(1e-12) * (2 ** bits - 1)).long()
    code = torch.zeros(p.shape[0], dtype=torch.long, device=p.device)
    for b in range(bits):
        for dim in range(3):
            code |= ((q[:, dim] >> b) & 1) << (3 * b + dim)
    if batch is not None:
        code += batch.long() << (3 * bits)
    return torch.argsort(code)


__all__ = ["ccm_edges", "CCMEdges", "locality_order", "supported"]
