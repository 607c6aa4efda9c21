"""The folders a data config names (``root``, ``cache_dir``), made absolute.

A relative folder in a data config means the folder the command runs in. A checkpoint
keeps its training's data config, and a later command (``evaluate.py ckpt=...`` without
``data=``) rebuilds the data from it: a relative root read there named another folder
wherever that command ran, so a checkpoint evaluated from elsewhere generated a second
synthetic dataset (or found no ESD) in that folder. So training stores these folders made
absolute against the folder it ran in (:func:`absolute_paths`), and a checkpoint written
before that is read against the folder its run recorded (docs/training.md, "Data folders in
a checkpoint").
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence

PATH_KEYS = ("root", "cache_dir")  # the data config's folders; null keeps its default ($GMNN_DATA, $GMNN_CACHE)


def relative_paths(data_cfg: Mapping[str, Any], keys: Sequence[str] = PATH_KEYS) -> Dict[str, str]:
    """The folders of ``data_cfg`` among ``keys`` that are set and relative (``~`` expanded first)."""
    out = {}
    for k in keys:
        v = data_cfg.get(k)
        if isinstance(v, (str, Path)) and str(v) and not Path(v).expanduser().is_absolute():
            out[k] = str(v)
    return out


def absolute_paths(data_cfg: Mapping[str, Any], base, keys: Sequence[str] = PATH_KEYS) -> Dict[str, Any]:
    """A copy of ``data_cfg`` whose relative folders among ``keys`` are made absolute against
    ``base``; absolute, null and absent ones are kept as they are."""
    base = Path(base).expanduser().absolute()
    return {**data_cfg, **{k: str(base / v) for k, v in relative_paths(data_cfg, keys).items()}}


def portable_paths(data_cfg: Any, base: Optional[Path] = None, keys: Sequence[str] = PATH_KEYS) -> Any:
    """The inverse for a model that travels (the packaged export): a copy of ``data_cfg`` whose
    absolute folders among ``keys`` under ``base`` (default: the current folder) are made
    relative to it again, read against the folder a later command runs in."""
    if not isinstance(data_cfg, dict):
        return data_cfg
    base = Path(base or Path.cwd()).absolute()
    out = dict(data_cfg)
    for k in keys:
        v = out.get(k)
        if isinstance(v, str) and Path(v).is_absolute() and Path(v).is_relative_to(base):
            out[k] = os.path.relpath(v, base)
    return out


__all__ = ["PATH_KEYS", "relative_paths", "absolute_paths", "portable_paths"]
