"""The Python API of prediction: :class:`Segmenter`.

>>> seg = Segmenter.from_checkpoint("last.ckpt", device="cpu")
>>> labels = seg.predict(stream)                  # one int16 label per event, input order
>>> pred = seg.predict(stream, return_scores=True)   # also pred.instances: stream-stable instance ids
>>> for packet, pred in seg.stream(camera_packets):   # live: labels per packet, ~1 window late
...     act_on(packet, pred.labels)

Graphs are built exactly as in training (:func:`gmnn.data.graphs.graph_from_columns`:
positions ``(x / W, y / H, (t - start) / T)``, polarity as a feature when the model was
trained with it); ``batch_size`` windows go through the model in one forward pass under
``torch.inference_mode``. The windowing and the rule that decides each event's label
are those of :mod:`gmnn.inference.streaming`.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from typing import Any, Deque, Dict, Iterable, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from gmnn.config.data import DataConfig
from gmnn.data.events import DAVIS346, EventStream
from gmnn.data.graphs import graph_from_columns
from gmnn.data.formats import as_event_packet
from gmnn.inference.streaming import Prediction, StreamEngine

log = logging.getLogger(__name__)

DEFAULT_WINDOW_MS = DataConfig.window_ms  # a checkpoint without a data config: the data defaults
DEFAULT_N_MAX = DataConfig.n_max


def resolve_device(device: Union[str, torch.device, None]) -> torch.device:
    """``"cpu"``, ``"cuda"``/``"cuda:N"`` (a clear error when CUDA is absent) or ``"auto"``."""
    if device is None or str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device: expected cpu, cuda, cuda:N or auto, got {device!r}") from exc
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device={str(device)!r}: CUDA is not available here (torch {torch.__version__}, "
                             f"built for CUDA {torch.version.cuda}, {torch.cuda.device_count()} GPU(s) visible); "
                             "use device=cpu or device=auto")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"device={str(device)!r}: only {torch.cuda.device_count()} CUDA device(s) are visible")
    elif dev.type != "cpu":
        raise ValueError(f"device: expected cpu, cuda, cuda:N or auto, got {device!r}")
    return dev


def _ms_to_us(name: str, ms) -> int:
    try:
        us = float(ms) * 1000.0
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a positive number of milliseconds, got {ms!r}") from None
    if isinstance(ms, bool) or not np.isfinite(us) or round(us) < 1:
        raise ValueError(f"{name}: expected a positive number of milliseconds (at least 0.001), got {ms!r}")
    return int(round(us))


def training_sensor_size(data_config: Optional[Mapping[str, Any]], stored=None) -> Optional[Tuple[int, int]]:
    """The sensor (W, H) a checkpoint was trained on: ``stored`` (the size training recorded
    in the checkpoint) or the data config's ``sensor_size`` when given, else DAVIS346 for
    a registered data source (:data:`gmnn.data.sources.SOURCES`: ESD and synthetic, both
    346 x 260), else None (unknown: not checked)."""
    dc = dict(data_config or {})
    size = stored or dc.get("sensor_size")
    if size:
        w, h = (int(v) for v in size)
        return w, h
    from gmnn.data.sources import SOURCES

    source = str(dc.get("source", "")).lower()
    if source in SOURCES:  # a registered source knows its sensor
        return tuple(SOURCES.get(source).sensor_size)
    if "esd" in str(dc.get("_target_", "")).lower():
        return DAVIS346
    return None


class Segmenter:
    """Per-event segmentation with a trained model.

    Args:
        model: a module whose ``forward(batch)`` maps a torch_geometric Batch (``pos`` [N, 3],
            ``x`` when ``use_polarity``, ``batch``) to logits [N, num_classes].
        num_classes: classes of the logits.
        window_us, stride_us, n_max: windows as in training (stride default = window).
        subsample: which ``n_max`` events of a fuller window become nodes, as in training
            ("recent" or "uniform", :func:`gmnn.data.graphs.kept_indices`).
        use_polarity: give the model ``x`` = polarity ±1.
        sensor_size: (W, H) the model was trained on; recordings of another size are refused
            unless ``rescale`` (then positions are normalised by the recording's own size).
            None: not checked.
        device: see :func:`resolve_device`.
        batch_size: windows per forward pass.
        rule: "latest" or "mean" (see :mod:`gmnn.inference.streaming`).
        class_names: id -> name, for outputs and legends.
        info: what the checkpoint said about itself (kept for outputs).
    """

    def __init__(self, model: torch.nn.Module, num_classes: int, *, window_us: int = 100_000,
                 stride_us: Optional[int] = None, n_max: Optional[int] = DEFAULT_N_MAX, use_polarity: bool = False,
                 sensor_size: Optional[Tuple[int, int]] = DAVIS346, device="cpu", batch_size: int = 8,
                 rule: str = "latest", rescale: bool = False, class_names: Optional[Dict[int, str]] = None,
                 info: Optional[Dict[str, Any]] = None, subsample: str = "recent"):
        self.device = resolve_device(device)
        self.model = model.to(self.device).eval()
        self.num_classes = int(num_classes)
        self.window_us, self.stride_us, self.n_max = int(window_us), stride_us, n_max
        self.subsample = subsample
        self.use_polarity = bool(use_polarity)
        self.sensor_size = None if sensor_size is None else (int(sensor_size[0]), int(sensor_size[1]))
        self.batch_size, self.rule, self.rescale = batch_size, rule, bool(rescale)
        if class_names is None:
            from gmnn.viz.colors import class_names as default_names

            class_names = default_names(self.num_classes)
        self.class_names = dict(class_names)
        self.info = dict(info or {})
        self.engine()  # validates window/stride/n_max/batch_size/rule now rather than at the first packet
        self.forward_seconds = 0.0
        self.forward_calls = 0

    @classmethod
    def from_checkpoint(cls, path, device="cpu", window_ms: Optional[float] = None, stride_ms: Optional[float] = None,
                        n_max: Optional[int] = None, batch_size: int = 8, rule: str = "latest", rescale: bool = False,
                        expected_variant: Optional[str] = None, subsample: Optional[str] = None,
                        plugins: Optional[Sequence[str]] = None) -> "Segmenter":
        """Load a checkpoint written by training. Window, stride, ``n_max``, ``subsample`` and
        polarity default to the checkpoint's data config (else 100 ms, no overlap, 10000,
        "recent", the model's ``in_channels``); the arguments override them. ``plugins``:
        the modules to import first (a checkpoint's own list is never imported unasked).
        ``path`` ``"pretrained"`` is the model shipped in the package (:mod:`gmnn.pretrained`)."""
        from gmnn.pretrained import resolve_checkpoint
        from gmnn.training.checkpoint import check_stored_data_config, load_model
        from gmnn.viz.colors import class_names

        dev = resolve_device(device)  # fail on a missing GPU before reading the file
        path = resolve_checkpoint(path)
        model, info = load_model(path, expected_variant=expected_variant, map_location="cpu", plugins=plugins)
        check_stored_data_config(info)  # the rules evaluate.py rebuilds it by: same file, same verdict
        dc = dict(info.get("data_config") or {})
        for key, given, default in (("window_ms", window_ms, DEFAULT_WINDOW_MS), ("n_max", n_max, DEFAULT_N_MAX)):
            if given is None and dc.get(key) is None:
                log.warning("checkpoint %s stores no %s of its training; predicting with %s (pass %s=... to choose)",
                            path, key, default, key)
        num_classes = info.get("num_classes") or getattr(model, "num_classes", None)
        if not num_classes:
            raise ValueError(f"checkpoint {str(path)!r}: says nothing about its number of classes")
        window_us = _ms_to_us("window_ms", window_ms if window_ms is not None else dc.get("window_ms") or DEFAULT_WINDOW_MS)
        stride = stride_ms if stride_ms is not None else dc.get("stride_ms")
        stride_us = None if stride is None else _ms_to_us("stride_ms", stride)
        if n_max is None:
            n_max = dc.get("n_max", DEFAULT_N_MAX)
        if subsample is None:
            subsample = dc.get("subsample") or "recent"
        in_ch = getattr(model, "in_channels", None)
        use_polarity = bool(in_ch) if in_ch is not None else bool(dc.get("use_polarity", False))
        names = class_names(int(num_classes), dc)
        return cls(model, int(num_classes), window_us=window_us, stride_us=stride_us, n_max=n_max,
                   use_polarity=use_polarity, sensor_size=training_sensor_size(dc, info.get("sensor_size")), device=dev,
                   batch_size=batch_size, rule=rule, rescale=rescale, class_names=names,
                   info={k: v for k, v in info.items() if k != "hyper_parameters"}, subsample=subsample)

    # -- configuration --------------------------------------------------------------------
    def settings(self) -> Dict[str, Any]:
        """The prediction settings, as stored in output files."""
        return {"window_us": self.window_us, "stride_us": self.stride_us or self.window_us, "n_max": self.n_max,
                "subsample": self.subsample, "rule": self.rule, "use_polarity": self.use_polarity, "num_classes": self.num_classes,
                "batch_size": self.batch_size, "device": str(self.device), "rescale": self.rescale,
                "trained_sensor_size": list(self.sensor_size) if self.sensor_size else None,
                "fallback": "nearest graph node in (x, y) of the latest window containing the event"}

    def graph_sensor_size(self, sensor_size) -> Tuple[int, int]:
        """The (W, H) by which the positions of a recording of ``sensor_size`` are normalised:
        its own size, once checked against the model's (a mismatch needs ``rescale``)."""
        if sensor_size is None:
            sensor_size = self.sensor_size or DAVIS346
        w, h = (int(v) for v in sensor_size)
        if self.sensor_size is not None and (w, h) != self.sensor_size and not self.rescale:
            tw, th = self.sensor_size
            raise ValueError(f"sensor_size: the recording is {w}x{h} but the model was trained on {tw}x{th} events; "
                             "pass rescale=true to map the recording's sensor onto the model's "
                             "(positions are normalised by the recording's size), or use a matching checkpoint")
        return w, h

    def engine(self, sensor_size=None, keep_probs: bool = False) -> StreamEngine:
        """A fresh :class:`StreamEngine` for a stream from a sensor of ``sensor_size``."""
        size = self.graph_sensor_size(sensor_size)
        return StreamEngine(lambda jobs: self.infer_windows(jobs, size), self.num_classes, self.window_us,
                            self.stride_us, self.n_max, self.batch_size, self.rule, keep_probs, self.subsample)

    # -- the model ------------------------------------------------------------------------
    @torch.inference_mode()
    def infer_windows(self, jobs: List[Tuple[np.ndarray, int]], sensor_size: Tuple[int, int]) -> List[np.ndarray]:
        """(class probabilities, the window's own instance ids) of the events of several
        windows, in one forward pass.

        ``jobs``: ``(events, window start µs)`` per window, the events being that window's
        graph nodes (already trimmed to ``n_max``)."""
        if not jobs:
            return []
        from torch_geometric.data import Batch

        graphs = [graph_from_columns(ev["x"], ev["y"], ev["t"] - np.int64(start), ev["p"], ev["label"], sensor_size,
                                     self.window_us, use_polarity=self.use_polarity) for ev, start in jobs]
        counts = [g.pos.shape[0] for g in graphs]
        dev = self.device
        t0 = time.perf_counter()
        pos = torch.cat([g.pos for g in graphs]).to(dev, non_blocking=True)
        ptr = torch.tensor(np.concatenate([[0], np.cumsum(counts)]), dtype=torch.long, device=dev)
        batch_vec = torch.repeat_interleave(torch.arange(len(counts), device=dev),
                                            torch.tensor(counts, device=dev))
        extra = {"x": torch.cat([g.x for g in graphs]).to(dev, non_blocking=True)} if self.use_polarity else {}
        batch = Batch(pos=pos, batch=batch_vec, ptr=ptr, **extra)
        outputs = getattr(self.model, "forward_outputs", None)
        logits, raw = outputs(batch) if callable(outputs) else (self.model(batch), None)
        if logits.ndim != 2 or logits.shape != (pos.shape[0], self.num_classes):
            raise ValueError(f"model: returned logits of shape {tuple(logits.shape)}; expected "
                             f"[{pos.shape[0]}, {self.num_classes}] (one row per event)")
        probs = torch.softmax(logits.float(), dim=1).cpu().numpy()
        ids = self.instance_ids(batch, torch.cat([g.pix for g in graphs]), logits.argmax(dim=1), raw)
        self.forward_seconds += time.perf_counter() - t0
        self.forward_calls += 1
        cuts = np.cumsum(counts)[:-1]
        return list(zip(np.split(probs, cuts), np.split(ids, cuts)))

    def instance_ids(self, batch, pix: torch.Tensor, pred: torch.Tensor, raw) -> np.ndarray:
        """Each window's own instance ids (0 = none): the model's ``instances`` (its instance
        head, else pixel components of its object events), else the components here; the
        stream engine makes them stable across windows."""
        data = {"pos": batch.pos, "batch": batch.batch, "pix": pix.to(pred.device)}
        fn = getattr(self.model, "instances", None)
        if callable(fn):
            return fn(data, pred, raw).cpu().numpy()
        from gmnn.instances import pixel_components

        return pixel_components(pix.numpy(), (pred > 0).cpu().numpy(), batch.batch.cpu().numpy())

    # -- whole arrays ---------------------------------------------------------------------
    def _as_events(self, events, sensor_size) -> Tuple[np.ndarray, Optional[Tuple[int, int]]]:
        if isinstance(events, EventStream):
            return events.events, sensor_size or events.sensor_size
        return as_event_packet(events, "events"), sensor_size

    def predict_all(self, events, sensor_size=None, keep_probs: bool = False) -> Prediction:
        """The :class:`Prediction` of every event of ``events`` (EventStream or structured
        array), in the input's order (unsorted input is sorted for windowing and the results
        put back in input order)."""
        ev, size = self._as_events(events, sensor_size)
        t = ev["t"]
        order = None
        if t.shape[0] > 1 and bool((t[1:] < t[:-1]).any()):
            order = np.argsort(t, kind="stable")
            ev = ev[order]
        eng = self.engine(size, keep_probs=keep_probs)
        pred = Prediction.concat([eng.push(ev), eng.finish()], self.num_classes, keep_probs)
        if order is not None:
            inv = np.empty_like(order)
            inv[order] = np.arange(order.shape[0])
            pred = pred.take(inv)
        return pred

    def predict(self, events, sensor_size=None, return_scores: bool = False):
        """One int16 label per event (input order); with ``return_scores`` the whole
        :class:`Prediction` (labels, scores, window, window_start_us, kept)."""
        pred = self.predict_all(events, sensor_size)
        return pred if return_scores else pred.labels

    def predict_proba(self, events, sensor_size=None) -> np.ndarray:
        """Class probabilities [N, num_classes] per event (float32, input order), under the
        same rule as the labels (``latest``: that window's; ``mean``: the average)."""
        return self.predict_all(events, sensor_size, keep_probs=True).probs

    # -- live -----------------------------------------------------------------------------
    def stream(self, packets: Iterable, sensor_size=None, keep_probs: bool = False) -> Iterator[Tuple[np.ndarray, Prediction]]:
        """Labels for a live source: yields ``(packet, Prediction)`` for each input packet, in
        order, as soon as all its events are final (about one window after they arrived;
        use ``batch_size=1`` for the shortest delay). Packets are structured arrays with
        fields x, y, t (µs), p (e.g. from an AEDAT4 driver), time-sorted."""
        eng = self.engine(sensor_size, keep_probs=keep_probs)
        pending: Deque[np.ndarray] = deque()  # packets whose labels are not all final yet
        done: List[Prediction] = []  # final results not yet handed out
        n_done = 0

        def ready():
            nonlocal n_done
            if not pending or n_done < pending[0].shape[0]:
                return
            pred = Prediction.concat(done, self.num_classes, keep_probs)
            pos = 0
            while pending and n_done - pos >= pending[0].shape[0]:
                pkt = pending.popleft()
                yield pkt, pred.take(slice(pos, pos + pkt.shape[0]))
                pos += pkt.shape[0]
            done[:] = [pred.take(slice(pos, None))]
            n_done -= pos

        for packet in packets:
            ev = as_event_packet(packet, f"packet {eng.num_packets}")
            out = eng.push(ev)
            pending.append(ev)
            done.append(out)
            n_done += len(out)
            yield from ready()
        out = eng.finish()
        done.append(out)
        n_done += len(out)
        yield from ready()


__all__ = ["Segmenter", "resolve_device", "training_sensor_size"]
