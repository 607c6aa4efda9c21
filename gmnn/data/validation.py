"""The one validation of event columns, for every path that brings events in.

:func:`gmnn.data.formats.stream_from_columns` (every whole-file reader: HDF5, NumPy,
CSV, ESD ``.mat``, AEDAT4) and the chunked HDF5 reader of prediction
(:mod:`gmnn.inference.chunks`) both call :func:`check_event_columns` and
:func:`check_time_range`, so a file gets the same message whichever way it is read.
Rows are 0-based event indices in the file (``row0`` shifts them for a slice), and no
message depends on more than the first bad row, so a file read in chunks (in order) gets
the very message a whole read gives.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, Optional, Tuple

import numpy as np

from gmnn.data.events import UNLABELLED
from gmnn.data.timeunits import TO_US

# events are stored as int64 µs: a time whose µs value (or span) reaches 2**63 would wrap
INT64_LIMIT = float(2 ** 63)


def check_sensor_size(sensor_size, source: str) -> Tuple[int, int]:
    """``(width, height)`` as two positive integers, or a ValueError naming ``source``."""
    try:
        w, h = (int(v) for v in sensor_size)
    except (TypeError, ValueError):
        raise ValueError(f"{source}: sensor_size must be (width, height), got {sensor_size!r}") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"{source}: sensor_size must be positive (width, height), got {sensor_size!r}")
    return w, h


def check_column(values, name: str, source: str, n: Optional[int], row0: int = 0) -> np.ndarray:
    """A 1-D numeric column of ``n`` values (bool -> int8) without NaN/inf."""
    a = np.asarray(values)
    if a.ndim != 1:
        raise ValueError(f"{source}: field {name!r} must be 1-D, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{source}: field {name!r} has {a.shape[0]} values, expected {n} like field 'x'")
    if a.dtype == bool:
        a = a.astype(np.int8)
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise ValueError(f"{source}: field {name!r} must be numeric, got dtype {a.dtype}")
    if np.issubdtype(a.dtype, np.floating):
        bad = ~np.isfinite(a)
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{source}: field {name!r} holds non-finite values (first at row {row0 + r}: {a[r].item()!r})")
    return a


def whole(a: np.ndarray, name: str, source: str, row0: int = 0) -> np.ndarray:
    """``a`` as int64, refusing fractional values (pixel indices, labels)."""
    if np.issubdtype(a.dtype, np.floating):
        r = np.round(a)
        if not np.array_equal(r, a):
            bad = int(np.flatnonzero(r != a)[0])
            raise ValueError(f"{source}: field {name!r} must hold whole numbers, row {row0 + bad} is {a[bad].item()!r}")
        if r.size and float(np.abs(r).max()) >= INT64_LIMIT:
            bad = int(np.argmax(np.abs(r)))
            raise ValueError(f"{source}: field {name!r} row {row0 + bad} is {a[bad].item()!r}, beyond int64")
        return r.astype(np.int64)
    if a.dtype == np.uint64 and a.size and int(a.max()) > np.iinfo(np.int64).max:
        bad = int(np.argmax(a))
        raise ValueError(f"{source}: field {name!r} row {row0 + bad} is {int(a[bad])}, beyond int64")
    return a.astype(np.int64)


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def check_event_columns(x, y, t, p, label=None, *, source: str, sensor_size: Tuple[int, int],
                        row0: int = 0) -> Dict[str, Optional[np.ndarray]]:
    """Validate one set of event columns (a whole file or a slice starting at event ``row0``).

    Returns ``{"x", "y", "label"}`` as int64 (label None when absent), ``"p"`` as given and
    ``"t"`` numeric and finite in its source unit (see :func:`check_time_range`). Raises a
    ValueError naming ``source``, the field, the first bad row and its value for NaN/inf,
    fractional pixel indices or labels, pixels outside ``sensor_size`` = (W, H),
    polarities other than -1/0/+1 and labels outside -1..32767.
    """
    w, h = sensor_size
    x = check_column(x, "x", source, None, row0)
    n = x.shape[0]
    y = check_column(y, "y", source, n, row0)
    t = check_column(t, "t", source, n, row0)
    p = check_column(p, "p", source, n, row0)
    x, y = whole(x, "x", source, row0), whole(y, "y", source, row0)
    for name, a, size in (("x", x, w), ("y", y, h)):
        bad = (a < 0) | (a >= size)
        if bad.any():
            r = _first(bad)
            raise ValueError(
                f"{source}: field {name!r} outside the sensor ({w}x{h}): row {row0 + r} is {int(a[r])}, expected "
                f"0..{size - 1} (0-based); pass sensor_size=(width, height) for another sensor")
    bad = ~((p == 0) | (p == 1) | (p == -1))
    if bad.any():
        r = _first(bad)
        raise ValueError(f"{source}: field 'p' must be -1/+1 or 0/1, row {row0 + r} is {p[r].item()!r}")
    if label is not None:
        label = whole(check_column(label, "label", source, n, row0), "label", source, row0)
        bad = (label < UNLABELLED) | (label > np.iinfo(np.int16).max)
        if bad.any():
            r = _first(bad)
            raise ValueError(f"{source}: field 'label' must lie in {UNLABELLED}..32767, row {row0 + r} is {int(label[r])}")
    return {"x": x, "y": y, "t": t, "p": p, "label": label}


def check_time_range(t: np.ndarray, unit: str, source: str, row0: int = 0, t_ref=None) -> None:
    """Timestamps ``t`` in ``unit`` must fit int64 microseconds, absolute and relative to
    ``t_ref`` (default: their minimum); otherwise a ValueError naming the row and value."""
    if t.size == 0:
        return
    f = TO_US[unit]
    tf = t.astype(np.float64)
    over = np.abs(tf) * f >= INT64_LIMIT
    ref = float(tf.min()) if t_ref is None else float(t_ref)
    over |= np.abs(tf - ref) * f >= INT64_LIMIT
    if over.any():
        r = _first(over)
        v = t[r].item()
        raise ValueError(f"{source}: field 't' row {row0 + r} is {v!r} ({unit}), beyond the int64 microseconds "
                         f"events are stored in (about ±9.2e18 µs, ±292,000 years, also as a span from the first "
                         "event); check the time column and its unit")


__all__ = ["check_sensor_size", "check_column", "whole", "check_event_columns", "check_time_range", "INT64_LIMIT"]


def check_data_root(root, expected: str) -> Path:
    """The one check of a dataset folder (``data.root``), made by the config checks before a
    run (:func:`gmnn.training.train.validate_config`) and by the data module alike, so both
    raise the same error: unset -> ValueError; absent or empty -> FileNotFoundError; a file
    -> NotADirectoryError. ``expected`` says what the folder should hold."""
    if root is None or str(root).strip() in ("", "???"):
        raise ValueError(f"data.root is required: this data source needs the dataset folder; pass "
                         f"data.root=/path/to/dataset ({expected})")
    path = Path(str(root)).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"data.root: {str(path)!r} does not exist; expected {expected}")
    if not path.is_dir():
        raise NotADirectoryError(f"data.root: {str(path)!r} is not a directory; expected {expected}")
    if not any(path.iterdir()):
        raise FileNotFoundError(f"data.root: {str(path)!r} is empty; expected {expected}")
    return path
