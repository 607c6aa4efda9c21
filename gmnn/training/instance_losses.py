"""Losses of the instance heads (gmnn.models.instance_heads), registered in
:data:`gmnn.training.registries.INSTANCE_LOSSES`.

Each is ``fn(raw, pos, instance, batch, head) -> scalar``: the head's raw output [N, d],
the normalised positions [N, 3], the true instance id per event (0 = none; ids unique per
graph, so an instance is the pair (graph, id)) and the graph index. Events without an
instance (background, void, crowd) take no part. The training module adds
``instance_loss.weight`` times it to the semantic loss; ``instance_loss.name`` null takes
the head's own (``head.loss``).
"""

from __future__ import annotations

from typing import Any, Mapping, Optional

import torch
from torch import Tensor

from gmnn.training.registries import INSTANCE_LOSSES


def instance_index(instance: Tensor, batch: Tensor) -> tuple:
    """(mask of the events with an instance, index 0..K-1 of their (graph, id) pair, graph of each pair)."""
    has = instance > 0
    key = batch[has].long() * (int(instance.max()) + 1) + instance[has].long()
    pairs, idx = torch.unique(key, return_inverse=True)
    return has, idx, pairs // (int(instance.max()) + 1)


def _means(x: Tensor, idx: Tensor, k: int) -> Tensor:
    sums = x.new_zeros(k, x.shape[1]).index_add_(0, idx, x)
    return sums / torch.bincount(idx, minlength=k).clamp(min=1).to(x)[:, None]


@INSTANCE_LOSSES.register("offset_l1")
def offset_l1(raw: Tensor, pos: Tensor, instance: Tensor, batch: Tensor, head: Any = None) -> Tensor:
    """Mean over the events with an instance of |offset - (centroid - position)|_1 in (x, y)."""
    has, idx, _ = instance_index(instance, batch)
    if not bool(has.any()):
        return raw.sum() * 0.0
    xy = pos[has, :2].to(raw.dtype)
    target = _means(xy, idx, int(idx.max()) + 1)[idx] - xy
    return (raw[has] - target).abs().sum(dim=1).mean()


@INSTANCE_LOSSES.register("discriminative")
def discriminative(raw: Tensor, pos: Tensor, instance: Tensor, batch: Tensor, head: Any = None,
                   delta_v: Optional[float] = None, delta_d: Optional[float] = None, gamma: float = 0.001) -> Tensor:
    """De Brabandere et al. (2017): pull each embedding to within ``delta_v`` of its instance's
    mean, push the means of two instances of one graph ``2 delta_d`` apart, ``gamma`` x the
    means' norms; margins default to the head's."""
    delta_v = float(delta_v if delta_v is not None else getattr(head, "delta_v", 0.5))
    delta_d = float(delta_d if delta_d is not None else getattr(head, "delta_d", 1.5))
    has, idx, graph = instance_index(instance, batch)
    if not bool(has.any()):
        return raw.sum() * 0.0
    e = raw[has].float()
    k = int(idx.max()) + 1
    mu = _means(e, idx, k)
    pull_e = (torch.linalg.vector_norm(e - mu[idx], dim=1) - delta_v).clamp(min=0) ** 2
    pull = _means(pull_e[:, None], idx, k).mean()  # mean per instance, then over instances
    same = (graph[:, None] == graph[None, :]) & ~torch.eye(k, dtype=torch.bool, device=e.device)
    push = e.new_zeros(())
    if bool(same.any()):
        d = torch.cdist(mu, mu)[same]
        push = ((2 * delta_d - d).clamp(min=0) ** 2).mean()
    return pull + push + gamma * torch.linalg.vector_norm(mu, dim=1).mean()


class InstanceLoss(torch.nn.Module):
    """``weight`` x the head's loss (``name``: an INSTANCE_LOSSES entry; null: ``head.loss``)."""

    def __init__(self, head, weight: float = 1.0, name: Optional[str] = None, **options: Any):
        super().__init__()
        if not float(weight) >= 0:
            raise ValueError(f"instance_loss.weight: expected >= 0, got {weight!r}")
        self.weight, self.name = float(weight), name or head.loss
        self.fn = INSTANCE_LOSSES.get(self.name)
        self.options = {k: v for k, v in options.items() if v is not None}
        INSTANCE_LOSSES.check_arguments(self.name, self.options, "instance_loss",
                                        skip=("raw", "pos", "instance", "batch", "head"))
        self.head = [head]  # not a child module: the model owns it

    def forward(self, raw: Tensor, data) -> Tensor:
        instance = getattr(data, "instance", None)
        if instance is None:
            raise ValueError("instance_loss: the batch has no 'instance' ids (data.instance) to train the instance head on")
        batch = data.batch if getattr(data, "batch", None) is not None else torch.zeros_like(instance)
        return self.weight * self.fn(raw, data.pos, instance, batch, self.head[0], **self.options)


def check_instance_loss_node(node: Any, where: str = "model.instance_loss",
                             model_cfg: Optional[Mapping[str, Any]] = None) -> None:
    """ConfigError for an instance loss node with an unknown name or key (``name`` null: the
    loss of the model's instance head, ``model_cfg['instance_head']``)."""
    from gmnn.models.nodes import check_keys, nearest
    from gmnn.models.registries import INSTANCE_HEADS
    from gmnn.config.errors import ConfigError

    if not isinstance(node, Mapping):
        raise ConfigError(f"{where}: expected {{weight: 1.0, name: null | <one of {', '.join(INSTANCE_LOSSES.names())}>, "
                          f"...}}, got {node!r}")
    weight = node.get("weight", 1.0)
    if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not weight >= 0:
        raise ConfigError(f"{where}.weight: expected a number >= 0, got {weight!r}")
    name = node.get("name")
    head = (model_cfg or {}).get("instance_head")
    if name is None and isinstance(head, Mapping) and head.get("name") in INSTANCE_HEADS:
        name = INSTANCE_HEADS.get(head["name"]).loss
    if name is None:  # no head: the node is not used
        return
    if name not in INSTANCE_LOSSES:
        raise ConfigError(f"{where}.name: unknown instance_loss {name!r}{nearest(str(name), INSTANCE_LOSSES.names())}; "
                          f"registered: {', '.join(INSTANCE_LOSSES.names())}")
    options = [k for k, v in node.items() if k not in ("weight", "name") and v is not None]
    check_keys(INSTANCE_LOSSES.get(name), options, where, ("raw", "pos", "instance", "batch", "head"),
               f"instance_loss {name!r}")


def build_instance_loss(model, cfg: Optional[Mapping[str, Any]]) -> Optional[InstanceLoss]:
    """The instance loss of ``model``'s instance head (None without a head)."""
    head = getattr(model, "instance_head", None)
    if head is None:
        return None
    return InstanceLoss(head, **dict(cfg or {}))


def _register_check() -> None:
    from gmnn.models.nodes import EXTERNAL_NODES

    EXTERNAL_NODES["instance_loss"] = check_instance_loss_node


_register_check()

__all__ = ["offset_l1", "discriminative", "InstanceLoss", "build_instance_loss", "check_instance_loss_node", "instance_index", "INSTANCE_LOSSES"]
