"""Exact kNN on a uniform cell grid, compiled with numba: the ``grid`` backend of :func:`gmnn.ops.knn`.

Event graphs fill a box evenly enough (integer pixels of a 346 x 260 sensor over
a time window, normalised to [0, 1)^3) that a uniform grid of cells holding a few
points each (counting sort, O(N)) finds the k nearest neighbours by a radius
search: every point within a squared radius T is collected from the cells the
ball reaches (one contiguous run of points per x-y column of cells); with at
least k of them the k nearest are among them, else T grows and the query is
redone. T starts from the previous query's k-th distance (queries run in cell
order), and the collected ~1.4 k candidates are ordered by a linear bucket sort.
Nothing relies on the lattice for correctness: any finite positions give the
exact result, only the speed depends on how evenly they fill their bounding box.

Order rule (stricter than the other backends'): each row is sorted by the
squared distance computed in the input dtype as ``((d_0^2 + d_1^2) + d_2^2) ...``
(the sum in coordinate order), ties by the smaller source index; graphs with
fewer than k source points repeat their farthest neighbour (the common padding
rule of :mod:`gmnn.ops.knn`). The result is therefore identical to a brute force
that sorts by (that distance, index); :func:`gmnn.ops.knn` then moves each point
to the front of its own row where duplicates (distance 0) came before it (self first).

The grid spans the first three coordinates; further ones only add to the
distance (the bound uses the gridded ones, so it stays a lower bound).
Parallelism: the compiled kernels release the GIL and the queries are split over
``torch.get_num_threads()`` Python threads (no numba threading layer, so it
composes with torch's OpenMP pool and with callers' own threads).
"""

from __future__ import annotations

import math

import numpy as np
import torch

import numba

from gmnn.threads import run_ranges

# Mean number of source points per cell: 2-3 measured best for k = 64 on 10000 event
# points (benchmarks/ops_bench.py); fewer cells cost distance work, more cost cell visits.
POINTS_PER_CELL = 2.5
# Below this many output neighbours (N_query * k) one thread does the whole query.
PARALLEL_WORK = 1 << 15

# Slack on cell boundaries, in cells: a point's cell and the query's bounds are computed in
# float64 and may round differently at a boundary; scanning 1e-6 of a cell more covers it.
_SLACK = 1e-6

_NB = dict(nopython=True, nogil=True, cache=True)


@numba.jit(**_NB)
def _cells(pts, lo, inv_h, dims):
    """Cell index of every point (row-major over the 3 axes; outside points are clamped)."""
    n, d = pts.shape
    cell = np.empty(n, np.int64)
    for i in range(n):
        c = 0
        for a in range(3):
            v = 0
            if a < d and dims[a] > 1:
                f = (np.float64(pts[i, a]) - lo[a]) * inv_h[a]
                v = int(math.floor(min(max(f, 0.0), dims[a] - 1.0)))
            c = c * dims[a] + v
        cell[i] = c
    return cell


@numba.jit(**_NB)
def _build(s, lo, inv_h, dims):
    """Counting sort of the source points into cells: (start [C + 1], order [ns])."""
    ns = s.shape[0]
    ncell = dims[0] * dims[1] * dims[2]
    cell = _cells(s, lo, inv_h, dims)
    counts = np.zeros(ncell + 1, np.int64)
    for i in range(ns):
        counts[cell[i] + 1] += 1
    for c in range(ncell):
        counts[c + 1] += counts[c]
    order = np.empty(ns, np.int64)
    fill = counts[:-1].copy()
    for i in range(ns):
        c = cell[i]
        order[fill[c]] = i
        fill[c] += 1
    return counts, order


@numba.jit(**_NB)
def _worse(d1, i1, d2, i2):
    """(d1, i1) comes after (d2, i2) in the order rule: larger distance, then larger index."""
    return d1 > d2 or (d1 == d2 and i1 > i2)


@numba.jit(**_NB)
def _bucket_sort(bd, bi, n, sd, si, counts):
    """(sd, si)[:n] = (bd, bi)[:n] sorted by (distance, index).

    A counting sort into n buckets of equal distance width, then one insertion-sort
    pass, which only moves entries within their bucket (about one each): linear
    time with few mispredicted branches, where a comparison sort of ~100 entries
    per query costs more than the whole search.
    """
    top = bd[0]
    for e in range(1, n):
        top = max(top, bd[e])
    scale = n / np.float64(top) if top > 0 else 0.0
    for b in range(n + 1):
        counts[b] = 0
    for e in range(n):
        b = min(int(np.float64(bd[e]) * scale), n - 1)
        counts[b + 1] += 1
    for b in range(n):
        counts[b + 1] += counts[b]
    for e in range(n):
        b = min(int(np.float64(bd[e]) * scale), n - 1)
        pos = counts[b]
        counts[b] += 1
        sd[pos] = bd[e]
        si[pos] = bi[e]
    for e in range(1, n):
        dist, j = sd[e], si[e]
        pos = e
        while pos > 0 and _worse(sd[pos - 1], si[pos - 1], dist, j):
            sd[pos] = sd[pos - 1]
            si[pos] = si[pos - 1]
            pos -= 1
        sd[pos] = dist
        si[pos] = j


@numba.jit(**_NB)
def _axis_cells(c, r, lo, h, g):
    """First and last cell along one axis that overlap [c - r, c + r] (clamped to the grid)."""
    if g == 1 or h <= 0:
        return 0, 0
    if r == np.inf:
        return 0, g - 1
    r = r + _SLACK * h  # covers the rounding of cell boundaries
    # clamp in float first: a huge radius must not overflow the integer conversion
    a = int(math.floor(min(max((c - r - lo) / h, -1.0), g)))
    b = int(math.floor(min(max((c + r - lo) / h, -1.0), g)))
    return max(a, 0), min(b, g - 1)


@numba.jit(**_NB)
def _gap(c, cell, lo, h, g):
    """Distance along one axis from coordinate c to a cell's slab (0 inside; 0 for a single cell)."""
    if g == 1 or h <= 0:
        return 0.0
    left = lo + cell * h - c
    right = c - (lo + (cell + 1) * h)
    return max(left - _SLACK * h, right - _SLACK * h, 0.0)


@numba.jit(**_NB)
def _collect(q, i, qv, R, T, ss, order, start, lo, h, dims, bd, bi):
    """Every source within squared distance T of query row i, into (bd, bi); returns their count.

    Scans, per (x, y) column of cells that the ball of radius R (T with its rounding
    margin) reaches, the contiguous run of points of the z cells it reaches. Writes
    only the first ``bd.shape[0]`` and still counts the rest: a count above the
    buffer tells the caller to grow it and scan again. (The buffers are arguments,
    never reassigned here: growing them inside this loop measured 2.3x slower.)
    """
    ns, d = ss.shape
    gx, gy, gz = dims[0], dims[1], dims[2]
    cap = bd.shape[0]
    if d == 3:
        q0_, q1_, q2_ = q[i, 0], q[i, 1], q[i, 2]
    else:
        q0_ = q1_ = q2_ = q[i, 0]
    count = 0
    x0, x1 = _axis_cells(qv[0], R, lo[0], h[0], gx)
    for cx in range(x0, x1 + 1):
        gapx = _gap(qv[0], cx, lo[0], h[0], gx)
        rem_x = R * R - gapx * gapx
        if rem_x < 0:
            continue
        y0, y1 = _axis_cells(qv[1], math.sqrt(rem_x), lo[1], h[1], gy)
        for cy in range(y0, y1 + 1):
            gapy = _gap(qv[1], cy, lo[1], h[1], gy)
            rem_y = rem_x - gapy * gapy
            if rem_y < 0:
                continue
            z0, z1 = _axis_cells(qv[2], math.sqrt(rem_y), lo[2], h[2], gz)
            col = (cx * gy + cy) * gz
            for p in range(start[col + z0], start[col + z1 + 1]):
                if d == 3:
                    dx, dy, dz = q0_ - ss[p, 0], q1_ - ss[p, 1], q2_ - ss[p, 2]
                    dist = dx * dx + dy * dy + dz * dz
                else:
                    diff = q[i, 0] - ss[p, 0]
                    dist = diff * diff
                    for a in range(1, d):
                        diff = q[i, a] - ss[p, a]
                        dist += diff * diff
                if dist <= T:
                    if count < cap:
                        bd[count] = dist
                        bi[count] = order[p]
                    count += 1
    return count


@numba.jit(**_NB)
def _query_range(q, ss, order, start, lo, h, dims, kk, k, margin, guess, offset, out, qorder, q0, q1):
    """Rows qorder[q0:q1] of ``out`` [nq, k]: the kk nearest sorted sources (+ offset), padded to k.

    Radius search then selection: every point within the squared radius T is
    collected (:func:`_collect`); with at least kk of them the k nearest are among
    them (exact), else T grows and the query is redone. T starts at the previous
    query's k-th distance (queries run in cell order, so neighbours have similar
    densities), slightly enlarged.
    ``ss``: the source points in cell order (``order`` maps back to their indices).
    ``margin``: relative slack on the search radius, which covers the rounding of
    the distances (input dtype) and of the cell boundaries (float64).
    """
    d = ss.shape[1]
    cap = max(4 * kk, 64)
    bd = np.empty(cap, ss.dtype)
    bi = np.empty(cap, np.int64)
    sd = np.empty(cap, ss.dtype)
    si = np.empty(cap, np.int64)
    nbucket = np.empty(cap + 1, np.int64)
    qv = np.zeros(3, np.float64)
    T = guess
    for r in range(q0, q1):
        i = qorder[r]
        for a in range(3):
            qv[a] = np.float64(q[i, a]) if a < d else 0.0
        while True:
            R = math.sqrt(T * (1.0 + margin)) * (1.0 + margin) if T < np.inf else np.inf
            count = _collect(q, i, qv, R, T, ss, order, start, lo, h, dims, bd, bi)
            if count > bd.shape[0]:   # the buffers were too small: grow them, scan again
                bd = np.empty(2 * count, ss.dtype)
                bi = np.empty(2 * count, np.int64)
                sd = np.empty(2 * count, ss.dtype)
                si = np.empty(2 * count, np.int64)
                nbucket = np.empty(2 * count + 1, np.int64)
                continue
            if count >= kk or T == np.inf:
                break
            # too few: enlarge the ball by the missing volume (and at least 1.5x in radius)
            grow = max(2.25, (1.2 * kk / max(count, 1)) ** (2.0 / 3.0))
            T = T * grow if T > 0 else np.inf
        # the collected points sorted by (distance, index): the first kk are the result
        _bucket_sort(bd, bi, count, sd, si, nbucket)
        for j in range(kk):
            out[i, j] = si[j] + offset
        last = si[kk - 1]
        kth = np.float64(sd[kk - 1])
        for j in range(kk, k):
            out[i, j] = last + offset
        T = kth * 1.3 if kth > 0 else guess


# -- grid layout ----------------------------------------------------------------------
def _layout(s: np.ndarray):
    """Box origin, cell sizes and cell counts per axis (3 axes; unused ones get one cell)."""
    ns, d = s.shape
    lo = np.zeros(3)
    ext = np.zeros(3)
    if ns:
        g = min(d, 3)
        lo[:g] = s[:, :g].min(0)
        ext[:g] = s[:, :g].max(0).astype(np.float64) - lo[:g]
    live = ext > 0
    cells = max(1.0, ns / POINTS_PER_CELL)
    dims = np.ones(3, np.int64)
    if live.any():
        side = (np.prod(ext[live]) / cells) ** (1.0 / live.sum())
        # no axis gets more cells than there are points (flat boxes stay cheap)
        dims[live] = np.clip(np.ceil(ext[live] / side), 1, max(1, ns)).astype(np.int64)
    h = np.where(live, ext / dims, 0.0)
    # a point at the box's upper face falls into the last cell (clamped in _build)
    inv_h = np.where(h > 0, 1.0 / np.where(h > 0, h, 1.0), 0.0)
    return lo, h, inv_h, dims


_MARGIN = {np.dtype(np.float32): 1e-5, np.dtype(np.float64): 1e-12}
def _first_guess(ext: np.ndarray, ns: int, kk: int) -> float:
    """Squared radius holding about kk points if they filled their box evenly (a start; any value is exact)."""
    live = ext[ext > 0]
    if live.size == 0:
        return 1.0  # every point at one position: all distances are 0
    side = (np.prod(live) * kk / max(ns, 1)) ** (1.0 / live.size)
    return float((0.6 * side) ** 2) or 1e-30


def search(s: np.ndarray, q: np.ndarray, kk: int, k: int, offset: int, out: np.ndarray,
           same: bool = False) -> None:
    """Write the ``kk`` nearest of ``s`` for every row of ``q`` (+ ``offset``), padded to ``k``, into ``out``.

    ``same``: q is s (a self query), whose cell order is the sources' own.
    """
    nq = q.shape[0]
    if nq == 0:
        return
    lo, h, inv_h, dims = _layout(s)
    start, order = _build(s, lo, inv_h, dims)
    ss = np.ascontiguousarray(s[order])
    qorder = order if same else np.argsort(_cells(q, lo, inv_h, dims), kind="stable")
    margin = _MARGIN[s.dtype]
    guess = _first_guess(h * dims, s.shape[0], kk)
    workers = max(1, torch.get_num_threads())
    args = (q, ss, order, start, lo, h, dims, kk, k, margin, guess, offset, out, qorder)
    if workers == 1 or nq * k < PARALLEL_WORK:
        _query_range(*args, 0, nq)
        return
    bounds = np.linspace(0, nq, workers + 1).astype(np.int64)
    run_ranges(lambda a, b: _query_range(*args, a, b),
               [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a])


__all__ = ["search", "POINTS_PER_CELL", "PARALLEL_WORK"]
