"""Warm start: initialise a model from another checkpoint's weights (``init_from``).

Unlike resuming (``ckpt_path``), only the model's tensors are taken, and only those whose
name and shape match, so a model trained on another task (the packaged object-vs-background
GMNN, ``init_from=pretrained``) initialises the same architecture with a different
number of classes: everything but the last layer of the head. The checkpoint is read
with the safe loader (:func:`gmnn.training.checkpoint.read_checkpoint`, weights only).
"""

from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import torch

from gmnn.pretrained import PRETRAINED_NAME, resolve_checkpoint
from gmnn.training.checkpoint import checkpoint_info, model_state, read_checkpoint


def _matching(model: torch.nn.Module, ckpt: dict, path) -> Tuple[Dict[str, torch.Tensor], List[str], List[str]]:
    """(the checkpoint's model tensors, the model's names they match by name and shape, the rest)."""
    stored = ckpt.get("state_dict")
    if not isinstance(stored, dict):
        raise ValueError(f"init_from: checkpoint {str(path)!r} has no 'state_dict' of model weights")
    stored = model_state(stored)
    loaded, skipped = [], []
    for name, tensor in model.state_dict().items():
        src = stored.get(name)
        (loaded if isinstance(src, torch.Tensor) and src.shape == tensor.shape else skipped).append(name)
    return stored, loaded, skipped


def _fits(loaded: List[str], skipped: List[str], min_share: float) -> bool:
    return len(loaded) >= min_share * max(len(loaded) + len(skipped), 1)


def _copy(model: torch.nn.Module, stored: Dict[str, torch.Tensor], loaded: List[str]) -> None:
    own = model.state_dict()
    with torch.no_grad():
        for name in loaded:
            own[name].copy_(stored[name].to(own[name].dtype))


def warm_start(model: torch.nn.Module, spec: str, min_share: float = 0.5) -> Dict[str, List[str]]:
    """Copy the tensors of checkpoint ``spec`` (a path or ``"pretrained"``) into ``model``
    where name and shape match; returns ``{"loaded": [...], "skipped": [...]}`` (skipped:
    the model's tensors that the checkpoint lacks or holds with another shape).

    Raises ValueError naming the checkpoint when it holds no model weights or fewer than
    ``min_share`` of the model's tensors match: that is another architecture, not a warm start.
    """
    path = resolve_checkpoint(spec)
    stored, loaded, skipped = _matching(model, read_checkpoint(path), path)
    if not _fits(loaded, skipped, min_share):
        raise ValueError(
            f"init_from: checkpoint {str(path)!r} matches only {len(loaded)} of the model's {len(loaded) + len(skipped)} "
            f"tensors (by name and shape); expected a checkpoint of the same architecture, e.g. of another class count")
    _copy(model, stored, loaded)
    return {"loaded": loaded, "skipped": skipped}


def warm_start_for(model: torch.nn.Module, spec: str, variant: str,
                   min_share: float = 0.5) -> Optional[Dict[str, List[str]]]:
    """:func:`warm_start`, except that the name ``"pretrained"`` stands for "the packaged
    model, if it fits": for another variant, or the same variant at another size (fewer than
    ``min_share`` of the tensors match), it returns None and the caller trains from scratch,
    so that a recipe can warm-start the default GMNN and still let ``model=pointmixer`` or a
    narrower GMNN train. A path is always taken strictly. The checkpoint is read once."""
    if str(spec) != PRETRAINED_NAME:
        return warm_start(model, spec, min_share)
    path = resolve_checkpoint(spec)
    ckpt = read_checkpoint(path)
    if checkpoint_info(ckpt, path).get("variant") != variant:
        return None
    stored, loaded, skipped = _matching(model, ckpt, path)
    if not _fits(loaded, skipped, min_share):
        return None
    _copy(model, stored, loaded)
    return {"loaded": loaded, "skipped": skipped}
