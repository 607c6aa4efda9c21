"""One entry point for event files: :func:`read_events` picks the reader by file type,
:func:`write_events` the writer.

The suffix decides, except for HDF5 (``.h5``/``.hdf5``/``.mat``), where the
content does: an ``/events`` group means DSEC or the project's format, an
``event_labeled`` variable (MATLAB v5, or v7.3 = HDF5 with a MATLAB header)
means ESD.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Optional

from gmnn.data.events import EventStream
from gmnn.registry import Registry


@dataclass(frozen=True)
class EventFormat:
    """An event file type: its description (docs/data.md has the details), how it is read
    (``read(path, **kwargs) -> EventStream``) and written (``write(path, stream, overwrite,
    **kwargs)``; None: read only)."""

    description: str
    read: Callable[..., EventStream]
    write: Optional[Callable[..., Path]] = None


# suffix -> EventFormat; a plugin registers its own: FORMATS.register(".xyz", EventFormat(...))
FORMATS = Registry("event file format")


class _Descriptions(Mapping):
    """suffix -> description of every registered event file format (a live view of :data:`FORMATS`)."""

    def __getitem__(self, suffix: str) -> str:
        if suffix not in FORMATS:
            raise KeyError(suffix)
        return FORMATS.get(suffix).description

    def __iter__(self) -> Iterator[str]:  # the built-in ones in their order, then a plugin's
        return iter([n for n in _BUILT_IN if n in FORMATS] + sorted(set(FORMATS.names()) - set(_BUILT_IN)))

    def __len__(self) -> int:
        return len(FORMATS)


KNOWN_FORMATS: Mapping[str, str] = _Descriptions()


def _read_hdf5(path: Path, **kwargs) -> EventStream:
    """HDF5 (``.h5``/``.hdf5``/``.mat``): the content decides, an ``/events`` group (DSEC or
    the project's format) or an ESD ``event_labeled`` variable (MATLAB v5, or v7.3)."""
    from gmnn.data import esd, formats

    suffix = path.suffix.lower()
    if suffix != ".mat" and formats.is_events_h5(path):
        return formats.read_h5_events(path, **kwargs)
    if suffix == ".mat" or _is_mat73(path):
        return esd.load_sequence(path, **kwargs)
    if not _is_hdf5(path):
        raise ValueError(f"{path}: not an HDF5 file (no HDF5 signature; {_first_bytes(path)}); expected HDF5 "
                         "with /events/{x,y,t,p} or an ESD MATLAB v7.3 file")
    raise ValueError(f"{path}: HDF5 file with neither an /events group nor a MATLAB v7.3 header; "
                     "expected /events/{x,y,t,p} or an ESD event_labeled variable")


def _lazy(module: str, name: str) -> Callable[..., Any]:
    """``module.name`` imported at the call (keeps ``import gmnn.data.io`` light)."""
    def call(*args, **kwargs):
        import importlib

        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    return call


def _write_mat(path, stream, overwrite=False, **kwargs):
    return _lazy("gmnn.data.esd", "write_esd_mat")(path, stream, **kwargs)


def _write_csv(path, stream, overwrite=False, **kwargs):
    return _lazy("gmnn.data.formats", "write_events_csv")(path, stream, overwrite=overwrite)


def _write_numpy(path, stream, overwrite=False, **kwargs):
    return _lazy("gmnn.data.formats", "write_events_numpy")(path, stream, overwrite=overwrite)


_H5 = "HDF5 with /events/{x,y,t,p[,label]} (DSEC, t in µs; or the project's format), or an ESD MATLAB v7.3 file"
_write_h5 = _lazy("gmnn.data.formats", "write_events_h5")
_numpy = _lazy("gmnn.data.formats", "read_numpy_events")
_csv = _lazy("gmnn.data.formats", "read_csv_events")
_FORMATS = {
    ".mat": EventFormat("ESD event file, MATLAB v5 or v7.3, variable event_labeled (N x 6: x, y, p, t, depth, label)",
                        _read_hdf5, _write_mat),
    ".h5": EventFormat(_H5, _read_hdf5, _write_h5),
    ".hdf5": EventFormat("same as .h5", _read_hdf5, _write_h5),
    ".npy": EventFormat("structured array (x, y, t, p[, label]) or N x k array with columns= (e.g. 'xytp')", _numpy,
                        _write_numpy),
    ".npz": EventFormat("as .npy, or separate x, y, t, p[, label] arrays", _numpy, _write_numpy),
    ".csv": EventFormat("table with header x, y, p, t[, label, id, ...], any order and case", _csv, _write_csv),
    ".txt": EventFormat("as .csv (delimiter sniffed)", _csv, _write_csv),
    ".aedat4": EventFormat("AEDAT4 recording (needs the optional 'aedat' package)",
                           _lazy("gmnn.data.formats", "read_aedat4_events")),
}
_BUILT_IN = tuple(_FORMATS)
for _suffix, _fmt in _FORMATS.items():
    FORMATS.register(_suffix, _fmt)


def _known() -> str:
    return ", ".join(KNOWN_FORMATS)


def read_events(path, **kwargs) -> EventStream:
    """Read an event file of any known format (:data:`KNOWN_FORMATS`) as an :class:`EventStream`.

    ``kwargs`` go to the chosen reader (e.g. ``time_unit``, ``sensor_size``,
    ``columns`` for plain arrays, ``class_offset`` for ESD). A folder is read
    as an ESD condition folder (``events/left.mat``). Unknown suffix →
    ValueError listing the known formats; missing file → FileNotFoundError.
    """
    from gmnn.data import esd  # lazy: keep `import gmnn.data.io` light

    path = Path(path)
    if path.is_dir():
        return esd.load_sequence(path, **kwargs)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{path}: unknown event file type {path.suffix or '(no suffix)'!r}; known: {_known()}")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    return FORMATS.get(suffix).read(path, **kwargs)


def write_events(path, stream: EventStream, overwrite: bool = False, **kwargs) -> Path:
    """Write ``stream`` in the format its suffix names (the inverse of :func:`read_events`):
    ``.h5``/``.hdf5`` the project's HDF5, ``.csv``/``.txt`` a CSV table, ``.npy``/``.npz``
    NumPy, ``.mat`` an ESD file (``kwargs`` go to :func:`gmnn.data.esd.write_esd_mat`).
    Labels and instance ids are kept (the instance field only when the stream has
    instances); atomic, and an existing file is refused unless ``overwrite``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if not overwrite and path.exists():
        raise FileExistsError(f"{path}: exists; pass overwrite=True to replace it")
    fmt = FORMATS.get(suffix) if suffix in FORMATS else None
    if fmt is None or fmt.write is None:
        writable = ", ".join(n for n in KNOWN_FORMATS if FORMATS.get(n).write is not None)
        raise ValueError(f"{path}: cannot write event files of type {path.suffix or '(no suffix)'!r}; writable: {writable}")
    return fmt.write(path, stream, overwrite=overwrite, **kwargs)


def _is_mat73(path: Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(10) == b"MATLAB 7.3"


def _is_hdf5(path: Path) -> bool:
    from gmnn._optional import require

    return bool(require("h5py", "reading HDF5 event files").is_hdf5(str(path)))


def _first_bytes(path: Path) -> str:
    with open(path, "rb") as fh:
        head = fh.read(8)
    return f"it starts with {head!r}" if head else "it is empty"


__all__ = ["read_events", "write_events", "FORMATS", "KNOWN_FORMATS", "EventFormat"]
