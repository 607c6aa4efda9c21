"""The windowed streaming engine: time-sorted event packets in, one label per event out.

Windows are those of :func:`gmnn.data.graphs.window_bounds`: they start at the first
event and follow every ``stride`` µs, each covering ``[start, start + T)``, and of
each window ``n_max`` events become graph nodes by the ``subsample`` rule of training
(:func:`gmnn.data.graphs.kept_indices`: the most recent, or evenly spaced). The engine
finds them incrementally, so a stream of any length is processed with memory bounded by
about ``T + (batch_size - 1) * stride`` of events plus one packet.

**Which window labels an event.** ``rule="latest"`` (default): the label (and its
probability) comes from the *latest* window whose graph held the event as a node.
``rule="mean"``: the class probabilities are averaged over every window whose graph
held the event, and the label is their argmax (``window`` then names the latest of
those windows). With ``stride == T`` (no overlap) both rules give the same result.

**Events no graph held** (dropped by ``n_max`` in every window that contains them --
the oldest events of a busy window, or those between the picks of ``"uniform"``): they
take the label, score and probabilities of the nearest node in pixel space ``(x, y)`` of
the *latest* window containing them (one k-d tree query per window), and are flagged
``kept = False``.

**Determinism.** Windows are run in fixed groups ``[0, B), [B, 2B), ...`` of
``batch_size = B`` windows per forward pass (the last group may be shorter), whatever
the packet sizes, so cutting a stream into other packets gives identical labels.
A group runs once an event at or past its last window's end has arrived (or at
:meth:`StreamEngine.finish`); an event's label is final once no later window can
contain it, so labels come out about one window (plus ``(B - 1) * stride``) behind
the input.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, List, Optional, Sequence, Tuple

import numpy as np

from gmnn.config.data import DataConfig
from gmnn.data.events import UNLABELLED, empty_events
from gmnn.data.formats import as_event_packet  # noqa: F401  (re-exported: it lived here)
from gmnn.data.graphs import check_subsample, kept_indices
from gmnn.instances import IdTracker

RULES = ("latest", "mean")
WINDOW_FIELDS = ("index", "start_us", "end_us", "first_event", "end_event", "first_kept")

# infer(list of (kept events, window start µs)) -> per window the class probabilities [n_i, C]
# (float32), or (probabilities, instance ids [n_i]) with the window's own ids (0 = none)
InferFn = Callable[[List[Tuple[np.ndarray, int]]], List[Any]]


@dataclass
class Prediction:
    """Per-event results, in the order of the events they belong to.

    ``labels`` int16 predicted class; ``scores`` float32 probability of that class;
    ``window`` int64 index of the window the label came from and ``window_start_us``
    its start (same clock as the events' ``t``); ``kept`` bool, False where the event
    was not a node of any window's graph (label from the nearest node, see the module
    docstring); ``probs`` float32 [n, C] class probabilities when asked for;
    ``instances`` int32 instance id (0 = none), stable across the windows of a stream
    (:class:`gmnn.instances.IdTracker`), from the same window as the label.
    """

    labels: np.ndarray
    scores: np.ndarray
    window: np.ndarray
    window_start_us: np.ndarray
    kept: np.ndarray
    probs: Optional[np.ndarray] = None
    instances: Optional[np.ndarray] = None

    def __len__(self) -> int:
        return int(self.labels.shape[0])

    @classmethod
    def empty(cls, num_classes: int = 0, with_probs: bool = False) -> "Prediction":
        return cls(np.zeros(0, np.int16), np.zeros(0, np.float32), np.zeros(0, np.int64), np.zeros(0, np.int64),
                   np.zeros(0, bool), np.zeros((0, num_classes), np.float32) if with_probs else None,
                   np.zeros(0, np.int32))

    @classmethod
    def concat(cls, parts: Sequence["Prediction"], num_classes: int = 0, with_probs: bool = False) -> "Prediction":
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty(num_classes, with_probs)
        if len(parts) == 1:
            return parts[0]
        probs = None if parts[0].probs is None else np.concatenate([p.probs for p in parts])
        inst = None if any(p.instances is None for p in parts) else np.concatenate([p.instances for p in parts])
        return cls(*(np.concatenate([getattr(p, f) for p in parts])
                     for f in ("labels", "scores", "window", "window_start_us", "kept")), probs, inst)

    def take(self, index) -> "Prediction":
        """The results of the events ``index`` (slice, indices or mask)."""
        return Prediction(self.labels[index], self.scores[index], self.window[index], self.window_start_us[index],
                          self.kept[index], None if self.probs is None else self.probs[index],
                          None if self.instances is None else self.instances[index])


def _nearest(kept_xy: np.ndarray, query_xy: np.ndarray) -> np.ndarray:
    """Index into ``kept_xy`` of the nearest point of each query point (Euclidean).

    scipy's cKDTree on one thread, on purpose: no OpenMP region between the model's
    forward passes (pykdtree's thread count cannot be set per call, and on a busy CPU a
    parallel region waits for its descheduled threads); the query is a few ms per window.
    """
    from scipy.spatial import cKDTree

    _, idx = cKDTree(kept_xy).query(query_xy, k=1, workers=1)
    return np.asarray(idx, dtype=np.int64).reshape(-1)


def _positive(name: str, value, allow_none: bool = False) -> Optional[int]:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) <= 0:
        raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    return int(value)


class StreamEngine:
    """Windowed per-event segmentation over a stream of time-sorted packets.

    ``push(packet)`` returns the :class:`Prediction` of the events that became final
    (in input order, continuing where the previous call stopped); ``finish()`` returns
    the rest. Concatenated, the results have one row per pushed event.

    Args:
        infer: runs the model on a list of ``(kept events, window start µs)`` and returns
            class probabilities per window (see :class:`gmnn.inference.Segmenter`).
        num_classes: width of the probabilities.
        window_us, stride_us: T and the stride (default T; must not exceed T, so that
            every event lies in a window).
        n_max: graph nodes per window; None keeps all.
        subsample: which ``n_max`` events of a fuller window: "recent" or "uniform".
        batch_size: windows per ``infer`` call.
        rule: "latest" or "mean" (module docstring).
        keep_probs: also return the class probabilities of every event.
    """

    def __init__(self, infer: InferFn, num_classes: int, window_us: int, stride_us: Optional[int] = None,
                 n_max: Optional[int] = DataConfig.n_max, batch_size: int = 8, rule: str = "latest", keep_probs: bool = False,
                 subsample: str = "recent"):
        self.window_us = _positive("window_us", window_us)
        self.stride_us = self.window_us if stride_us is None else _positive("stride_us", stride_us)
        if self.stride_us > self.window_us:
            raise ValueError(f"stride_us: {self.stride_us} exceeds window_us {self.window_us}; events between windows "
                             "would get no label (use a stride <= the window)")
        self.n_max = _positive("n_max", n_max, allow_none=True)
        self.subsample = check_subsample(subsample)
        self.batch_size = _positive("batch_size", batch_size)
        if rule not in RULES:
            raise ValueError(f"rule: expected one of {RULES}, got {rule!r}")
        self.rule = rule
        self.num_classes = _positive("num_classes", num_classes)
        self.keep_probs = bool(keep_probs)
        self._infer = infer
        self._need_probs = self.keep_probs or rule == "mean"
        self._t0: Optional[int] = None
        self._t_last: Optional[int] = None
        self._k = 0  # next window to run
        self._base = 0  # global index of self._buf[0]
        self._buf = empty_events(0)
        self._alloc(0)
        self._windows: List[Tuple[int, ...]] = []
        self.tracker = IdTracker()  # windows run in order, so ids carry from each to the next
        self.num_pushed = 0
        self.num_packets = 0
        self.finished = False

    # -- state of pending events ----------------------------------------------------------
    def _alloc(self, n: int):
        self._label = np.full(n, UNLABELLED, np.int16)
        self._score = np.zeros(n, np.float32)
        self._win = np.full(n, -1, np.int64)
        self._kept = np.zeros(n, bool)
        self._inst = np.zeros(n, np.int32)
        self._prob = np.zeros((n, self.num_classes), np.float32) if self._need_probs else None
        self._cnt = np.zeros(n, np.int32) if self.rule == "mean" else None

    def _append(self, ev: np.ndarray):
        n = ev.shape[0]
        old = (self._label, self._score, self._win, self._kept, self._inst, self._prob, self._cnt)
        self._buf = np.concatenate([self._buf, ev]) if self._buf.size else ev.copy()
        self._alloc(n)
        new = (self._label, self._score, self._win, self._kept, self._inst, self._prob, self._cnt)
        self._label, self._score, self._win, self._kept, self._inst, self._prob, self._cnt = (
            None if a is None else np.concatenate([a, b]) for a, b in zip(old, new))

    @property
    def windows_done(self) -> int:
        return self._k

    def drain_windows(self) -> np.ndarray:
        """The windows run since the last call: int64 [k, 6] rows of :data:`WINDOW_FIELDS`
        (``first_event``/``end_event`` index all its events, ``first_kept`` its first node)."""
        out = np.asarray(self._windows, dtype=np.int64).reshape(-1, len(WINDOW_FIELDS))
        self._windows = []
        return out

    # -- input ----------------------------------------------------------------------------
    def push(self, packet) -> Prediction:
        """Add a packet of events (sorted, not earlier than the previous packet)."""
        if self.finished:
            raise RuntimeError("StreamEngine.push: the stream was finished; start a new engine")
        ev = as_event_packet(packet, f"packet {self.num_packets}")
        self.num_packets += 1
        if ev.shape[0] == 0:
            return Prediction.empty(self.num_classes, self.keep_probs)
        t = ev["t"]
        if t.shape[0] > 1 and bool((t[1:] < t[:-1]).any()):
            bad = int(np.flatnonzero(t[1:] < t[:-1])[0]) + 1
            raise ValueError(f"packet {self.num_packets - 1}: timestamps must be sorted; event {bad} "
                             f"(t={int(t[bad])}) comes before its predecessor (t={int(t[bad - 1])})")
        if self._t_last is not None and int(t[0]) < self._t_last:
            raise ValueError(f"packet {self.num_packets - 1}: starts at t={int(t[0])}, before the previous packet "
                             f"ended (t={self._t_last}); packets must come in time order")
        if self._t0 is None:
            self._t0 = int(t[0])
        self._t_last = int(t[-1])
        self._append(ev)
        self.num_pushed += ev.shape[0]
        while self._t_last >= self._end(self._k + self.batch_size - 1):
            self._run_group(self._k, self._k + self.batch_size)
        return self._finalise(self._first_index_at(self._start(self._k)))

    def finish(self) -> Prediction:
        """Run the remaining windows and return the results of every pending event."""
        if self.finished:
            return Prediction.empty(self.num_classes, self.keep_probs)
        self.finished = True
        if self._t0 is None:
            return Prediction.empty(self.num_classes, self.keep_probs)
        n_windows = self.num_windows_for_span(self._t_last - self._t0)
        while self._k < n_windows:
            self._run_group(self._k, min(self._k + self.batch_size, n_windows))
        return self._finalise(self._buf.shape[0])

    def num_windows_for_span(self, span_us: int) -> int:
        """Windows of a stream whose last event is ``span_us`` after its first (as window_bounds)."""
        span = int(span_us) + 1
        T, S = self.window_us, self.stride_us
        return 1 if span <= T else -(-(span - T) // S) + 1

    # -- windows --------------------------------------------------------------------------
    def _start(self, k: int) -> int:
        return self._t0 + k * self.stride_us

    def _end(self, k: int) -> int:
        return self._start(k) + self.window_us

    def _first_index_at(self, t_us: int) -> int:
        return int(np.searchsorted(self._buf["t"], t_us, side="left"))

    def _run_group(self, k_lo: int, k_hi: int):
        ks = np.arange(k_lo, k_hi, dtype=np.int64)
        starts = self._t0 + ks * self.stride_us
        t = self._buf["t"]
        i0 = np.searchsorted(t, starts, side="left")
        i1 = np.searchsorted(t, starts + self.window_us, side="left")
        kept = [kept_indices(a, b, self.n_max, self.subsample) for a, b in zip(i0, i1)]
        jobs = [(self._buf[idx], int(s)) for idx, s in zip(kept, starts) if idx.size]
        probs = list(self._infer(jobs)) if jobs else []
        if len(probs) != len(jobs):
            raise RuntimeError(f"infer returned {len(probs)} results for {len(jobs)} windows")
        j = 0
        for k, s, a0, b, idx in zip(ks, starts, i0, i1, kept):
            if idx.size:
                p, ids = probs[j] if isinstance(probs[j], tuple) else (probs[j], None)
                p = np.asarray(p, dtype=np.float32)
                j += 1
                if p.shape != (idx.size, self.num_classes):
                    raise RuntimeError(f"infer returned probabilities of shape {p.shape} for window {int(k)}; "
                                       f"expected ({idx.size}, {self.num_classes})")
                node = self._buf[idx]
                inst = (np.zeros(idx.size, np.int32) if ids is None else
                        self.tracker.assign(np.stack([node["x"], node["y"]], 1), ids).astype(np.int32))
                self._apply(int(k), int(a0), int(b), idx, p, inst)
            first = int(idx[0]) if idx.size else int(b)
            self._windows.append((int(k), int(s), int(s) + self.window_us, self._base + int(a0),
                                  self._base + int(b), self._base + first))
        self._k = k_hi

    def _apply(self, k: int, i0: int, i1: int, idx: np.ndarray, p: np.ndarray, inst: np.ndarray):
        lab = p.argmax(axis=1)
        rows = np.arange(p.shape[0])
        sc = p[rows, lab]
        if self.rule == "latest":  # windows run in order, so the last write is the latest window
            self._label[idx] = lab
            self._score[idx] = sc
            if self._prob is not None:
                self._prob[idx] = p
        else:
            # an event an earlier window gave a fallback (it was no node there) drops it now
            self._prob[idx[~self._kept[idx]]] = 0.0
            self._prob[idx] += p
            self._cnt[idx] += 1
        self._win[idx] = k
        self._inst[idx] = inst  # the latest window's, under either rule
        self._kept[idx] = True
        if idx.size < i1 - i0:  # events of this window that are not nodes of its graph
            d = np.flatnonzero(~self._kept[i0:i1]) + i0
            if d.size:
                node = self._buf[idx]
                kept_xy = np.stack([node["x"], node["y"]], axis=1).astype(np.float64)
                q = self._buf[d]
                nn = _nearest(kept_xy, np.stack([q["x"], q["y"]], axis=1).astype(np.float64))
                self._label[d] = lab[nn]
                self._score[d] = sc[nn]
                self._inst[d] = inst[nn]
                if self._prob is not None:
                    self._prob[d] = p[nn]
                self._win[d] = k

    def _finalise(self, m: int) -> Prediction:
        """Emit the first ``m`` pending events and drop them from the buffer."""
        if m <= 0:
            return Prediction.empty(self.num_classes, self.keep_probs)
        win = self._win[:m]
        if bool((win < 0).any()):  # cannot happen while stride <= T; guard the invariant
            raise RuntimeError("StreamEngine: an event left every window without a label")
        probs = None
        if self.rule == "mean":
            cnt = np.maximum(self._cnt[:m], 1).astype(np.float32)
            probs = self._prob[:m] / cnt[:, None]
            labels = probs.argmax(axis=1).astype(np.int16)
            scores = probs[np.arange(m), labels]
        else:
            labels, scores = self._label[:m].copy(), self._score[:m].copy()
            if self.keep_probs:
                probs = self._prob[:m].copy()
        out = Prediction(labels, scores.astype(np.float32), win.copy(), self._t0 + win * self.stride_us,
                         self._kept[:m].copy(), probs if self.keep_probs else None, self._inst[:m].copy())
        self._buf = self._buf[m:]
        self._label, self._score, self._win, self._kept = self._label[m:], self._score[m:], self._win[m:], self._kept[m:]
        self._inst = self._inst[m:]
        if self._prob is not None:
            self._prob = self._prob[m:]
        if self._cnt is not None:
            self._cnt = self._cnt[m:]
        self._base += m
        return out


__all__ = ["StreamEngine", "Prediction", "as_event_packet", "RULES", "WINDOW_FIELDS"]
