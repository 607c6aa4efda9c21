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

from pathlib import Path
from typing import Any, Dict, Mapping, Sequence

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


__all__ = ["PATH_KEYS", "relative_paths", "absolute_paths"]
