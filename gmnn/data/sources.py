"""Where a data module's recordings come from: the registered data sources
(``data.source``), one :class:`DataSource` each, in :data:`SOURCES`.

Both built-in sources hold the ESD layout (``<root>/ESD-1|ESD-2/<condition>/events/left.mat``)
on a DAVIS346; they differ in who writes the root and in the names of their classes:

* ``esd``: the root is the user's download and must exist (checked before anything is
  built); ESD does not name its objects (known 1-10, unknown 11-15);
* ``synthetic``: the generator writes the root on first use
  (:func:`gmnn.data.synthetic.ensure_dataset`); its classes are the generator's object types.

A plugin registers another: ``SOURCES.register("mine", DataSource("mine", ...))``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Optional, Tuple

from gmnn.data.events import DAVIS346
from gmnn.registry import Registry, RegistryError

SOURCES = Registry("data source")


def _esd_names() -> Dict[int, str]:
    return {i: (f"known object {i}" if i <= 10 else f"unknown object {i - 10}") for i in range(1, 16)}


def _synthetic_names() -> Dict[int, str]:
    from gmnn.data.synthetic import object_type_names

    return object_type_names()


def _generate(root: Path, spec: Any, progress: bool, workers: int) -> Path:
    from gmnn.data import synthetic

    return Path(synthetic.ensure_dataset(root, spec, progress=progress, num_workers=workers))


@dataclass(frozen=True)
class DataSource:
    """A data source: ``reads_root`` (the root must exist; else the source writes it),
    ``default_root`` (the folder under ``$GMNN_DATA`` used when ``root`` is null, or None:
    a root is required), ``generate(root, spec, progress, workers)`` (makes the data and
    returns its root; None: the root is read as it is), ``object_names()`` (class id ->
    name) and the sensor it was recorded with."""

    name: str
    reads_root: bool
    object_names: Callable[[], Dict[int, str]]
    default_root: Optional[str] = None
    generate: Optional[Callable[[Path, Any, bool, int], Path]] = None
    sensor_size: Tuple[int, int] = DAVIS346

    def root_or_default(self, root: Optional[str]) -> Optional[Path]:
        if root:
            return Path(root).expanduser()
        if self.default_root is None:
            return None
        return Path(os.environ.get("GMNN_DATA", "data")) / self.default_root


SOURCES.register("esd", DataSource("esd", reads_root=True, object_names=_esd_names))
SOURCES.register("synthetic", DataSource("synthetic", reads_root=False, object_names=_synthetic_names,
                                         default_root="synthetic", generate=_generate))


def source_of(name: Any) -> DataSource:
    """The registered source ``name``; an unknown one raises ValueError naming ``data.source``
    and the registered names."""
    try:
        return SOURCES.get(str(name))
    except RegistryError as exc:
        raise ValueError(f"data.source: {exc}") from None


__all__ = ["SOURCES", "DataSource", "source_of"]
