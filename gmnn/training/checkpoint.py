"""Read gmnn checkpoints safely and rebuild their models without the config files.

A checkpoint written by :class:`gmnn.training.module.SegmentationModule` holds only
tensors and primitive values, so it is read with ``torch.load(weights_only=True)``:
no code from the file runs. Its ``gmnn`` entry (or, failing that, Lightning's
``hyper_parameters``) carries the model config with ``_target_``, from which
:func:`load_model` builds the model again.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Dict, Optional, Tuple, Union

import torch

PathLike = Union[str, os.PathLike]


def read_checkpoint(path: PathLike, map_location: Any = "cpu") -> Dict[str, Any]:
    """``torch.load(path, weights_only=True)`` with clear errors for missing/corrupt files."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"checkpoint {str(p)!r} does not exist")
    if p.is_dir():
        raise IsADirectoryError(f"checkpoint {str(p)!r} is a directory, expected a .ckpt file")
    try:
        ckpt = torch.load(p, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types here (RuntimeError, UnpicklingError, IndexError, ...)
        raise ValueError(
            f"checkpoint {str(p)!r} is not a readable PyTorch checkpoint (corrupt, truncated, or it holds "
            f"objects that weights_only loading refuses): {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        ) from exc
    if not isinstance(ckpt, dict):
        raise ValueError(f"checkpoint {str(p)!r}: expected a dict, found a {type(ckpt).__name__}")
    return ckpt


def checkpoint_info(ckpt: Dict[str, Any], path: PathLike = "<checkpoint>") -> Dict[str, Any]:
    """What a gmnn checkpoint says about itself: variant, model config, classes, data config,
    epoch, step, number of parameters. Raises ValueError for a checkpoint of something else."""
    meta = ckpt.get("gmnn")
    hp = ckpt.get("hyper_parameters") or {}
    if meta is None and not isinstance(hp.get("model"), dict):
        raise ValueError(
            f"checkpoint {str(path)!r} is not a gmnn checkpoint (no 'gmnn' entry and no model config in "
            f"'hyper_parameters'); keys found: {sorted(ckpt)}"
        )
    meta = dict(meta or {})
    model_cfg = meta.get("model_config", hp.get("model"))
    if not isinstance(model_cfg, dict) or "_target_" not in model_cfg:
        raise ValueError(f"checkpoint {str(path)!r}: its model config has no '_target_' to rebuild the model from")
    if "state_dict" not in ckpt:
        raise ValueError(f"checkpoint {str(path)!r}: no 'state_dict' (weights) inside")
    from gmnn.training.module import variant_of

    return {
        "path": str(path),
        "variant": meta.get("variant", hp.get("variant") or variant_of(model_cfg)),
        "model_config": model_cfg,
        "num_classes": meta.get("num_classes", hp.get("num_classes")),
        "data_config": meta.get("data_config", hp.get("data")),
        "sensor_size": meta.get("sensor_size"),
        "num_parameters": meta.get("num_parameters"),
        "gmnn_version": meta.get("gmnn_version"),
        "epoch": ckpt.get("epoch"),
        "global_step": ckpt.get("global_step"),
        "plugins": hp.get("plugins") or [],
        "hyper_parameters": hp,
    }


def check_variant(info: Dict[str, Any], expected: Optional[str]) -> None:
    if expected is not None and info["variant"] != expected:
        raise ValueError(
            f"checkpoint {info['path']!r} holds a {info['variant']!r} model, but a {expected!r} model was asked for "
            f"(pick the matching model=... or another checkpoint)"
        )


def load_model(
    path: PathLike,
    expected_variant: Optional[str] = None,
    map_location: Any = "cpu",
    strict: bool = True,
) -> Tuple[torch.nn.Module, Dict[str, Any]]:
    """Rebuild the model stored in a checkpoint: ``(model in eval mode, info)``.

    ``expected_variant`` (e.g. ``"gmnn"``) makes a checkpoint of another variant an error.
    """
    from hydra.utils import instantiate

    from gmnn.registry import import_user_modules

    ckpt = read_checkpoint(path, map_location=map_location)
    info = checkpoint_info(ckpt, path)
    check_variant(info, expected_variant)
    import_user_modules(info["plugins"])
    try:
        model = instantiate(info["model_config"], _convert_="all")
    except Exception as exc:
        raise ValueError(f"checkpoint {str(path)!r}: could not rebuild its model from {info['model_config']!r}: {exc}") from exc
    state = {k[len("model.") :]: v for k, v in ckpt["state_dict"].items() if k.startswith("model.")}
    try:
        model.load_state_dict(state, strict=strict)
    except RuntimeError as exc:
        raise ValueError(f"checkpoint {str(path)!r}: its weights do not fit the {info['variant']!r} model it describes: {exc}") from exc
    model.eval()
    if info["num_parameters"] is None:
        info["num_parameters"] = int(sum(p.numel() for p in model.parameters()))
    return model, info


__all__ = ["read_checkpoint", "checkpoint_info", "check_variant", "load_model"]
