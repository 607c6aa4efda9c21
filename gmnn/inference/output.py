"""Writers of per-event predictions: HDF5 (default), CSV and NPZ, all incremental and atomic.

One row per input event, in the order the events were read, with the event itself
and its prediction:

=================  ========  =========================================================
field              dtype     meaning
=================  ========  =========================================================
x, y               uint16    pixel
t                  int64     µs since the first event (absolute start: ``t0_us``)
p                  int8      polarity 0/1
label              int16     the input's own label (-1 = none): ground truth if any
pred               int16     predicted class
score              float32   probability of ``pred``
window             int64     index of the window the prediction came from
window_start_us    int64     that window's start (same clock as ``t``)
kept               int8      1: the event was a node of that window's graph; 0: it was
                             dropped by ``n_max`` everywhere and took its nearest
                             node's prediction
instance           int32     predicted instance id (0 = none), stable across windows
probs              float32   [N, C] class probabilities (only with ``probs=true``)
=================  ========  =========================================================

Rows are appended as the stream advances, into a temp file next to the output that is
renamed to the final name only when the whole recording is done
(:func:`gmnn.data.formats.atomic_output`): an interrupted or failed run leaves no file
under the final name (a killed process may leave its hidden ``.NAME.*.tmp`` file,
which can be deleted). HDF5 and NPZ also hold the windows table (``windows/*``:
index, start_us, end_us, first_event, end_event, first_kept) and the settings.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import uuid
import zipfile
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np

from gmnn.data.formats import atomic_output
from gmnn.registry import Registry
from gmnn.inference.streaming import WINDOW_FIELDS, Prediction

# format name -> its PredictionWriter class (``suffixes``: the file suffixes that name it),
# registered below; a plugin registers its own: WRITERS.register("parquet", MyWriter)
WRITERS = Registry("prediction format")
OUTPUT_FORMAT = "gmnn-predictions"
OUTPUT_VERSION = 1
CHUNK_CACHE_BYTES = 1 << 20

EVENT_FIELDS = (("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("p", np.int8), ("label", np.int16))
PRED_FIELDS = (("pred", np.int16), ("score", np.float32), ("window", np.int64), ("window_start_us", np.int64),
               ("kept", np.int8), ("instance", np.int32))


def formats() -> Tuple[str, ...]:
    """The registered prediction formats: h5, csv, npz, then any a plugin registered."""
    built_in = [n for n in ("h5", "csv", "npz") if n in WRITERS]
    return tuple(built_in + sorted(set(WRITERS.names()) - set(built_in)))


def suffixes() -> Dict[str, str]:
    """File suffix -> the format it names (``.h5``/``.hdf5`` -> h5, ``.csv``, ``.npz``, ...)."""
    return {sfx: name for name in formats() for sfx in getattr(WRITERS.get(name), "suffixes", ())}


def resolve_format(path, fmt: Optional[str]) -> str:
    """The output format: ``fmt`` when given (a registered one), else from the suffix, else h5."""
    if fmt is not None:
        f = str(fmt).lower().lstrip(".")
        f = suffixes().get("." + f, f)  # hdf5 -> h5
        if f not in WRITERS:
            raise ValueError(f"format: expected one of {formats()}, got {fmt!r}")
        return f
    return suffixes().get(Path(path).suffix.lower(), "h5") if path is not None else "h5"


def _columns(events: np.ndarray, pred: Prediction) -> Dict[str, np.ndarray]:
    cols = {name: events[name] for name, _ in EVENT_FIELDS}
    cols.update(pred=pred.labels, score=pred.scores, window=pred.window, window_start_us=pred.window_start_us,
                kept=pred.kept.astype(np.int8),
                instance=(np.zeros(len(pred), np.int32) if pred.instances is None else pred.instances.astype(np.int32)))
    return cols


class PredictionWriter:
    """Base of the writers: ``with Writer(path, ...) as w: w.write(events, pred); w.write_windows(rows)``.

    The output appears under ``path`` only if the block ends without an exception.
    ``meta`` (JSON-able) is stored with the file (settings, source, class names, t0_us).
    """

    def __init__(self, path, *, num_classes: int, sensor_size: Tuple[int, int], meta: Optional[Mapping[str, Any]] = None,
                 with_probs: bool = False, overwrite: bool = False):
        self.path = Path(path)
        self.num_classes = int(num_classes)
        self.sensor_size = (int(sensor_size[0]), int(sensor_size[1]))
        self.meta = dict(meta or {})
        self.with_probs = bool(with_probs)
        self.overwrite = bool(overwrite)
        self.rows = 0
        self._atomic = None
        self.tmp: Optional[Path] = None

    def __enter__(self):
        self._atomic = atomic_output(self.path, overwrite=self.overwrite)
        self.tmp = self._atomic.__enter__()
        try:
            with self._naming_the_output():
                self._open()
        except BaseException as exc:
            self._atomic.__exit__(type(exc), exc, exc.__traceback__)
            raise
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            with self._naming_the_output():
                self._close(ok=exc_type is None)
        except BaseException as close_exc:
            self._atomic.__exit__(type(close_exc), close_exc, close_exc.__traceback__)
            raise
        self._atomic.__exit__(exc_type, exc, tb)  # renames on success, removes the temp file otherwise
        return False

    @contextlib.contextmanager
    def _naming_the_output(self):
        """An OSError of the hidden temp file (a full disk, a read-only folder) is re-raised
        naming the output the user asked for."""
        try:
            yield
        except OSError as exc:
            if exc.errno is None or str(self.path) in str(exc):
                raise
            raise OSError(exc.errno, f"{self.path}: could not write the predictions: {os.strerror(exc.errno)} (any "
                                     "previous file of that name is kept)") from exc

    def write(self, events: np.ndarray, pred: Prediction) -> None:
        if events.shape[0] != len(pred):
            raise ValueError(f"write: {events.shape[0]} events but {len(pred)} predictions")
        if self.with_probs and pred.probs is None:
            raise ValueError("write: this writer stores probabilities but the prediction has none (keep_probs)")
        if events.shape[0]:
            with self._naming_the_output():
                self._write(_columns(events, pred), pred.probs if self.with_probs else None)
            self.rows += events.shape[0]

    def write_windows(self, rows: np.ndarray) -> None:
        """Rows of :data:`~gmnn.inference.streaming.WINDOW_FIELDS` (ignored by CSV)."""
        with self._naming_the_output():
            self._write_windows(rows)

    # -- per format ---------------------------------------------------------------------
    def _open(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def _write(self, cols: Dict[str, np.ndarray], probs: Optional[np.ndarray]):  # pragma: no cover - abstract
        raise NotImplementedError

    def _close(self, ok: bool):  # pragma: no cover - abstract
        raise NotImplementedError

    def _write_windows(self, rows: np.ndarray) -> None:
        pass

    def _meta_json(self) -> str:
        return json.dumps({**self.meta, "rows": self.rows}, default=str)


class DiscardAfterError(io.RawIOBase):
    """The file object the HDF5 writer hands to h5py. Once a write fails (a full disk),
    it keeps the error and discards what follows, so that HDF5 can still close the file:
    a file HDF5 cannot flush stays open in the library, which then crashed the process at
    exit (exit 139). :meth:`check` raises the kept error."""

    def __init__(self, path):
        super().__init__()
        self._fh = open(path, "w+b")
        self.error: Optional[OSError] = None

    def readable(self):
        return True

    def writable(self):
        return True

    def seekable(self):
        return True

    def seek(self, offset, whence=io.SEEK_SET):
        return self._fh.seek(offset, whence)

    def tell(self):
        return self._fh.tell()

    def readinto(self, buf):
        return self._fh.readinto(buf)

    def write(self, data):
        n = memoryview(data).nbytes
        if self.error is None:
            try:
                return self._fh.write(data)
            except OSError as exc:
                self.error = exc
        self._fh.seek(n, io.SEEK_CUR)
        return n

    def truncate(self, size=None):
        if self.error is None:
            try:
                return self._fh.truncate(size)
            except OSError as exc:
                self.error = exc
        return size

    def flush(self):
        if self.error is None and not self._fh.closed:
            try:
                self._fh.flush()
            except OSError as exc:
                self.error = exc

    def close(self):
        if not self._fh.closed:
            self.flush()
            try:
                self._fh.close()
            except OSError as exc:
                self.error = self.error or exc
        super().close()

    def check(self):
        if self.error is not None:
            raise self.error


class H5PredictionWriter(PredictionWriter):
    """HDF5: ``/events/{x,y,t,p,label}`` (readable again by ``read_events``),
    ``/predictions/{pred,score,window,window_start_us,kept[,probs]}``, ``/windows/*``;
    root attributes ``format="gmnn-predictions"``, ``version``, ``sensor_size``, ``width``,
    ``height``, ``time_unit="us"``, ``class_names`` and ``meta`` (JSON). Resizable
    datasets, gzip level 1 with shuffle."""

    CHUNK = 65536
    suffixes = (".h5", ".hdf5")

    def _open(self):
        import h5py

        # a small chunk cache per dataset: rows are written once, in order (h5py's default of
        # 8 MB per dataset would hold ~100 MB for nothing)
        self._file = DiscardAfterError(self.tmp)
        self._f = h5py.File(self._file, "w", rdcc_nbytes=CHUNK_CACHE_BYTES)
        kw = dict(compression="gzip", compression_opts=1, shuffle=True)
        ev = self._f.create_group("events")
        pr = self._f.create_group("predictions")
        self._ds = {}
        for name, dt in EVENT_FIELDS:
            self._ds[name] = ev.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dt, chunks=(self.CHUNK,), **kw)
        for name, dt in PRED_FIELDS:
            self._ds[name] = pr.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dt, chunks=(self.CHUNK,), **kw)
        if self.with_probs:
            self._ds["probs"] = pr.create_dataset("probs", shape=(0, self.num_classes), maxshape=(None, self.num_classes),
                                                  dtype=np.float32, chunks=(self.CHUNK // 16, self.num_classes), **kw)
        wg = self._f.create_group("windows")
        self._win = {name: wg.create_dataset(name, shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(4096,))
                     for name in WINDOW_FIELDS}

    def _write(self, cols, probs):
        n0, n = self.rows, next(iter(cols.values())).shape[0]
        for name, a in cols.items():
            ds = self._ds[name]
            ds.resize((n0 + n,))
            ds[n0:] = a
        if probs is not None:
            self._ds["probs"].resize((n0 + n, self.num_classes))
            self._ds["probs"][n0:] = probs
        self._file.check()

    def _write_windows(self, rows):
        rows = np.asarray(rows, dtype=np.int64).reshape(-1, len(WINDOW_FIELDS))
        if rows.shape[0]:
            m0 = self._win["index"].shape[0]
            for j, name in enumerate(WINDOW_FIELDS):
                self._win[name].resize((m0 + rows.shape[0],))
                self._win[name][m0:] = rows[:, j]
        self._file.check()

    def _close(self, ok):
        try:
            if ok:
                a = self._f.attrs
                a["format"], a["version"] = OUTPUT_FORMAT, OUTPUT_VERSION
                a["sensor_size"] = np.asarray(self.sensor_size, dtype=np.int64)
                a["width"], a["height"] = self.sensor_size
                a["time_unit"] = "us"
                a["num_classes"] = self.num_classes
                a["class_names"] = json.dumps({str(k): v for k, v in (self.meta.get("class_names") or {}).items()})
                a["meta"] = self._meta_json()
        finally:
            self._f.close()
            self._file.close()
        if ok:
            self._file.check()


class CsvPredictionWriter(PredictionWriter):
    """CSV: a header, then one row per event (columns of the module table; ``prob_<id>``
    columns with probabilities). Readable again by ``read_events`` (extra columns ignored)."""

    suffixes = (".csv",)

    def _open(self):
        self._fh = open(self.tmp, "w", encoding="utf-8", newline="")
        names = [n for n, _ in EVENT_FIELDS] + [n for n, _ in PRED_FIELDS]
        if self.with_probs:
            names += [f"prob_{c}" for c in range(self.num_classes)]
        self._fh.write(",".join(names) + "\n")
        self._fmt = ["%d"] * 5 + ["%d", "%.6g", "%d", "%d", "%d", "%d"] + ["%.6g"] * (self.num_classes if self.with_probs else 0)

    def _write(self, cols, probs):
        n = next(iter(cols.values())).shape[0]
        table = np.empty((n, len(self._fmt)), dtype=object)
        for j, name in enumerate(list(cols)):
            table[:, j] = cols[name]
        if probs is not None:
            table[:, len(cols):] = probs
        np.savetxt(self._fh, table, fmt=self._fmt, delimiter=",")

    def _close(self, ok):
        self._fh.close()


class NpzPredictionWriter(PredictionWriter):
    """NPZ (uncompressed zip of .npy): arrays x, y, t, p, label, pred, score, window,
    window_start_us, kept[, probs], windows_<field>, sensor_size, t0_us, meta (JSON text).
    Columns are spooled to raw files in a hidden folder next to the output and assembled
    into the archive at the end, so memory stays bounded; ``np.load`` and ``read_events``
    read it."""

    suffixes = (".npz",)

    def _open(self):
        self._spool = self.path.with_name(f".{self.path.name}.{uuid.uuid4().hex[:8]}.parts")
        self._spool.mkdir(parents=True)
        self._fields: List[Tuple[str, np.dtype, Tuple[int, ...]]] = (
            [(n, np.dtype(d), ()) for n, d in EVENT_FIELDS + PRED_FIELDS]
            + ([("probs", np.dtype(np.float32), (self.num_classes,))] if self.with_probs else [])
            + [(f"windows_{n}", np.dtype(np.int64), ()) for n in WINDOW_FIELDS])
        self._fh = {n: open(self._spool / n, "wb") for n, _, _ in self._fields}
        self._count = {n: 0 for n, _, _ in self._fields}

    def _append(self, name, a, dtype):
        a = np.ascontiguousarray(a, dtype=dtype)
        self._fh[name].write(a.tobytes())
        self._count[name] += a.shape[0]

    def _write(self, cols, probs):
        for name, dt in EVENT_FIELDS + PRED_FIELDS:
            self._append(name, cols[name], dt)
        if probs is not None:
            self._append("probs", probs, np.float32)

    def _write_windows(self, rows):
        rows = np.asarray(rows, dtype=np.int64).reshape(-1, len(WINDOW_FIELDS))
        for j, name in enumerate(WINDOW_FIELDS):
            self._append(f"windows_{name}", rows[:, j], np.int64)

    def _close(self, ok):
        try:
            for fh in self._fh.values():
                fh.close()
            if ok:
                extra = {"sensor_size": np.asarray(self.sensor_size, dtype=np.int64),
                         "t0_us": np.asarray(int(self.meta.get("t0_us", 0)), dtype=np.int64),
                         "meta": np.asarray(self._meta_json())}
                with zipfile.ZipFile(self.tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
                    for name, dt, tail in self._fields:
                        header = {"descr": np.lib.format.dtype_to_descr(dt), "fortran_order": False,
                                  "shape": (self._count[name],) + tail}
                        with zf.open(name + ".npy", "w", force_zip64=True) as out, open(self._spool / name, "rb") as src:
                            np.lib.format.write_array_header_2_0(out, header)
                            shutil.copyfileobj(src, out, 1 << 22)
                    for name, a in extra.items():
                        with zf.open(name + ".npy", "w", force_zip64=True) as out:
                            np.lib.format.write_array(out, a, allow_pickle=False)
        finally:
            shutil.rmtree(self._spool, ignore_errors=True)


for _name, _cls in (("h5", H5PredictionWriter), ("csv", CsvPredictionWriter), ("npz", NpzPredictionWriter)):
    WRITERS.register(_name, _cls)


def open_writer(path, fmt: Optional[str] = None, **kwargs) -> PredictionWriter:
    """The writer for ``path`` in format ``fmt`` (default from the suffix, else HDF5)."""
    return WRITERS.get(resolve_format(path, fmt))(path, **kwargs)


__all__ = ["WRITERS", "formats", "suffixes", "resolve_format", "open_writer", "PredictionWriter", "H5PredictionWriter",
           "CsvPredictionWriter", "NpzPredictionWriter", "EVENT_FIELDS", "PRED_FIELDS", "OUTPUT_FORMAT"]
