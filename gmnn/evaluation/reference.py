"""The chance reference of the report: the same splits and metrics, scored for a predictor
that labels every event background (the majority class of event-camera windows).

A model's mIoU, Acc and OA only mean something beside what no learning at all would get on
the same events: all-background scores OA = the background share, mIoU = that share over
the number of classes present, and Acc = 0. Rows of this predictor are marked in the
report; tables and plots where it says nothing (size, timing, boundary, per class) leave it
out.
"""

from __future__ import annotations

from torch import Tensor, nn

REFERENCE_NAME = "all background (reference)"
REFERENCE_VARIANT = "reference"


class ConstantPredictor(nn.Module):
    """Logits that pick ``label`` for every event of a batch (no parameters)."""

    def __init__(self, num_classes: int, label: int = 0):
        super().__init__()
        if not 0 <= int(label) < int(num_classes):
            raise ValueError(f"label: expected a class in [0, {num_classes}), got {label}")
        self.num_classes, self.label = int(num_classes), int(label)

    def forward(self, batch) -> Tensor:
        logits = batch.pos.new_zeros(batch.pos.shape[0], self.num_classes)
        logits[:, self.label] = 1.0
        return logits


__all__ = ["ConstantPredictor", "REFERENCE_NAME", "REFERENCE_VARIANT"]
