"""Time windows of an event stream and the event graphs the models consume.

A window is the half-open interval ``[start, start + T)`` of timestamps. Windows start
at the first event of the stream and follow each other every ``stride`` µs
(``stride < T`` gives overlapping windows). A window is described by
``(start, end, i0, i1)``: its time bounds and the index range of *all* its events in
the time-sorted stream. Of a window with more than ``n_max`` events, ``n_max`` become
graph nodes (:func:`kept_indices`), chosen by the ``subsample`` rule:

* ``"recent"`` (the paper's N_max): the most recent ``n_max``, ``[i1 - n_max, i1)``;
* ``"uniform"``: ``n_max`` events evenly spaced in time order over the whole window
  (every (i1 - i0) / n_max-th event). The graph then shows the objects' whole sweep
  over T at a lower event density instead of the last few milliseconds, for an
  ``n_max`` that is small against the window's events (docs/event_graphs.md).

A graph is a :class:`torch_geometric.data.Data` with

* ``pos``  float32 [N, 3] = (x / W, y / H, (t - start) / T), all in [0, 1)
  (x / W, not x / (W - 1): the DESIGN's x / X with X = 346, so pixel centres
  map to multiples of 1/W and a pixel is 1/W wide on both axes' scale);
* ``x``    float32 [N, 1] node feature, only when ``use_polarity``: polarity as -1 / +1.
  Without polarity there is no ``x`` (``in_channels`` 0: the models' convention for
  "positions are the only features"); positions are never repeated in ``x``;
* ``y``    long [N] class per event, -1 (= :data:`IGNORE_INDEX`) where unlabelled;
* ``instance`` long [N] ground-truth instance id per event (the stream's ids, stable
  across the windows of a sequence; 0 = :data:`~gmnn.data.events.NO_INSTANCE`: background,
  unlabelled, or a source without instances). Always present, so graphs with and without
  instances batch together; ids are unique within a graph, not across a batch (pair them
  with ``batch`` to tell two graphs' objects apart);
* ``pix``  long [N, 2] pixel (x, y) of each event, for metrics and plots;
* ``p``    int8 [N] polarity 0 / 1, always present (frame encoders of the frame-based
  baselines read it whatever ``use_polarity`` says; not a model input otherwise);
* provenance, one value per graph: ``sequence`` and ``condition`` (str),
  ``conditions`` (dict of str -> str), ``window_start_us``, ``window_us``,
  ``num_events_total`` (events in the window before N_max) and ``sensor_size``
  (long [1, 2] = (W, H)); :class:`torch_geometric.data.Batch` stacks them per graph.
"""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np
import torch
from torch_geometric.data import Data

from gmnn.config.data import DataConfig
from gmnn.data.events import EVENT_DTYPE, UNLABELLED

IGNORE_INDEX = -1  # labels of unlabelled events; matches events.UNLABELLED on purpose
assert IGNORE_INDEX == UNLABELLED

_ONE_BELOW = np.nextafter(np.float32(1.0), np.float32(0.0))  # largest float32 < 1
NODE_KEYS = ("pos", "x", "y", "pix", "p", "instance")  # per-node attributes: subsets must index all of them


def in_channels(use_polarity: bool = False) -> int:
    """Width of ``data.x``: 1 (polarity ±1) with ``use_polarity``, else 0 (no ``x``)."""
    return 1 if use_polarity else 0


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or int(value) != value or int(value) <= 0:
        raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    return int(value)


def window_bounds(t_us, window_us: int, stride_us: Optional[int] = None) -> np.ndarray:
    """Windows over sorted timestamps ``t_us``: an int64 array [K, 4] of (start, end, i0, i1).

    ``start`` runs from ``t_us[0]`` in steps of ``stride_us`` (default ``window_us``),
    ``end = start + window_us`` (exclusive); ``[i0, i1)`` indexes every event with
    ``start <= t < end``. The last window is the first one that reaches past the
    last event, so every event lies in at least one window and no trailing window
    is wholly contained in the previous one. Found with ``searchsorted``: O(K log N).
    An empty ``t_us`` gives no windows.
    """
    window_us = _positive_int("window_us", window_us)
    stride_us = window_us if stride_us is None else _positive_int("stride_us", stride_us)
    t = np.asarray(t_us)
    if t.ndim != 1:
        raise ValueError(f"t_us: expected a 1-D array of timestamps, got shape {t.shape}")
    if t.size == 0:
        return np.zeros((0, 4), dtype=np.int64)
    t = t.astype(np.int64, copy=False)
    if t.size > 1 and bool((t[1:] < t[:-1]).any()):
        raise ValueError("t_us: timestamps must be sorted (non-decreasing); sort the stream first")
    span = int(t[-1] - t[0]) + 1  # events at t[-1] must fall inside a window
    n_windows = 1 if span <= window_us else -(-(span - window_us) // stride_us) + 1
    start = t[0] + stride_us * np.arange(n_windows, dtype=np.int64)
    end = start + window_us
    i0 = np.searchsorted(t, start, side="left")
    i1 = np.searchsorted(t, end, side="left")
    return np.stack([start, end, i0, i1], axis=1).astype(np.int64)


SUBSAMPLE_RULES = ("recent", "uniform")


def check_subsample(rule: str) -> str:
    if rule not in SUBSAMPLE_RULES:
        raise ValueError(f"subsample: expected one of {list(SUBSAMPLE_RULES)}, got {rule!r}")
    return rule


def kept_indices(i0: int, i1: int, n_max: Optional[int], subsample: str = "recent") -> np.ndarray:
    """Sorted stream indices of the events of window ``[i0, i1)`` that become graph nodes
    (see the module docstring for the ``subsample`` rules)."""
    i0, i1 = int(i0), int(i1)
    n = i1 - i0
    if n_max is None or n <= int(n_max):
        return np.arange(i0, i1, dtype=np.int64)
    if check_subsample(subsample) == "recent":
        return np.arange(i1 - int(n_max), i1, dtype=np.int64)
    # offsets n - 1 - floor(j * n / n_max), j = n_max - 1 ... 0: distinct because the steps
    # n / n_max exceed 1, and j = 0 picks the latest event, where "recent" ends as well
    return i0 + n - 1 - (np.arange(int(n_max) - 1, -1, -1, dtype=np.int64) * n) // int(n_max)


def conditions_as_text(conditions: Optional[Mapping[str, Any]]) -> Dict[str, str]:
    """A condition dict with every value as text (None -> "", lists joined with ",").

    Batch collates dicts key by key; str values always collate (to lists), while
    mixed int/None values would not, so per-graph provenance is kept as text.
    """
    if not conditions:
        return {}
    out = {}
    for k, v in conditions.items():
        if v is None:
            v = ""
        elif isinstance(v, (list, tuple)):
            v = ",".join(str(e) for e in v)
        out[str(k)] = str(v)
    return out


def graph_from_columns(
    x,
    y,
    t_rel_us,
    p,
    label,
    sensor_size: Tuple[int, int],
    window_us: int,
    use_polarity: bool = False,
    meta: Optional[Mapping[str, Any]] = None,
    instance=None,
) -> Data:
    """Build a graph from the (already windowed and N_max-trimmed) event columns.

    ``t_rel_us`` is time since the window start (0 <= t < ``window_us``); ``p`` is 0/1;
    ``label`` -1 where unlabelled; ``instance`` 0 where none (None: no instances).
    ``meta`` may hold ``sequence``, ``condition``, ``conditions``, ``window_start_us``
    and ``num_events_total``.
    """
    width, height = (int(s) for s in sensor_size)
    if width <= 0 or height <= 0:
        raise ValueError(f"sensor_size: expected (W, H) > 0, got {tuple(sensor_size)}")
    window_us = _positive_int("window_us", window_us)
    # NumPy, then one zero-copy hand-over to torch: element-wise work on 10k events is
    # microseconds in NumPy, but can take milliseconds in torch on a loaded CPU
    xs = np.asarray(x, dtype=np.int64)
    ys = np.asarray(y, dtype=np.int64)
    tr = np.asarray(t_rel_us, dtype=np.int64)
    n = int(xs.shape[0])
    inst = np.zeros(n, np.int64) if instance is None else np.asarray(instance, dtype=np.int64)
    if not (ys.shape[0] == tr.shape[0] == len(p) == len(label) == inst.shape[0] == n):
        raise ValueError("graph_from_columns: x, y, t_rel_us, p, label and instance must have the same length")
    if n and (int(xs.min()) < 0 or int(xs.max()) >= width or int(ys.min()) < 0 or int(ys.max()) >= height):
        raise ValueError(f"events: pixel coordinates outside the sensor {width}x{height}")
    if n and (int(tr.min()) < 0 or int(tr.max()) >= window_us):
        raise ValueError(f"events: timestamps outside the window [0, {window_us}) µs relative to its start")

    pos = np.empty((n, 3), dtype=np.float32)
    pos[:, 0] = xs.astype(np.float32) / np.float32(width)
    pos[:, 1] = ys.astype(np.float32) / np.float32(height)
    # float32 would round (T - 1) / T up to 1.0 for T beyond ~1.6e7 µs; keep it below 1
    pos[:, 2] = np.minimum((tr / float(window_us)).astype(np.float32), _ONE_BELOW)
    lab = np.asarray(label, dtype=np.int64)
    lab = np.where(lab < 0, IGNORE_INDEX, lab)
    pol = np.asarray(p)
    if n and not bool(np.isin(pol, (0, 1)).all()):
        raise ValueError("p: expected polarities 0 / 1")

    extra = {}
    if use_polarity:
        extra["x"] = torch.from_numpy(np.asarray(p, dtype=np.float32).reshape(n, 1) * 2.0 - 1.0)
    meta = dict(meta or {})
    return Data(
        pos=torch.from_numpy(pos),
        y=torch.from_numpy(lab),
        instance=torch.from_numpy(inst),
        pix=torch.from_numpy(np.stack([xs, ys], axis=1)),
        p=torch.from_numpy(pol.astype(np.int8).reshape(n)),
        sequence=str(meta.get("sequence", "")),
        condition=str(meta.get("condition", "")),
        conditions=conditions_as_text(meta.get("conditions")),
        window_start_us=torch.tensor([int(meta.get("window_start_us", 0))], dtype=torch.long),
        window_us=torch.tensor([window_us], dtype=torch.long),
        num_events_total=torch.tensor([int(meta.get("num_events_total", n))], dtype=torch.long),
        sensor_size=torch.tensor([[width, height]], dtype=torch.long),
        **extra,
    )


def events_to_graph(
    events: np.ndarray,
    sensor_size: Tuple[int, int],
    t_start_us: int,
    window_us: int,
    n_max: Optional[int] = DataConfig.n_max,
    use_polarity: bool = False,
    meta: Optional[Mapping[str, Any]] = None,
    subsample: str = "recent",
) -> Data:
    """The graph of one window: ``events`` (:data:`EVENT_DTYPE`, all inside
    ``[t_start_us, t_start_us + window_us)``) trimmed to ``n_max`` by the ``subsample``
    rule (:func:`kept_indices`).

    Unsorted input is sorted by time (stably) first. ``num_events_total`` records the
    count before trimming. See the module docstring for the attributes.
    """
    if not isinstance(events, np.ndarray) or events.dtype != EVENT_DTYPE:
        raise ValueError(f"events: expected a structured array of dtype EVENT_DTYPE, got {getattr(events, 'dtype', type(events))}")
    if n_max is not None:
        _positive_int("n_max", n_max)
    t = events["t"]
    if t.size > 1 and bool((t[1:] < t[:-1]).any()):
        events = events[np.argsort(t, kind="stable")]
    total = int(events.shape[0])
    ev = events[kept_indices(0, total, n_max, subsample)]
    meta = dict(meta or {})
    meta.setdefault("window_start_us", int(t_start_us))
    meta["num_events_total"] = total
    return graph_from_columns(
        ev["x"], ev["y"], ev["t"].astype(np.int64) - int(t_start_us), ev["p"], ev["label"],
        sensor_size, window_us, use_polarity=use_polarity, meta=meta, instance=ev["instance"],
    )


def stream_to_graphs(
    stream,
    window_us: int = 100_000,
    stride_us: Optional[int] = None,
    n_max: Optional[int] = DataConfig.n_max,
    min_events: int = 0,
    use_polarity: bool = False,
    subsample: str = "recent",
):
    """All graphs of an :class:`~gmnn.data.events.EventStream` (an in-memory helper for
    notebooks and tests; the data module goes through the cache instead).

    Returns ``(graphs, skipped)``: windows with fewer than ``min_events`` events are
    left out and counted in ``skipped``.
    """
    stream.sort()
    ev = stream.events
    meta = {
        "sequence": stream.meta.get("sequence", stream.meta.get("source", "")),
        "condition": stream.meta.get("condition", ""),
        "conditions": stream.meta.get("conditions", {}),
    }
    graphs, skipped = [], 0
    for start, _end, i0, i1 in window_bounds(ev["t"], window_us, stride_us):
        if i1 - i0 < min_events or i1 == i0:
            skipped += 1
            continue
        graphs.append(
            events_to_graph(ev[i0:i1], stream.sensor_size, int(start), window_us, n_max, use_polarity, meta, subsample)
        )
    return graphs, skipped


def select_nodes(data: Data, index: torch.Tensor) -> Data:
    """A copy of ``data`` keeping only the nodes ``index`` (bool mask or indices) in every
    per-node attribute, so labels stay aligned with their events."""
    out = data.clone()
    for key in NODE_KEYS:
        if key in out:
            out[key] = out[key][index]
    return out
