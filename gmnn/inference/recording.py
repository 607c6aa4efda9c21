"""Predict whole recordings: file (or folder of files) in, prediction file(s) out.

:func:`predict_file` streams a recording through a :class:`~gmnn.inference.Segmenter`:
HDF5 in chunks (bounded memory), other formats read whole; predictions are written
as they become final (:mod:`gmnn.inference.output`); a tqdm bar shows events per
second and the summary gives the real-time factor (stream duration / processing time).
With ``plots`` it also draws the picture, 3-D view and animation of the recording
from a bounded sample kept during the pass.
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path
from typing import Any, Callable, Deque, Dict, List, Optional

import numpy as np

from gmnn.atomic import missing
from gmnn.data.events import EVENT_DTYPE
from gmnn.inference.chunks import DEFAULT_CHUNK, open_recording
from gmnn.inference.output import open_writer, resolve_format, suffixes
from gmnn.inference.streaming import Prediction

PRED_TAG = ".pred"  # default outputs are <stem>.pred.<format>; folder inputs skip such files


def default_output(input_path, fmt: str) -> Path:
    """``rec.h5`` -> ``rec.pred.h5`` (``.csv``/``.npz`` for those formats), next to the input;
    a folder ``rec/`` -> ``rec.pred.h5`` beside it."""
    p = Path(input_path)
    stem = p.name if p.is_dir() else p.stem
    return p.with_name(f"{stem}{PRED_TAG}.{fmt}")


class _EventFifo:
    """The events read but not yet written, so rows can be paired with their predictions."""

    def __init__(self):
        self._q: Deque[np.ndarray] = deque()
        self.size = 0

    def put(self, ev: np.ndarray):
        if ev.shape[0]:
            self._q.append(ev)
            self.size += ev.shape[0]

    def take(self, n: int) -> np.ndarray:
        parts, need = [], n
        while need:
            head = self._q[0]
            if head.shape[0] <= need:
                parts.append(self._q.popleft())
                need -= head.shape[0]
            else:
                parts.append(head[:need])
                self._q[0] = head[need:]
                need = 0
        self.size -= n
        return np.concatenate(parts) if len(parts) != 1 else parts[0]


class _PlotSample:
    """What the pictures need, kept within bounds during the pass: every event (with its
    predicted class and instance id, -1 where the prediction has none) of one chosen window,
    and every ``step``-th event of the whole stream."""

    def __init__(self, window: Optional[tuple], num_events: int, max_points: int):
        self.window = window  # (index, start_us, end_us) or None
        self.step = max(1, -(-num_events // max(1, max_points)))
        self.win_parts: List[tuple] = []
        self.all_parts: List[tuple] = []
        self.offset = 0

    def add(self, ev: np.ndarray, pred: Prediction):
        inst = np.full(len(pred), -1, np.int32) if pred.instances is None else pred.instances
        if self.window is not None:
            _, lo, hi = self.window
            sel = (ev["t"] >= lo) & (ev["t"] < hi)
            if sel.any():
                self.win_parts.append((ev[sel], pred.labels[sel], inst[sel]))
        first = (-self.offset) % self.step
        idx = np.arange(first, ev.shape[0], self.step)
        if idx.size:
            self.all_parts.append((ev[idx], pred.labels[idx], inst[idx]))
        self.offset += ev.shape[0]

    @staticmethod
    def _join(parts):
        """(events, labels, instance ids or None where the prediction had none)."""
        if not parts:
            return np.zeros(0, EVENT_DTYPE), np.zeros(0, np.int16), None
        inst = np.concatenate([p[2] for p in parts])
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                None if (inst < 0).any() else inst)


def plots_dir_for(output: Path) -> Path:
    """Where the pictures of ``rec.pred.h5`` go by default: ``rec_plots/`` beside it."""
    return output.with_name((output.name.split(".")[0] or "predictions") + "_plots")


def predict_file(segmenter, input_path, output=None, *, fmt: Optional[str] = None, overwrite: bool = False,
                 chunk_size: Optional[int] = DEFAULT_CHUNK, probs: bool = False, progress: bool = True,
                 sensor_size=None, plots: bool = False, plots_dir=None, plot_window: Optional[int] = None,
                 plot_max_points: int = 50_000, plot_frames: int = 40, echo: Callable[[str], Any] = print,
                 read_kwargs: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """Predict one recording and write one row per event to ``output``.

    Returns a summary: output path, events, windows, fallback events (``kept == 0``),
    stream duration, processing time, events per second, real-time factor, plot files.
    Raises FileExistsError when ``output`` exists and not ``overwrite`` (before any work).
    """
    from tqdm import tqdm

    in_path = Path(input_path)
    if not in_path.exists():
        raise FileNotFoundError(f"input: {str(in_path)!r} {missing(in_path)}")
    if in_path.is_dir() and not (in_path / "events").is_dir():
        raise IsADirectoryError(f"input: {str(in_path)!r} is a folder of recordings; use predict_path for folders")
    [(_, out, fmt)] = plan_outputs(in_path, output, fmt, overwrite)
    if out.is_dir():
        raise IsADirectoryError(f"output: {str(out)!r} is a folder, expected a file path")

    t_start = time.perf_counter()
    forward0 = segmenter.forward_seconds
    rec = open_recording(in_path, chunk_size=chunk_size, sensor_size=sensor_size, **dict(read_kwargs or {}))
    engine = segmenter.engine(rec.sensor_size, keep_probs=probs)
    n_windows = engine.num_windows_for_span(rec.span_us)
    sample = None
    if plots:
        k = n_windows // 2 if plot_window is None else int(plot_window)
        if not 0 <= k < n_windows:
            raise ValueError(f"plot_window: the recording has windows 0..{n_windows - 1}, got {plot_window}")
        w_start = k * engine.stride_us  # the recording's t starts at 0
        sample = _PlotSample((k, w_start, w_start + engine.window_us), rec.num_events, plot_max_points)
    meta = {
        "source": str(in_path), "input_format": rec.meta.get("format"), "t0_us": int(rec.meta.get("t0_us", 0)),
        "checkpoint": segmenter.info.get("path"), "variant": segmenter.info.get("variant"),
        "epoch": segmenter.info.get("epoch"), "global_step": segmenter.info.get("global_step"),
        "class_names": {int(k): v for k, v in segmenter.class_names.items()},
        "settings": segmenter.settings(), "num_windows": n_windows,
    }
    fifo = _EventFifo()
    n_fallback = 0
    with open_writer(out, fmt, num_classes=segmenter.num_classes, sensor_size=rec.sensor_size, meta=meta,
                     with_probs=probs, overwrite=overwrite) as writer, \
            tqdm(total=rec.num_events, unit="ev", unit_scale=True, disable=not progress, desc=in_path.name,
                 dynamic_ncols=True) as bar:

        def emit(pred: Prediction):
            nonlocal n_fallback
            if len(pred):
                ev = fifo.take(len(pred))
                writer.write(ev, pred)
                n_fallback += int((~pred.kept).sum())
                if sample is not None:
                    sample.add(ev, pred)
                bar.update(len(pred))
            writer.write_windows(engine.drain_windows())

        for chunk in rec.chunks():
            fifo.put(chunk)
            emit(engine.push(chunk))
        emit(engine.finish())
        if writer.rows != rec.num_events:  # the engine returns every event exactly once
            raise RuntimeError(f"{in_path}: wrote {writer.rows} predictions for {rec.num_events} events")
    wall = time.perf_counter() - t_start
    duration_s = rec.span_us / 1e6
    summary = {
        "input": str(in_path), "output": str(out), "format": fmt, "events": rec.num_events, "windows": n_windows,
        "fallback_events": n_fallback, "chunked": rec.chunked, "duration_s": duration_s, "wall_s": wall,
        "forward_s": segmenter.forward_seconds - forward0, "events_per_s": rec.num_events / wall if wall > 0 else float("inf"),
        "realtime_factor": duration_s / wall if wall > 0 else float("inf"), "plots": [],
    }
    if sample is not None:
        summary["plots"] = _draw(sample, segmenter, rec.sensor_size, Path(plots_dir) if plots_dir else plots_dir_for(out),
                                 overwrite, plot_frames)
    if echo:
        echo(f"{in_path.name}: {rec.num_events} events ({duration_s:.3f} s of stream, {n_windows} windows, "
             f"{n_fallback} labelled by fallback) in {wall:.2f} s: {summary['events_per_s']:,.0f} ev/s, "
             f"real-time factor {summary['realtime_factor']:.2f} (stream duration / processing time) -> {out}")
    return summary


def _draw(sample: _PlotSample, segmenter, sensor_size, folder: Path, overwrite: bool, frames: int) -> List[str]:
    from gmnn.viz import animate, html_3d, plot_window

    k, lo, hi = sample.window
    names, nc = segmenter.class_names, segmenter.num_classes
    files = []
    ev, lab, inst = sample._join(sample.win_parts)
    if ev.shape[0]:
        files.append(plot_window(ev, lab, None, sensor_size, folder / f"window_{k:05d}.png", num_classes=nc,
                                 class_names=names, title=f"window {k} ({lo / 1000:.0f}-{hi / 1000:.0f} ms)",
                                 overwrite=overwrite, instances=inst))
        files.append(html_3d(ev, lab, sensor_size, folder / f"window_{k:05d}_3d.html", num_classes=nc,
                             class_names=names, title=f"window {k}: events by predicted class", overwrite=overwrite,
                             instances=inst))
    ev_all, lab_all, inst_all = sample._join(sample.all_parts)
    if ev_all.shape[0]:
        files.append(animate(ev_all, lab_all, sensor_size, folder / "stream.gif", num_frames=frames, num_classes=nc,
                             class_names=names, title="predicted", overwrite=overwrite))
        if inst_all is not None:  # the stream's stable ids: an object keeps its colour from frame to frame
            files.append(animate(ev_all, lab_all, sensor_size, folder / "stream_instances.gif", num_frames=frames,
                                 title="predicted instances", overwrite=overwrite, instances=inst_all))
    return [str(f) for f in files]


def recording_files(folder: Path) -> List[Path]:
    """The recordings of a folder: files with a known suffix, not hidden, not ``*.pred.*`` outputs."""
    from gmnn.data.io import KNOWN_FORMATS

    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in KNOWN_FORMATS
                  and not p.name.startswith(".") and PRED_TAG + "." not in p.name)


def check_output_suffix(output: Path, fmt: Optional[str]) -> None:
    """Without ``format=``, the output's suffix must name a format (``output=x.txt`` got HDF5
    bytes that ``read_events``, which picks the reader by the suffix, could not read back);
    a known suffix must agree with an explicit ``format=``. An unknown suffix with
    ``format=`` given is the user's choice (``o.data`` as npz)."""
    named = suffixes().get(output.suffix.lower())
    if named is None and fmt is None:
        raise ValueError(f"output: {str(output)!r} ends in {output.suffix or 'no suffix'!r}; predictions are written as "
                         f"{', '.join(suffixes())} (the suffix names the format, as read_events reads it), or pass format=")
    if named is not None and fmt is not None and named != resolve_format(None, fmt):
        raise ValueError(f"output: {str(output)!r} names the {named} format but format={fmt} was given; "
                         f"end the output in .{resolve_format(None, fmt)} or leave format unset")


def plan_outputs(input_path, output=None, fmt: Optional[str] = None, overwrite: bool = False) -> List[tuple]:
    """``(input, output, format)`` for each recording of ``input_path``: a file, an ESD
    condition folder (``events/left.mat``) or a folder of recordings (one
    ``<stem>.pred.<format>`` each, into ``output`` as a folder, default ``<folder>_pred/``).
    Checks every output (exists, clashes) before anything is read; imports no torch."""
    in_path = Path(input_path)
    if not in_path.exists():
        raise FileNotFoundError(f"input: {str(in_path)!r} {missing(in_path)}")
    if in_path.is_file() or (in_path / "events").is_dir():
        if output is not None and Path(output).is_dir():  # into that folder, under the default name
            f = resolve_format(None, fmt)
            out = Path(output) / default_output(in_path, f).name
        else:
            f = resolve_format(output, fmt)
            out = Path(output) if output is not None else default_output(in_path, f)
            check_output_suffix(out, fmt)
        plan = [(in_path, out, f)]
    else:
        files = recording_files(in_path)
        if not files:
            from gmnn.data.io import KNOWN_FORMATS

            raise ValueError(f"input: folder {str(in_path)!r} holds no recordings; known formats: {', '.join(KNOWN_FORMATS)}")
        f = resolve_format(None, fmt)
        out_dir = Path(output) if output is not None else in_path.with_name(in_path.name + "_pred")
        if out_dir.exists() and not out_dir.is_dir():
            raise NotADirectoryError(f"output: {str(out_dir)!r} is a file; a folder input needs an output folder")
        plan = [(p, out_dir / f"{p.stem}{PRED_TAG}.{f}", f) for p in files]
        outs = [o for _, o, _ in plan]
        dup = sorted({str(o) for o in outs if outs.count(o) > 1})
        if dup:
            raise ValueError(f"input: several recordings would write {dup}; put them in separate folders")
    existing = [str(o) for _, o, _ in plan if o.exists()]
    if existing and not overwrite:
        what = f"{existing[0]!r} exists" if len(existing) == 1 else f"{existing} exist"
        raise FileExistsError(f"output: {what}; pass overwrite=true to replace")
    for i, o, _ in plan:
        if o.resolve() == i.resolve():
            raise ValueError(f"output: {str(o)!r} is the input file; choose another output path")
    return plan


class RecordingsFailed(RuntimeError):
    """Some recordings of a folder could not be predicted; the others were.

    ``failures``: ``[(input path, error)]``; ``results``: the summaries of the others."""

    def __init__(self, failures: List[tuple], results: List[Dict[str, Any]]):
        self.failures, self.results = list(failures), list(results)
        total = len(self.failures) + len(self.results)
        lines = [f"{len(self.failures)} of {total} recordings failed (the others were predicted):"]
        lines += [f"  {p}: {' '.join(str(e).split()) or type(e).__name__}" for p, e in self.failures]
        super().__init__("\n".join(lines))


def predict_plan(segmenter, plan: List[tuple], *, overwrite: bool = False, echo: Callable[[str], Any] = print,
                 per_input: Optional[Callable[[Path], Dict[str, Any]]] = None, **kwargs) -> List[Dict[str, Any]]:
    """:func:`predict_file` for each ``(input, output, format)`` of ``plan``. A recording
    that fails with a bad-input error (ValueError, OSError) does not stop the others: each
    failure is reported as it happens and all of them at the end (:class:`RecordingsFailed`)."""
    results, failures = [], []
    for i, o, f in plan:
        extra = per_input(i) if per_input else {}
        try:
            results.append(predict_file(segmenter, i, o, fmt=f, overwrite=overwrite, echo=echo, **kwargs, **extra))
        except (ValueError, OSError) as exc:
            if len(plan) == 1:
                raise
            failures.append((i, exc))
            if echo:
                echo(f"{i.name}: FAILED: {' '.join(str(exc).split())}")
    if failures:
        raise RecordingsFailed(failures, results)
    return results


def predict_path(segmenter, input_path, output=None, *, fmt: Optional[str] = None, overwrite: bool = False,
                 **kwargs) -> List[Dict[str, Any]]:
    """:func:`predict_file` for every recording of :func:`plan_outputs` (see :func:`predict_plan`)."""
    return predict_plan(segmenter, plan_outputs(input_path, output, fmt, overwrite), overwrite=overwrite, **kwargs)


__all__ = ["predict_file", "predict_path", "predict_plan", "RecordingsFailed", "plan_outputs", "default_output", "recording_files", "plots_dir_for"]
