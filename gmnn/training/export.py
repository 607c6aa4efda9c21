"""Export a checkpoint for the package: keep the weights in fp16, write it atomically.
The command around it (train the default, then export) is ``python -m gmnn export``
(:mod:`gmnn.commands.export`).

The exported file is a gmnn checkpoint like any other (``state_dict``, ``gmnn``,
``hyper_parameters``, epoch, step), minus what only resuming needs (optimiser and
scheduler states, callbacks, loops, RNG states); every floating-point weight is
fp16. It is read back with :func:`gmnn.training.checkpoint.load_model` before the
command reports success.
"""

from __future__ import annotations

import io
import logging
from pathlib import Path
from typing import Any, Dict, Optional

import torch

from gmnn.atomic import write_bytes_atomic
from gmnn.pretrained import pretrained_path
from gmnn.training.checkpoint import checkpoint_info, load_model, read_checkpoint

log = logging.getLogger(__name__)

MAX_BYTES = 8_000_000  # the packaged file stays small enough for git without LFS
KEPT_KEYS = ("epoch", "global_step", "pytorch-lightning_version", "hyper_parameters")


def portable_paths(data_cfg: Any, base: Optional[Path] = None) -> Any:
    """A data config whose absolute folders (``root``, ``cache_dir``) under ``base`` (default:
    the current folder) are made relative to it again: training stores them absolute
    (:mod:`gmnn.data.paths`), but the packaged model travels, and a relative folder is read
    against the folder the command runs in (docs/training.md, "Data folders in a checkpoint")."""
    import os

    from gmnn.data.paths import PATH_KEYS

    if not isinstance(data_cfg, dict):
        return data_cfg
    base = (base or Path.cwd()).absolute()
    out = dict(data_cfg)
    for k in PATH_KEYS:
        v = out.get(k)
        if isinstance(v, str) and Path(v).is_absolute() and Path(v).is_relative_to(base):
            out[k] = os.path.relpath(v, base)
    return out


def export_checkpoint(src, dst=None, *, max_bytes: Optional[int] = MAX_BYTES, note: Optional[Dict[str, Any]] = None) -> Path:
    """Write ``src``'s model in fp16 to ``dst`` (default: the packaged path); returns ``dst``.

    ``note`` is stored under ``gmnn["export"]`` beside the source's name and the dtype.
    Raises ValueError when the result exceeds ``max_bytes`` (the file is then not written).
    """
    src = Path(src)
    dst = pretrained_path() if dst is None else Path(dst)
    ckpt = read_checkpoint(src)
    info = checkpoint_info(ckpt, src)
    state = {k: (v.half() if v.is_floating_point() else v).contiguous()
             for k, v in ckpt["state_dict"].items() if k.startswith("model.")}
    meta = dict(ckpt.get("gmnn") or {})
    meta.setdefault("variant", info["variant"])
    meta.setdefault("model_config", info["model_config"])
    meta.setdefault("num_classes", info["num_classes"])
    meta.setdefault("data_config", info["data_config"])
    meta["data_config"] = portable_paths(meta["data_config"])
    meta["export"] = {"source": src.name, "dtype": "float16", **dict(note or {})}
    out = {k: ckpt[k] for k in KEPT_KEYS if k in ckpt}
    if isinstance(out.get("hyper_parameters"), dict) and "data" in out["hyper_parameters"]:
        out["hyper_parameters"] = {**out["hyper_parameters"], "data": portable_paths(out["hyper_parameters"]["data"])}
    out.update(state_dict=state, gmnn=meta)
    buf = io.BytesIO()  # serialised once: measured against the limit, then written
    torch.save(out, buf)
    if max_bytes is not None and buf.tell() > max_bytes:
        raise ValueError(f"export: {src} gives {buf.tell()} bytes in fp16, more than the {max_bytes} allowed")
    write_bytes_atomic(dst, buf.getbuffer())
    load_model(dst)  # the safe loader must accept what was written
    return dst


__all__ = ["export_checkpoint", "portable_paths", "MAX_BYTES"]
