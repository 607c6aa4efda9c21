"""Panoptic quality of a model on a split (docs/evaluation.md, "Panoptic quality").

Per batch: the model's labels and instance ids (its instance head's grouping, or the
connected components of its object events for a model without one) and, for a model
with a head, the *class-only* reference on the same labels: its predicted object events
grouped by pixel components, what the labels give without any learnt instances; the
head has to beat it. Scored with :class:`gmnn.panoptic.PanopticQuality`, class-agnostic
on the object-vs-background task and wherever object labels are matched (unknown
objects), class-aware otherwise.
"""

from __future__ import annotations

from typing import Any, Dict

import torch

from gmnn.instances import COMPONENT_RADIUS_PX, pixel_components
from gmnn.panoptic import PanopticQuality

KEYS = ("pq", "sq", "rq", "pq_th", "sq_th", "rq_th", "pq_st", "sq_st", "rq_st")


def model_outputs(model, batch) -> tuple:
    """(logits, raw instance output or None) of one forward pass."""
    fn = getattr(model, "forward_outputs", None)
    return fn(batch) if callable(fn) else (model(batch), None)


def component_ids(batch, pred: torch.Tensor) -> torch.Tensor:
    """Pixel components (radius :data:`COMPONENT_RADIUS_PX`) of the events predicted as objects."""
    obj = (pred > 0).cpu().numpy()
    pix = getattr(batch, "pix", None)
    if pix is None:
        return torch.from_numpy(obj.astype("int64"))
    b = batch.batch.cpu().numpy() if getattr(batch, "batch", None) is not None else obj * 0
    return torch.from_numpy(pixel_components(pix.cpu().numpy(), obj, b, COMPONENT_RADIUS_PX))


def instance_ids(model, batch, pred: torch.Tensor, raw) -> torch.Tensor:
    """The model's instance ids (``model.instances``), else :func:`component_ids`."""
    fn = getattr(model, "instances", None)
    return fn(batch, pred, raw).cpu() if callable(fn) else component_ids(batch, pred)


class SplitPanoptic:
    """PQ of a model's instances and, for a model with a head, of the class-only reference."""

    def __init__(self, num_classes: int, class_agnostic: bool, with_components: bool):
        self.class_agnostic = bool(class_agnostic or num_classes == 2)
        self.model = PanopticQuality(num_classes, class_agnostic=self.class_agnostic, sync_on_compute=False)
        self.components = (PanopticQuality(num_classes, class_agnostic=self.class_agnostic, sync_on_compute=False)
                           if with_components else None)

    def update(self, model, batch, pred: torch.Tensor, raw, b: torch.Tensor) -> torch.Tensor:
        """Score one batch; returns the model's instance ids (for the report's pictures)."""
        y, inst = batch.y.cpu(), batch.instance.cpu()
        ids = instance_ids(model, batch, pred, raw)
        self.model.update(pred, ids, y, inst, b)
        if self.components is not None:
            self.components.update(pred, component_ids(batch, pred), y, inst, b)
        return ids

    def summary(self) -> Dict[str, Any]:
        out = {"model": _summary(self.model.compute(), self.class_agnostic)}
        if self.components is not None:
            out["components"] = _summary(self.components.compute(), self.class_agnostic)
        return out


def _summary(r: Dict[str, Any], class_agnostic: bool) -> Dict[str, Any]:
    out = {k: float(r[k]) for k in KEYS}
    out.update({k: r[k].tolist() for k in ("tp", "fp", "fn")}, class_agnostic=class_agnostic)
    return out


__all__ = ["SplitPanoptic", "model_outputs", "instance_ids", "component_ids", "KEYS"]
