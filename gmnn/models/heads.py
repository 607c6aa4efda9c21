"""Per-event classification head (kept apart from the backbone and from the loss)."""

from __future__ import annotations

from typing import Optional

import torch
from torch import nn

from gmnn.models.layers import LinearUnit, check_channels
from gmnn.models.registries import HEADS


@HEADS.register("linear")
class SegmentationHead(nn.Module):
    """Linear-norm-ReLU, dropout, Linear: one logit vector per event (the head ``linear``;
    ``in_channels``, ``num_classes`` and ``norm`` come from the segmentor)."""

    def __init__(self, in_channels: int, num_classes: int, hidden: Optional[int] = None, dropout: float = 0.0,
                 norm: str = "batch"):
        super().__init__()
        check_channels("num_classes", num_classes, 1)
        hidden = in_channels if hidden is None else check_channels("hidden", hidden)
        if not 0.0 <= float(dropout) < 1.0:
            raise ValueError(f"dropout: expected a probability in [0, 1), got {dropout!r}")
        self.body = LinearUnit(in_channels, hidden, norm)
        self.drop = nn.Dropout(float(dropout))
        self.out = nn.Linear(hidden, num_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.drop(self.body(x)))
