"""Object-level classification heads, registered in ``OBJECT_HEADS`` (issue 28).

The per-event head asks every event for the class on its own; a class, though, is a
property of the whole point set (a silhouette, a print fixed to the object). An object head
classifies a *set* of events at once: in training the ground-truth objects
(gmnn.training.object_losses.object_head_loss), at inference the groups of the instance
head (or the pixel components of a model without one). :meth:`SegmentationNet.forward`
then gives the group's class back to its events: in eval mode the logits of an event of a
group are the log-probabilities ``[log p0, log (1 - p0) + log q_c]``, with ``p0`` the
per-event head's background probability and ``q`` the object head's class distribution
over the object classes 1..C-1, so the per-event head decides object against background
and the object head which object. Events in no group keep the per-event head's logits.

* ``pointnet``: a shared per-point MLP over the event positions, max- and mean-pooled,
  then an MLP to the classes (PointNet, Qi et al. 2017, without its transform nets). The
  points are normalised per object: x, y (corrected for the sensor's aspect) minus their
  centroid over their RMS radius, t min-max scaled to [-0.5, 0.5], so neither where the
  object lies nor its distance to the camera enters. This is what
  benchmarks/object_classifier_probe.py measured (94 % of held-out objects on true masks).
"""

from __future__ import annotations

import math
from typing import Optional

import torch
from torch import nn

from gmnn.models import nodes
from gmnn.models.layers import check_channels, make_norm
from gmnn.models.registries import OBJECT_HEADS

# DAVIS346 (346 x 260), the sensor of ESD and of the synthetic data: pos holds x / W and y / H
DAVIS346_ASPECT = 346 / 260


def group_index(ids: torch.Tensor, batch: torch.Tensor, mask: Optional[torch.Tensor] = None) -> tuple:
    """(event mask of the groups, group index 0..K-1 per masked event, K) of instance ids
    ``ids`` that are unique within a graph (``batch``), ids <= 0 and events off ``mask`` in none."""
    has = ids > 0 if mask is None else (ids > 0) & mask
    span = int(ids.max()) + 1 if ids.numel() else 1
    _, idx = torch.unique(batch[has].long() * span + ids[has].long(), return_inverse=True)
    return has, idx, (int(idx.max()) + 1 if idx.numel() else 0)


def _layer(a: int, b: int) -> list:
    # the node batch norm: a training batch may hold a single group
    return [nn.Linear(a, b), make_norm("batch", b), nn.ReLU()]


@OBJECT_HEADS.register("pointnet")
class PointNetObjectHead(nn.Module):
    """A PointNet over each group's normalised positions to ``num_classes - 1`` object classes.

    Args (besides ``num_classes``, given by the segmentor):
        width, pooled, hidden: the per-point MLP's widths (``width``, ``width``, ``pooled``) and the
            classifier's hidden width after the max + mean pool.
        dropout: before the classifier's last layer.
        points: events sampled per object per training step (with replacement where fewer).
        max_points: events read per group at inference (evenly spaced over the group when more).
        min_events: ground-truth objects with fewer events take no part in the loss.
        augment: a random rotation about the centroid and a mirror per training object (the
            objects lie on a table seen from above: any in-plane angle and side is theirs).
        aspect: W / H of the sensor (``pos`` holds x / W, y / H); DAVIS346's by default.
        weight: the weight of its cross-entropy in the training loss.
        train_on_predicted: train also on the groups that the model makes of its own predictions
            (the instance head's, as at inference), each labelled with its events' majority class,
            besides the ground-truth objects (gmnn.training.object_losses.object_head_loss).
    """

    def __init__(self, num_classes: int, width: int = 64, pooled: int = 128, hidden: int = 128,
                 dropout: float = 0.2, points: int = 256, max_points: int = 1024, min_events: int = 20,
                 augment: bool = True, aspect: float = DAVIS346_ASPECT, weight: float = 1.0,
                 train_on_predicted: bool = True):
        super().__init__()
        check_channels("num_classes", num_classes, 2)
        for key, value in (("width", width), ("pooled", pooled), ("hidden", hidden), ("points", points),
                           ("max_points", max_points), ("min_events", min_events)):
            check_channels(key, value)
        if not 0.0 <= float(dropout) < 1.0:
            raise ValueError(f"dropout: expected a probability in [0, 1), got {dropout!r}")
        if not float(aspect) > 0:
            raise ValueError(f"aspect: expected W / H > 0, got {aspect!r}")
        if not float(weight) >= 0:
            raise ValueError(f"weight: expected >= 0, got {weight!r}")
        self.num_classes = int(num_classes)
        self.points, self.max_points, self.min_events = int(points), int(max_points), int(min_events)
        self.augment, self.aspect, self.weight = bool(augment), float(aspect), float(weight)
        self.train_on_predicted = bool(train_on_predicted)
        self.point = nn.Sequential(*_layer(3, width), *_layer(width, width), *_layer(width, pooled))
        self.classifier = nn.Sequential(*_layer(2 * pooled, hidden), nn.Dropout(float(dropout)),
                                        nn.Linear(hidden, self.num_classes - 1))

    # -- points of the groups -------------------------------------------------------
    def gather(self, pos: torch.Tensor, has: torch.Tensor, idx: torch.Tensor, k: int) -> tuple:
        """(points [K, n, 3], mask [K, n]) of the K groups (``has``, ``idx``: :func:`group_index`):
        in training ``points`` random events of each (with replacement where fewer), else up to
        ``max_points`` evenly spaced ones, padded; normalised by :meth:`normalise`."""
        ev = torch.nonzero(has).squeeze(1)
        order = torch.argsort(idx, stable=True)
        ev, gi = ev[order], idx[order]
        sizes = torch.bincount(gi, minlength=k)
        start = torch.cumsum(sizes, 0) - sizes
        if self.training:
            n = self.points
            pick = (torch.rand(k, n, device=pos.device) * sizes[:, None]).long()
            mask = torch.ones(k, n, dtype=torch.bool, device=pos.device)
        else:
            n = int(min(int(sizes.max()), self.max_points))
            step = (sizes.clamp(min=n).double() / n)[:, None]
            pick = (torch.arange(n, device=pos.device, dtype=torch.float64)[None] * step).long()
            mask = torch.arange(n, device=pos.device)[None] < sizes[:, None]
            pick = torch.where(mask, pick, torch.zeros_like(pick))
        rows = ev[(start[:, None] + pick).clamp(max=ev.numel() - 1)]
        pts = pos[rows].float()
        return self.normalise(pts, mask), mask

    def normalise(self, pts: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """[K, n, 3] per group: x, y in H units minus the centroid over the RMS radius, t to [-0.5, 0.5]."""
        m = mask[..., None].to(pts.dtype)
        count = m.sum(1).clamp(min=1)
        xy = pts[..., :2] * pts.new_tensor([self.aspect, 1.0])
        d = xy - (xy * m).sum(1, keepdim=True) / count[:, None]
        rms = ((d.pow(2).sum(-1, keepdim=True) * m).sum(1, keepdim=True) / count[:, None]).sqrt().clamp(min=1e-6)
        t = pts[..., 2:3]
        big = torch.finfo(t.dtype).max
        lo = torch.where(mask[..., None], t, t.new_full((), big)).amin(1, keepdim=True)
        hi = torch.where(mask[..., None], t, t.new_full((), -big)).amax(1, keepdim=True)
        t = (t - lo) / (hi - lo).clamp(min=1e-9) - 0.5
        out = torch.cat([d / rms, t], -1)
        if self.training and self.augment:
            out = self._rotate(out)
        return out * m

    @staticmethod
    def _rotate(pts: torch.Tensor) -> torch.Tensor:
        k = pts.shape[0]
        a = torch.rand(k, device=pts.device) * (2 * math.pi)
        flip = torch.where(torch.rand(k, device=pts.device) < 0.5, -1.0, 1.0).to(pts.dtype)
        x, y = pts[..., 0] * flip[:, None], pts[..., 1]
        cos, sin = a.cos()[:, None].to(pts.dtype), a.sin()[:, None].to(pts.dtype)
        return torch.stack([cos * x - sin * y, sin * x + cos * y, pts[..., 2]], -1)

    # -- classification ---------------------------------------------------------------
    def forward(self, pts: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """pts [K, n, 3], mask [K, n] -> logits [K, num_classes - 1] over the classes 1..C-1."""
        k, n, c = pts.shape
        h = self.point(pts.reshape(k * n, c)).reshape(k, n, -1)
        m = mask[..., None]
        mx = h.masked_fill(~m, float("-inf")).amax(1)
        mean = (h * m).sum(1) / m.sum(1).clamp(min=1)
        return self.classifier(torch.cat([mx, mean], 1))

    def classify(self, pos: torch.Tensor, has: torch.Tensor, idx: torch.Tensor, k: int) -> torch.Tensor:
        """Logits [K, num_classes - 1] of the K groups of events ``pos`` [N, 3]."""
        if k == 0:
            return pos.new_zeros(0, self.num_classes - 1)
        return self(*self.gather(pos, has, idx, k))

    def fuse(self, logits: torch.Tensor, pos: torch.Tensor, ids: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
        """The per-event ``logits`` [N, C] with each group's class given to its events (module docstring)."""
        has, idx, k = group_index(ids, batch)
        if k == 0:
            return logits
        q = torch.log_softmax(self.classify(pos, has, idx, k).float(), dim=1)
        logp = torch.log_softmax(logits.float(), dim=1)
        p0 = logp[has, :1]
        obj = torch.log1p(-p0.exp().clamp(max=1 - 1e-7)) + q[idx]
        out = logp.clone()
        out[has] = torch.cat([p0, obj], 1)
        return out.to(logits.dtype)


def build_object_head(cfg, num_classes: int):
    """The head of a model's ``object_head`` node ``{name, **arguments}``; None for null."""
    if cfg is None:
        return None
    return nodes.build(OBJECT_HEADS, "object_head", cfg, num_classes)


__all__ = ["PointNetObjectHead", "build_object_head", "group_index", "DAVIS346_ASPECT"]
