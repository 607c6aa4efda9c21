"""On-disk cache of the windowed events of one split.

Loading and windowing ESD ``.mat`` files takes minutes, so each split is windowed
once and saved as one ``torch.save`` file of compact columns (about 15 bytes per kept
event): ``x``, ``y`` (int16), ``t`` (int32, µs since the window start), ``p`` (int8),
``label`` (int16), ``instance`` (int32, the stream's ids, 0 = none), all windows concatenated, with ``offsets`` [W + 1] marking where
each window starts, and per-window ``window_start_us``, ``num_events_total`` (before
N_max) and ``seq`` (index into the per-sequence lists ``sequences``, ``condition``,
``conditions``, ``sensor_size``). Graphs are built from these columns on the fly
(:func:`gmnn.data.graphs.graph_from_columns`), which is cheap and keeps the cache
independent of node-feature choices such as ``use_polarity``.

The file name carries a hash of everything that changes its content (format
version, windowing settings, label mapping, data source spec, and the name, size and
mtime of every input file), so a changed setting or input builds a new file and an
unchanged one is reused. Files are written to a temporary name in the same folder and
renamed into place, so a crash never leaves a half-written cache. Loading memory-maps
the tensors, so forked loader workers share one copy.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Mapping, Sequence

import numpy as np
import torch

from gmnn.atomic import write_with_atomic
from gmnn.config.data import DataConfig
from gmnn.data.graphs import check_subsample, conditions_as_text, kept_indices, window_bounds

log = logging.getLogger(__name__)

FORMAT_VERSION = 3  # 3: instance column
_I16_MAX = np.iinfo(np.int16).max

# Incremented each time a split is built (not loaded); tests use it to tell a reuse
# from a rebuild, logs use it to say what happened.
BUILD_COUNT = 0


@dataclass(frozen=True)
class WindowSettings:
    """Everything about windowing that changes the cached content."""

    window_us: int = 100_000
    stride_us: int = 100_000
    n_max: int = DataConfig.n_max
    min_events: int = 100
    subsample: str = "recent"

    def __post_init__(self):
        for name in ("window_us", "stride_us", "n_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v <= 0:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")
        if int(self.window_us) >= 2**31:
            raise ValueError(f"window_us: must be below 2**31 µs (cached times are int32), got {self.window_us}")
        if isinstance(self.min_events, bool) or int(self.min_events) != self.min_events or self.min_events < 0:
            raise ValueError(f"min_events: expected an integer >= 0, got {self.min_events!r}")
        check_subsample(self.subsample)


def fingerprint(path) -> List[Any]:
    """(name, size, mtime_ns) of a file, or of every file under a folder (sorted)."""
    p = Path(path)
    if p.is_file():
        st = p.stat()
        return [[str(p.resolve()), st.st_size, st.st_mtime_ns]]
    if p.is_dir():
        out = []
        for f in sorted(q for q in p.rglob("*") if q.is_file()):
            st = f.stat()
            out.append([str(f.resolve()), st.st_size, st.st_mtime_ns])
        return out
    raise FileNotFoundError(f"cache input {p}: no such file or folder")


def cache_key(settings: Mapping[str, Any], inputs: Sequence) -> str:
    """Hex digest over the format version, ``settings`` (JSON-able) and input fingerprints."""
    blob = json.dumps(
        {"format_version": FORMAT_VERSION, "settings": settings, "inputs": [fingerprint(i) for i in inputs]},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def window_stream(stream, settings: WindowSettings) -> Dict[str, Any]:
    """Window one :class:`~gmnn.data.events.EventStream` into compact columns.

    Windows with fewer than ``max(min_events, 1)`` events are skipped and counted.
    """
    stream.sort()
    ev = stream.events
    width, height = (int(s) for s in stream.sensor_size)
    if width > _I16_MAX or height > _I16_MAX:
        raise ValueError(f"sensor_size {stream.sensor_size}: too large for the int16 cache columns")
    b = window_bounds(ev["t"], settings.window_us, settings.stride_us)
    counts = b[:, 3] - b[:, 2]
    keep = counts >= max(int(settings.min_events), 1)
    b_kept = b[keep]
    kept = [kept_indices(i0, i1, settings.n_max, settings.subsample) for _s, _e, i0, i1 in b_kept]
    sizes = np.array([k.size for k in kept], dtype=np.int64)
    idx = np.concatenate(kept) if kept else np.zeros(0, np.int64)
    t_rel = ev["t"][idx] - np.repeat(b_kept[:, 0], sizes)
    return {
        "x": ev["x"][idx].astype(np.int16),
        "y": ev["y"][idx].astype(np.int16),
        "t": t_rel.astype(np.int32),
        "p": ev["p"][idx].astype(np.int8),
        "label": ev["label"][idx].astype(np.int16),
        "instance": ev["instance"][idx].astype(np.int32),
        "sizes": sizes,
        "window_start_us": b_kept[:, 0].astype(np.int64),
        "num_events_total": counts[keep].astype(np.int64),
        "skipped": int((~keep).sum()),
        "sensor_size": [width, height],
        "num_events_stream": int(len(ev)),
    }


def assemble(per_sequence: Iterable[Dict[str, Any]], names: Sequence[Mapping[str, Any]]) -> Dict[str, Any]:
    """Concatenate :func:`window_stream` outputs into one split payload.

    ``names`` gives, per sequence, ``sequence``, ``condition`` and ``conditions``.
    """
    cols = {k: [] for k in ("x", "y", "t", "p", "label", "instance", "sizes", "window_start_us", "num_events_total",
                            "seq")}
    skipped, per_seq_windows, per_seq_skipped, sensor_sizes = 0, [], [], []
    for i, part in enumerate(per_sequence):
        for k in ("x", "y", "t", "p", "label", "instance", "sizes", "window_start_us", "num_events_total"):
            cols[k].append(part[k])
        cols["seq"].append(np.full(len(part["sizes"]), i, dtype=np.int64))
        skipped += part["skipped"]
        per_seq_windows.append(len(part["sizes"]))
        per_seq_skipped.append(part["skipped"])
        sensor_sizes.append(part["sensor_size"])
    dtypes = {"x": np.int16, "y": np.int16, "t": np.int32, "p": np.int8, "label": np.int16, "instance": np.int32,
              "sizes": np.int64, "window_start_us": np.int64, "num_events_total": np.int64, "seq": np.int64}
    arr = {k: (np.concatenate(v) if v else np.zeros(0, dtypes[k])).astype(dtypes[k], copy=False) for k, v in cols.items()}
    offsets = np.zeros(len(arr["sizes"]) + 1, dtype=np.int64)
    np.cumsum(arr["sizes"], out=offsets[1:])
    labels = arr["label"].astype(np.int64)
    hist = np.bincount(labels[labels >= 0]) if (labels >= 0).any() else np.zeros(0, np.int64)
    names = list(names)
    if len(names) != len(per_seq_windows):
        raise ValueError(f"assemble: {len(names)} names for {len(per_seq_windows)} sequences")
    return {
        "format_version": FORMAT_VERSION,
        **{k: torch.from_numpy(np.ascontiguousarray(arr[k]))
           for k in ("x", "y", "t", "p", "label", "instance", "window_start_us", "num_events_total", "seq")},
        "offsets": torch.from_numpy(offsets),
        "sequences": [str(n["sequence"]) for n in names],
        "condition": [str(n.get("condition", "")) for n in names],
        "conditions": [conditions_as_text(n.get("conditions")) for n in names],
        "sensor_size": sensor_sizes,
        "windows_per_sequence": per_seq_windows,
        "skipped_per_sequence": per_seq_skipped,
        "skipped": int(skipped),
        "label_hist": torch.from_numpy(hist.astype(np.int64)),
        "unlabelled_events": int((labels < 0).sum()),
        "instance_segments": instance_segments(arr["instance"], arr["sizes"]),
    }


def instance_segments(instance: np.ndarray, sizes: np.ndarray) -> int:
    """Ground-truth object segments of a split: distinct (window, instance id > 0) pairs."""
    win = np.repeat(np.arange(len(sizes), dtype=np.int64), sizes)
    has = instance > 0
    if not has.any():
        return 0
    return int(np.unique(win[has] * (int(instance.max()) + 1) + instance[has]).size)


def save_atomic(obj: Any, path) -> None:
    """``torch.save`` to a temporary file beside ``path``, then rename it into place."""
    write_with_atomic(path, lambda f: torch.save(obj, f), what="window cache")


def load_payload(path) -> Dict[str, Any]:
    """Load a cached split (memory-mapped, ``weights_only``)."""
    payload = torch.load(Path(path), mmap=True, weights_only=True)
    if payload.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: cache format {payload.get('format_version')}, expected {FORMAT_VERSION}")
    return payload


def _load_and_window(job):
    load_fn, item, settings = job
    return window_stream(load_fn(item), settings)


def build_payload(
    items: Sequence[Any],
    load_fn: Callable[[Any], Any],
    names: Sequence[Mapping[str, Any]],
    settings: WindowSettings,
    workers: int = 0,
    progress: bool = True,
    desc: str = "windows",
) -> Dict[str, Any]:
    """Load each of ``items`` with ``load_fn`` (-> EventStream), window it and assemble.

    ``workers > 0`` loads sequences in that many processes (``load_fn`` must pickle);
    windows come back in the order of ``items`` either way.
    """
    from gmnn.progress import EventProgress

    jobs = [(load_fn, item, settings) for item in items]
    parts = []
    with EventProgress(len(jobs), desc, "seq", progress) as bar:  # events/s of the sequences read
        if workers and workers > 0 and len(jobs) > 1:
            from gmnn import processes  # never fork: torch threads may run here (gmnn/processes.py)

            for part in processes.imap(_load_and_window, jobs, int(workers), what=f"{desc}: loading sequences"):
                parts.append(part)
                bar.step(1, part["num_events_stream"])
        else:
            for job in jobs:
                parts.append(_load_and_window(job))
                bar.step(1, parts[-1]["num_events_stream"])
    return assemble(parts, names)


def get_or_build(
    cache_dir,
    split: str,
    key: str,
    build: Callable[[], Dict[str, Any]],
) -> tuple:
    """Path of the cached ``split`` for ``key``, building it with ``build()`` if absent.

    Returns ``(path, status)`` with status ``"reused"`` or ``"built"``.
    """
    global BUILD_COUNT
    path = Path(cache_dir) / f"{split}-{key}.pt"
    if path.is_file():
        return path, "reused"
    payload = build()
    payload["key"] = key
    save_atomic(payload, path)
    BUILD_COUNT += 1
    log.info("built window cache %s (%d windows, %d skipped)", path, len(payload["offsets"]) - 1, payload["skipped"])
    return path, "built"
