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
from gmnn.data.paths import portable_paths
from gmnn.pretrained import pretrained_path
from gmnn.training.checkpoint import checkpoint_info, load_model, read_checkpoint

log = logging.getLogger(__name__)

MAX_BYTES = 8_000_000  # the packaged file stays small enough for git without LFS
KEPT_KEYS = ("epoch", "global_step", "pytorch-lightning_version", "hyper_parameters")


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


__all__ = ["export_checkpoint", "MAX_BYTES"]
