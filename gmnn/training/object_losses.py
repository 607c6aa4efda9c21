"""Object-level losses for the classes (issue 28), registered in
:data:`gmnn.training.registries.OBJECT_LOSSES` and chosen by the top-level ``object_loss:``
node of conf/train.yaml.

The per-event cross-entropy weighs an object by its events and asks every event for the
class on its own. These losses add one term per ground-truth object instead: the object's
events are pooled and the pool is classified, so every object counts once and its events
are pushed towards one answer together. Each is ``fn(logits, target, instance, batch,
**args) -> scalar``; an object is a pair (graph, instance id > 0) whose class is the most
frequent label >= 1 among its events (background, void and crowd events take no part).
The training module adds ``object_loss.weight`` times it to the semantic loss; weight 0
(the default) builds nothing.

:func:`object_head_loss` trains a model's object head (``model.object_head``,
gmnn.models.object_heads) on the same ground-truth objects: its cross-entropy per object,
times the head's ``weight``.
"""

from __future__ import annotations

from typing import Any, Mapping, Optional

import torch
import torch.nn.functional as F
from torch import Tensor

from gmnn.models.object_heads import group_index
from gmnn.training.registries import OBJECT_LOSSES


def group_classes(ids: Tensor, target: Tensor, batch: Tensor, mask: Tensor) -> tuple:
    """(event mask, group index 0..K-1 per masked event, the K groups' majority label among
    their masked events) of the groups (graph, id > 0) of the events on ``mask``."""
    has, idx, k = group_index(ids, batch, mask)
    votes = torch.zeros(k, int(target.max()) + 1 if target.numel() else 1, device=target.device)
    votes.index_put_((idx, target[has].long()), torch.ones_like(idx, dtype=votes.dtype), accumulate=True)
    return has, idx, votes.argmax(dim=1)


def object_index(target: Tensor, instance: Tensor, batch: Tensor) -> tuple:
    """(mask of the events that belong to an object, index 0..K-1 of their object, the class of
    each of the K objects: the most frequent label >= 1 among its events)."""
    return group_classes(instance, target, batch, target > 0)


@OBJECT_LOSSES.register("mean_logits")
def mean_logits(logits: Tensor, target: Tensor, instance: Tensor, batch: Tensor, label_smoothing: float = 0.0) -> Tensor:
    """Cross-entropy of each object's mean logit vector against its class, averaged over the
    objects. The head's last layer is linear, so this is its hidden features pooled per object
    and classified by that same layer: the pool is what per-event inference sees on average."""
    has, idx, cls = object_index(target, instance, batch)
    if not bool(has.any()):
        return logits.sum() * 0.0
    k = cls.numel()
    z = logits[has].float()
    pooled = z.new_zeros(k, z.shape[1]).index_add_(0, idx, z)
    pooled = pooled / torch.bincount(idx, minlength=k).clamp(min=1).to(z)[:, None]
    return F.cross_entropy(pooled, cls, label_smoothing=float(label_smoothing))


def _kept(head, pos: Tensor, has: Tensor, idx: Tensor, cls: Tensor) -> tuple:
    """(logits, classes) of the groups of at least ``head.min_events`` events whose class is an object."""
    keep = (torch.bincount(idx, minlength=cls.numel()) >= head.min_events) & (cls > 0)
    if not bool(keep.any()):
        return None, None
    new = torch.cumsum(keep.long(), 0) - 1  # the kept groups renumbered 0..K'-1
    sel = keep[idx]  # per event of the groups: its group is kept
    kept = torch.zeros_like(has)
    kept[has] = sel
    return head.classify(pos, kept, new[idx[sel]], int(keep.sum())), cls[keep]


def object_head_loss(head, data, predicted: Optional[Tensor] = None) -> Tensor:
    """The object head's cross-entropy, times ``head.weight``, over the batch's ground-truth
    objects (their class: :func:`object_index`) and, given ``predicted`` (instance ids [N] of the
    model's own grouping of its predictions, what the head classifies at inference), over those
    groups too, each labelled with the majority label of its events (void left out; groups
    mostly of background take no part). Groups under ``head.min_events`` events take no part;
    0 (still a tensor of the head's graph) when none is left."""
    instance = getattr(data, "instance", None)
    if instance is None:
        raise ValueError("model.object_head: the batch has no 'instance' ids (data.instance) to train it on; "
                         "the data must carry ground-truth instances")
    batch = data.batch if getattr(data, "batch", None) is not None else torch.zeros_like(instance)
    sets = [_kept(head, data.pos, *object_index(data.y, instance, batch))]
    if predicted is not None:
        sets.append(_kept(head, data.pos, *group_classes(predicted, data.y, batch, data.y >= 0)))
    sets = [s for s in sets if s[0] is not None]
    if not sets:
        return sum(p.sum() for p in head.parameters()) * 0.0
    logits, cls = torch.cat([s[0] for s in sets]).float(), torch.cat([s[1] for s in sets])
    return head.weight * F.cross_entropy(logits, cls - 1)


class ObjectLoss(torch.nn.Module):
    """``weight`` x the OBJECT_LOSSES entry ``name`` over a batch's objects."""

    def __init__(self, weight: float = 0.0, name: str = "mean_logits", **options: Any):
        super().__init__()
        if not float(weight) >= 0:
            raise ValueError(f"object_loss.weight: expected >= 0, got {weight!r}")
        self.weight, self.name = float(weight), str(name)
        self.fn = OBJECT_LOSSES.get(self.name)
        self.options = {k: v for k, v in options.items() if v is not None}
        OBJECT_LOSSES.check_arguments(self.name, self.options, "object_loss",
                                      skip=("logits", "target", "instance", "batch"))

    def forward(self, logits: Tensor, data) -> Tensor:
        instance = getattr(data, "instance", None)
        if instance is None:
            raise ValueError("object_loss: the batch has no 'instance' ids (data.instance) to pool the objects by")
        batch = data.batch if getattr(data, "batch", None) is not None else torch.zeros_like(instance)
        return self.weight * self.fn(logits, data.y, instance, batch, **self.options)


def build_object_loss(cfg: Optional[Mapping[str, Any]]) -> Optional[ObjectLoss]:
    """The object loss of the ``object_loss`` node; None when it is absent or its weight is 0."""
    cfg = dict(cfg or {})
    if float(cfg.get("weight") or 0.0) == 0.0:  # a negative weight reaches ObjectLoss, which refuses it
        return None
    if cfg.get("name") is None:
        cfg.pop("name", None)
    return ObjectLoss(**cfg)


__all__ = ["mean_logits", "object_head_loss", "group_classes", "ObjectLoss", "build_object_loss", "object_index", "OBJECT_LOSSES"]
