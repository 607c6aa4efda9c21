"""Per-event losses with an ignore label, registered in
:data:`gmnn.training.registries.LOSSES` and chosen by a config node.

``loss: {name: cross_entropy, class_weights: null, label_smoothing: 0.0}`` or
``loss: {name: focal, gamma: 2.0, class_weights: null}``. ``class_weights`` is null,
a list of ``num_classes`` non-negative numbers, or ``"inverse_frequency"`` (weights
``1 / sqrt(frequency)`` over the training split, or its first batch, then frozen; see
:class:`SegmentationLoss`).
"""

from __future__ import annotations

from typing import Any, Mapping, Optional, Sequence, Union

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from gmnn.registry import RegistryError
from gmnn.training.registries import LOSSES

IGNORE_INDEX = -1


@LOSSES.register("focal")
def focal_loss(logits: Tensor, target: Tensor, gamma: float = 2.0, weight: Optional[Tensor] = None, ignore_index: int = IGNORE_INDEX) -> Tensor:
    """Mean focal loss ``-w_t (1 - p_t)^gamma log p_t`` over events whose target is not
    ``ignore_index`` (weighted mean when ``weight`` is given, like cross-entropy)."""
    valid = target != ignore_index
    if not bool(valid.any()):
        return logits.sum() * 0.0  # keeps the graph; no labelled event, no gradient
    logits, target = logits[valid], target[valid]
    logp = F.log_softmax(logits.float(), dim=1).gather(1, target[:, None]).squeeze(1)
    loss = -((1.0 - logp.exp()).clamp(min=0) ** gamma) * logp
    if weight is None:
        return loss.mean()
    w = weight.to(loss)[target]
    return (loss * w).sum() / w.sum().clamp(min=1e-12)


@LOSSES.register("cross_entropy")
def cross_entropy(logits: Tensor, target: Tensor, weight: Optional[Tensor] = None, ignore_index: int = IGNORE_INDEX,
                  label_smoothing: float = 0.0) -> Tensor:
    """Mean cross-entropy over the events whose target is not ``ignore_index`` (0 when none is)."""
    if not bool((target != ignore_index).any()):
        return logits.sum() * 0.0
    return F.cross_entropy(logits.float(), target, weight=weight, ignore_index=ignore_index,
                           label_smoothing=label_smoothing)


class SegmentationLoss(nn.Module):
    """Cross-entropy or focal loss over events, ignoring label ``ignore_index``.

    A batch without any labelled event gives a zero loss (plain cross-entropy with
    ``reduction='mean'`` would give NaN).
    """

    def __init__(
        self,
        num_classes: int,
        name: str = "cross_entropy",
        class_weights: Union[None, str, Sequence[float]] = None,
        ignore_index: int = IGNORE_INDEX,
        **options: Any,
    ):
        super().__init__()
        try:
            self.fn = LOSSES.get(name)
        except RegistryError as exc:
            raise ValueError(f"loss.name: {exc}") from None
        options = {k: v for k, v in options.items() if v is not None}  # null: the loss function's default
        LOSSES.check_arguments(name, options, "loss", skip=("logits", "target", "weight", "ignore_index"))
        if not 0.0 <= float(options.get("label_smoothing", 0.0)) < 1.0:
            raise ValueError(f"loss.label_smoothing: expected a value in [0, 1), got {options['label_smoothing']!r}")
        if float(options.get("gamma", 0.0)) < 0:
            raise ValueError(f"loss.gamma: expected >= 0, got {options['gamma']!r}")
        self.name = name
        self.options = options
        self.num_classes = int(num_classes)
        self.ignore_index = int(ignore_index)
        self.auto_weights = class_weights == "inverse_frequency"
        if isinstance(class_weights, str) and not self.auto_weights:
            raise ValueError(f"loss.class_weights: expected null, a list of {num_classes} numbers or 'inverse_frequency', got {class_weights!r}")
        if class_weights is None or self.auto_weights:
            w = torch.ones(self.num_classes)
        else:
            w = torch.as_tensor(list(class_weights), dtype=torch.float32)
            if w.ndim != 1 or w.numel() != self.num_classes or bool((w < 0).any()) or float(w.sum()) <= 0:
                raise ValueError(
                    f"loss.class_weights: expected {self.num_classes} non-negative numbers (one per class), got {list(class_weights)!r}"
                )
        self.use_weights = class_weights is not None
        # a buffer, so the weights (also the estimated ones) live in the checkpoint
        self.register_buffer("weight", w)
        self.register_buffer("weights_frozen", torch.tensor(not self.auto_weights))

    @torch.no_grad()
    def _estimate_weights(self, target: Tensor) -> None:
        t = target[target != self.ignore_index]
        if t.numel() == 0:
            return
        self.set_weights_from_counts(torch.bincount(t, minlength=self.num_classes))

    @torch.no_grad()
    def set_weights_from_counts(self, counts) -> None:
        """``inverse_frequency`` weights (1 / sqrt(frequency), mean 1 over the present classes)
        from per-class label counts, e.g. the training split's histogram; then frozen."""
        counts = torch.as_tensor(counts, dtype=torch.float64).flatten()
        if counts.numel() > self.num_classes or bool((counts < 0).any()) or float(counts.sum()) <= 0:
            raise ValueError(f"class counts: expected at most {self.num_classes} non-negative counts with a "
                             f"positive sum, got {counts.tolist()!r}")
        counts = torch.cat([counts, counts.new_zeros(self.num_classes - counts.numel())])
        freq = (counts / counts.sum()).to(self.weight)
        w = torch.where(freq > 0, freq.clamp(min=1e-6).rsqrt(), torch.zeros_like(freq))
        w = w / w[freq > 0].mean()
        # absent classes get the largest weight seen: if they turn up later they matter
        w[freq == 0] = w.max()
        self.weight.copy_(w)
        self.weights_frozen.fill_(True)

    def weights_from_data(self, datamodule) -> bool:
        """Sets the ``inverse_frequency`` weights from the whole training split
        (``datamodule.class_histogram('train')``) when they are still to be estimated (not
        already frozen, e.g. by a resumed checkpoint); returns whether it did. Without such a
        data module the first training batch estimates them, as before."""
        if not self.auto_weights or bool(self.weights_frozen) or not hasattr(datamodule, "class_histogram"):
            return False
        self.set_weights_from_counts(datamodule.class_histogram("train"))
        return True

    def forward(self, logits: Tensor, target: Tensor) -> Tensor:
        if logits.ndim != 2 or logits.shape[1] != self.num_classes:
            raise ValueError(f"logits: expected shape [N, {self.num_classes}], got {tuple(logits.shape)}")
        if target.shape[0] != logits.shape[0]:
            raise ValueError(f"target: expected {logits.shape[0]} labels, got {target.shape[0]}")
        target = target.long()
        if self.auto_weights and not bool(self.weights_frozen) and self.training:
            self._estimate_weights(target)
        weight = self.weight if self.use_weights else None
        return self.fn(logits, target, weight=weight, ignore_index=self.ignore_index, **self.options)


OWN_KEYS = ("name", "class_weights", "ignore_index")  # SegmentationLoss's; the rest are the function's


def check_loss_node(node: Any, where: str = "model.loss", model_cfg: Optional[Mapping[str, Any]] = None) -> None:
    """ConfigError for a loss node whose name is not registered or whose keys the loss does
    not take (``where``: its full key path); values are checked when it is built."""
    from gmnn.models.nodes import check_keys, nearest
    from gmnn.config.errors import ConfigError

    if not isinstance(node, Mapping):
        raise ConfigError(f"{where}: expected a loss node {{name: <one of {', '.join(LOSSES.names())}>, ...}}, got {node!r}")
    name = node.get("name") or "cross_entropy"
    if name not in LOSSES:
        raise ConfigError(f"{where}.name: unknown loss {name!r}{nearest(str(name), LOSSES.names())}; registered loss "
                          f"names: {', '.join(LOSSES.names())}")
    options = [k for k, v in node.items() if k not in OWN_KEYS and v is not None]
    check_keys(LOSSES.get(name), options, where, ("logits", "target", "weight", "ignore_index"), f"loss {name!r}")


def build_loss(cfg: Optional[Mapping[str, Any]], num_classes: int) -> SegmentationLoss:
    """A :class:`SegmentationLoss` from the node ``{name, **options}`` (None or no name: cross-entropy)."""
    name, options = LOSSES.split_node({"name": "cross_entropy", **(cfg or {})}, "loss")  # no name: cross-entropy
    return SegmentationLoss(num_classes, name=name, **options)


def _register_check() -> None:
    from gmnn.models.nodes import EXTERNAL_NODES

    EXTERNAL_NODES["loss"] = check_loss_node  # a model config is checked whole (gmnn.models.check_model_config)


_register_check()

__all__ = ["SegmentationLoss", "build_loss", "check_loss_node", "focal_loss", "LOSSES", "IGNORE_INDEX"]
