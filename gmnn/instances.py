"""Instance grouping of events: the one clustering step behind every instance output.

* :func:`group_points` clusters points of any dimension per window (graph): the
  instance heads' shifted positions or embeddings (gmnn.models.instance_heads).
* :func:`pixel_components` groups a window's object events by the connected components
  of their dilated pixels: what a semantic-only model gets without learning instances
  (the report's class-only reference, and the ids of models without an instance head).

Both return ids per event that are unique within a window, 1, 2, ... (0 = no instance:
the events that were not grouped). :class:`IdTracker` turns such per-window ids into ids
that stay the same across the consecutive windows of a stream, and
:func:`count_id_switches` counts where they fail to. Pure NumPy / SciPy, no model involved.
"""

from __future__ import annotations

import numpy as np

# the connected-components radius that scored best on oracle classes (docs/evaluation.md)
COMPONENT_RADIUS_PX = 12


def _windows(batch: np.ndarray):
    """Index arrays of each window's events (``batch``: graph index per event, any order)."""
    order = np.argsort(batch, kind="stable")
    return np.split(order, np.flatnonzero(np.diff(batch[order])) + 1) if batch.size else []


def _link(cells: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """Component per cell of the graph joining cell centres closer than ``radius``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(centres).query_pairs(radius, output_type="ndarray")
    m = len(cells)
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m)) if len(pairs) else coo_matrix((m, m))
    return connected_components(adj, directed=False)[1]


def group_window(points: np.ndarray, radius: float, min_size: int = 1) -> np.ndarray:
    """Ids 1..K of one window's points [n, d]: single linkage at ``radius`` over the means of
    the occupied cells of a grid of cell size ``radius / 2`` (so one dense centre costs one
    cell, not n² pairs). Groups under ``min_size`` points join the nearest bigger group
    (all of them one group when none is bigger)."""
    n = points.shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    pts = np.asarray(points, np.float64)
    keys = np.floor(pts / (0.5 * radius)).astype(np.int64)
    cells, cell_of = np.unique(keys, axis=0, return_inverse=True)
    cell_of = cell_of.reshape(-1)
    counts = np.bincount(cell_of, minlength=len(cells))
    centres = np.stack([np.bincount(cell_of, pts[:, j], len(cells)) for j in range(pts.shape[1])], 1) / counts[:, None]
    comp = _link(cells, centres, radius)[cell_of]
    _, comp, sizes = np.unique(comp, return_inverse=True, return_counts=True)
    comp = comp.reshape(-1)
    small = sizes[comp] < min_size
    if small.any():
        big = np.flatnonzero(sizes >= min_size)
        if big.size == 0:
            return np.ones(n, np.int64)
        from scipy.spatial import cKDTree

        means = np.stack([np.bincount(comp, pts[:, j], len(sizes)) for j in range(pts.shape[1])], 1) / sizes[:, None]
        comp[small] = big[cKDTree(means[big]).query(pts[small])[1]]
        _, comp = np.unique(comp, return_inverse=True)
    return comp.reshape(-1).astype(np.int64) + 1


def group_points(points: np.ndarray, batch: np.ndarray, radius: float, min_size: int = 1) -> np.ndarray:
    """:func:`group_window` of every window (``batch``: graph index per point): ids per point,
    unique within its window."""
    points, batch = np.asarray(points), np.asarray(batch).astype(np.int64).ravel()
    if points.ndim != 2 or points.shape[0] != batch.shape[0]:
        raise ValueError(f"points: expected [N, d] with one row per batch entry ({batch.shape[0]}), got {points.shape}")
    if not radius > 0:
        raise ValueError(f"radius: expected > 0, got {radius!r}")
    out = np.zeros(batch.shape[0], np.int64)
    for idx in _windows(batch):
        out[idx] = group_window(points[idx], radius, min_size)
    return out


def component_window(pix: np.ndarray, obj: np.ndarray, radius: int = COMPONENT_RADIUS_PX) -> np.ndarray:
    """Ids of one window's events: the 8-connected component of its pixel among the object
    events' pixels after ``radius`` steps of a 4-neighbour dilation; 0 where ``obj`` is false."""
    from scipy import ndimage

    out = np.zeros(pix.shape[0], np.int64)
    if not obj.any():
        return out
    xy = np.asarray(pix)[obj].astype(np.int64)
    x0, y0 = xy.min(0) - radius - 1
    w, h = xy.max(0) - (x0, y0) + radius + 2
    mask = np.zeros((h, w), bool)
    mask[xy[:, 1] - y0, xy[:, 0] - x0] = True
    if radius > 0:
        mask = ndimage.binary_dilation(mask, iterations=radius)
    lab, _ = ndimage.label(mask, structure=np.ones((3, 3), bool))
    out[obj] = lab[xy[:, 1] - y0, xy[:, 0] - x0]
    return out


def pixel_components(pix: np.ndarray, obj: np.ndarray, batch: np.ndarray, radius: int = COMPONENT_RADIUS_PX) -> np.ndarray:
    """:func:`component_window` of every window of a batch (ids unique within a window)."""
    pix, obj, batch = np.asarray(pix), np.asarray(obj, bool).ravel(), np.asarray(batch).astype(np.int64).ravel()
    out = np.zeros(batch.shape[0], np.int64)
    for idx in _windows(batch):
        out[idx] = component_window(pix[idx], obj[idx], radius)
    return out


def _pixel_code(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy).astype(np.int64)
    return (xy[:, 0] << 20) | xy[:, 1]


class IdTracker:
    """Stream-stable instance ids: each window's segments take the id of the previous
    window's segment they overlap most (greedy one-to-one, largest overlap first), when
    that overlap is at least ``min_overlap`` of the segment's events; the others get new
    ids. The overlap counts a segment's events on cells of ``cell_px`` x ``cell_px`` pixels
    that the other segment's events held: events are sparse, and the same pixel rarely
    fires in two windows. Ids start at 1 and are never reused; 0 stays 0 (no instance).
    ``cell_px`` 8 (rather than 4) cut the id switches on the default task's val streams of 3 seeds
    from 6 to 4 and on the test streams from 26 to 10 (docs/models.md, "Instance heads")."""

    def __init__(self, min_overlap: float = 0.2, cell_px: int = 8):
        if not 0 < float(min_overlap) <= 1:
            raise ValueError(f"min_overlap: expected a fraction in (0, 1], got {min_overlap!r}")
        if isinstance(cell_px, bool) or int(cell_px) != cell_px or cell_px < 1:
            raise ValueError(f"cell_px: expected an integer >= 1, got {cell_px!r}")
        self.min_overlap, self.cell_px = float(min_overlap), int(cell_px)
        self.next_id = 1
        self._codes = np.zeros(0, np.int64)  # previous window: sorted pixel codes and their stable ids
        self._ids = np.zeros(0, np.int64)

    def assign(self, xy: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Stable ids of one window's events (``xy`` [n, 2] pixels, ``ids`` the window's own)."""
        ids = np.asarray(ids).astype(np.int64).ravel()
        out = np.zeros_like(ids)
        seg = ids > 0
        codes = _pixel_code(np.asarray(xy).astype(np.int64) // self.cell_px)
        if seg.any():
            local, inv = np.unique(ids[seg], return_inverse=True)
            prev = np.zeros(inv.shape[0], np.int64)
            if self._codes.size:
                at = np.clip(np.searchsorted(self._codes, codes[seg]), 0, self._codes.size - 1)
                hit = self._codes[at] == codes[seg]
                prev[hit] = self._ids[at[hit]]
            stable = np.zeros(local.size, np.int64)
            on = prev > 0
            if on.any():
                pairs, overlap = np.unique(np.stack([inv[on], prev[on]], 1), axis=0, return_counts=True)
                size = np.bincount(inv, minlength=local.size)
                taken = set()
                for k in np.argsort(-overlap, kind="stable"):
                    s, g = int(pairs[k, 0]), int(pairs[k, 1])
                    if stable[s] or g in taken or overlap[k] < self.min_overlap * size[s]:
                        continue
                    stable[s] = g
                    taken.add(g)
            new = stable == 0
            stable[new] = self.next_id + np.arange(int(new.sum()))
            self.next_id += int(new.sum())
            out[seg] = stable[inv]
        order = np.argsort(codes[seg], kind="stable")
        self._codes, self._ids = codes[seg][order], out[seg][order]
        return out


def count_id_switches(windows) -> dict:
    """Identity switches over consecutive windows of one stream: ``windows`` is a sequence of
    (true instance ids, predicted stable ids) per window, events aligned. A true instance is
    tracked in a window when one predicted id covers more than half of its events and more
    than half of that id's events lie on it (a one-to-one match, looser than PQ's IoU > 0.5);
    a switch is a tracked
    instance whose id differs from the one it had when last tracked. Returns ``switches``,
    ``tracked`` (instance-window pairs tracked) and ``objects`` (distinct true instances)."""
    last: dict = {}
    switches = tracked = 0
    objects = set()
    for true, pred in windows:
        true, pred = np.asarray(true).astype(np.int64), np.asarray(pred).astype(np.int64)
        for t in np.unique(true[true > 0]):
            objects.add(int(t))
            on = true == t
            ids, counts = np.unique(pred[on], return_counts=True)
            best = int(np.argmax(np.where(ids > 0, counts, -1)))
            p, c = int(ids[best]), int(counts[best])
            if p <= 0 or 2 * c <= on.sum() or 2 * c <= (pred == p).sum():
                continue
            tracked += 1
            if int(t) in last and last[int(t)] != p:
                switches += 1
            last[int(t)] = p
    return {"switches": switches, "tracked": tracked, "objects": len(objects)}


__all__ = ["IdTracker", "count_id_switches", "group_points", "group_window", "pixel_components", "component_window", "COMPONENT_RADIUS_PX"]
