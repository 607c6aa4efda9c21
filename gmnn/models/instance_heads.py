"""Class-agnostic instance heads on the shared backbone, registered in ``INSTANCE_HEADS``.

A model config chooses one with ``instance_head: {name: offsets, ...its arguments}``
(null: none, the models before issue 29). A head maps the backbone's per-event features
to a raw output [N, out_channels]; :meth:`InstanceHead.points` turns that output into the
points that :func:`gmnn.instances.group_points` clusters, and ``loss`` names its loss in
:data:`gmnn.training.registries.INSTANCE_LOSSES`. Heads never see classes: the grouping
runs on whatever events the segmentation head calls objects, so unknown objects are
separated like known ones.

* ``offsets``: the (x, y) offset from each event to its instance's centroid in the
  normalised positions (Panoptic-DeepLab's centre regression, without the heatmap);
  grouping clusters the shifted positions ``pos[:, :2] + offset``.
* ``embedding``: a ``dim``-dimensional embedding per event, trained with the
  discriminative loss (De Brabandere et al., 2017); grouping clusters the embeddings.
"""

from __future__ import annotations

import torch
from torch import nn

from gmnn.models import nodes
from gmnn.models.layers import LinearUnit, check_channels
from gmnn.models.registries import INSTANCE_HEADS


class InstanceHead(nn.Module):
    """Linear-norm-ReLU, Linear to ``out_channels``; ``radius`` and ``min_size`` of the grouping."""

    loss = ""  # the INSTANCE_LOSSES entry that trains it

    def __init__(self, in_channels: int, out_channels: int, hidden=None, norm: str = "batch", radius: float = 0.02,
                 min_size: int = 10):
        super().__init__()
        hidden = in_channels if hidden is None else check_channels("instance_head.hidden", hidden)
        if not float(radius) > 0:
            raise ValueError(f"instance_head.radius: expected > 0, got {radius!r}")
        if isinstance(min_size, bool) or int(min_size) != min_size or min_size < 1:
            raise ValueError(f"instance_head.min_size: expected an integer >= 1, got {min_size!r}")
        self.radius, self.min_size = float(radius), int(min_size)
        self.body = LinearUnit(in_channels, hidden, norm)
        self.out = nn.Linear(hidden, out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.body(x))

    def points(self, out: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """The points [N, d] that the grouping clusters."""
        raise NotImplementedError

    def group(self, out: torch.Tensor, pos: torch.Tensor, batch: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        """Instance id per event (long [N], unique within a graph; 0 off ``obj``, the events
        predicted to be objects)."""
        from gmnn.instances import group_points

        ids = torch.zeros(obj.shape[0], dtype=torch.long)
        sel = obj.cpu()
        if bool(sel.any()):
            pts = self.points(out.detach(), pos.detach())[obj].float().cpu().numpy()
            ids[sel] = torch.from_numpy(group_points(pts, batch[obj].cpu().numpy(), self.radius, self.min_size))
        return ids.to(obj.device)


@INSTANCE_HEADS.register("offsets")
class OffsetHead(InstanceHead):
    """(dx, dy) to the instance centroid in normalised (x / W, y / H)."""

    loss = "offset_l1"

    # radius 0.0175 (~6 px in x) and min_size 60 scored best on the default task's val split over
    # 3 seeds' checkpoints (docs/models.md; version 1's data had picked 0.03 and 30)
    def __init__(self, in_channels: int, hidden=None, norm: str = "batch", radius: float = 0.0175, min_size: int = 60):
        super().__init__(in_channels, 2, hidden, norm, radius, min_size)

    def points(self, out: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        return pos[:, :2] + out


@INSTANCE_HEADS.register("embedding")
class EmbeddingHead(InstanceHead):
    """A ``dim``-dimensional embedding; ``delta_v`` / ``delta_d`` are the discriminative
    loss's pull and push margins (the grouping radius should lie between them)."""

    loss = "discriminative"

    def __init__(self, in_channels: int, dim: int = 4, hidden=None, norm: str = "batch", radius: float = 1.0,
                 min_size: int = 10, delta_v: float = 0.5, delta_d: float = 1.5):
        super().__init__(in_channels, check_channels("instance_head.dim", dim), hidden, norm, radius, min_size)
        if not 0 < float(delta_v) < float(delta_d):
            raise ValueError(f"instance_head: expected 0 < delta_v < delta_d, got {delta_v!r}, {delta_d!r}")
        self.delta_v, self.delta_d = float(delta_v), float(delta_d)

    def points(self, out: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        return out


def build_instance_head(cfg, in_channels: int, norm: str):
    """The head of a model's ``instance_head`` node ``{name, **arguments}``; None for null."""
    if cfg is None:
        return None
    return nodes.build(INSTANCE_HEADS, "instance_head", cfg, in_channels, context={"norm": norm})


__all__ = ["InstanceHead", "OffsetHead", "EmbeddingHead", "build_instance_head"]
