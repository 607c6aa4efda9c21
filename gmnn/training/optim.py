"""Optimisers and learning-rate schedules, registered in
:data:`gmnn.training.registries.OPTIMIZERS` and ``SCHEDULERS`` and chosen by config nodes.

``optimizer: {name: sgd, lr: 0.001, momentum: 0.9, weight_decay: 1e-4}`` — ``name`` picks
the registered optimiser (torch's), every other key is passed to it; keys set to null are
dropped (so a config may list ``momentum: null`` for optimisers that have none). Unknown
keys raise, naming the optimiser's accepted ones.

``scheduler: {name: warmup_cosine, warmup: 0.05, min_lr_ratio: 0.01}`` or null. The
registered schedules (their defaults are their signatures'; ``interval``, where Lightning
steps them, may be overridden per config):

* ``warmup_cosine`` (per step): linear warm-up over ``warmup`` (a fraction of all
  steps when < 1, else a number of steps), then cosine decay to ``min_lr_ratio * lr``.
* ``cosine`` (per epoch): ``CosineAnnealingLR`` with ``T_max`` = max_epochs unless given.
* ``step`` / ``multistep`` (per epoch): ``StepLR`` / ``MultiStepLR`` with their kwargs.
* ``onecycle`` (per step): ``OneCycleLR`` with ``max_lr`` = lr and ``total_steps`` = all steps.
* ``constant``: no change (same as null).
"""

from __future__ import annotations

import math
from typing import Any, Dict, Iterable, Mapping, Optional, Sequence

import torch

from gmnn.registry import RegistryError
from gmnn.training.registries import OPTIMIZERS, SCHEDULERS

for _name, _cls in {"sgd": torch.optim.SGD, "adam": torch.optim.Adam, "adamw": torch.optim.AdamW,
                    "rmsprop": torch.optim.RMSprop}.items():
    OPTIMIZERS.register(_name, _cls)


def _node(registry, cfg, what: str):
    """(name, arguments) of a node, with an unknown name as a ValueError naming the key."""
    name, kwargs = registry.split_node(cfg, what)
    name = name.lower()
    try:
        registry.get(name)
    except RegistryError as exc:
        raise ValueError(f"{what}.name: {exc}") from None
    return name, kwargs


def check_optimizer_config(cfg: Mapping[str, Any]) -> None:
    """Raise ValueError if ``cfg`` names an unknown optimiser or option (cheap, no model)."""
    name, kwargs = _node(OPTIMIZERS, cfg, "optimizer")
    OPTIMIZERS.check_arguments(name, kwargs, "optimizer", skip=("params",))
    if "lr" not in kwargs or not float(kwargs["lr"]) > 0:
        raise ValueError(f"optimizer.lr: expected a positive learning rate, got {kwargs.get('lr')!r}")


def build_optimizer(params: Iterable, cfg: Mapping[str, Any]) -> torch.optim.Optimizer:
    check_optimizer_config(cfg)
    name, kwargs = _node(OPTIMIZERS, cfg, "optimizer")
    return OPTIMIZERS.get(name)(params, **kwargs)


def scheduler(name: str, interval: str):
    """Register a schedule ``fn(optimizer, total, **options) -> LR scheduler | None`` that
    Lightning steps per ``interval`` (``step`` or ``epoch``; ``total`` counts those)."""
    def register(fn):
        fn.interval = interval
        return SCHEDULERS.register(name, fn)
    return register


class WarmupCosine:
    """Multiplier of the base lr: linear warm-up, then cosine decay (a picklable callable
    for ``LambdaLR``; its parameters come back from the config on resume)."""

    def __init__(self, total_steps: int, warmup_steps: int, min_lr_ratio: float):
        self.total = max(1, int(total_steps))
        self.warmup = max(0, min(int(warmup_steps), self.total - 1))
        self.min_ratio = float(min_lr_ratio)

    def __call__(self, step: int) -> float:
        if step < self.warmup:
            return (step + 1) / (self.warmup + 1)
        progress = min(1.0, (step - self.warmup) / max(1, self.total - self.warmup))
        return self.min_ratio + (1.0 - self.min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


@scheduler("constant", "step")
def constant(optimizer, total):
    """No change of the learning rate (the same as ``scheduler: null``)."""
    return None


@scheduler("warmup_cosine", "step")
def warmup_cosine(optimizer, total, warmup: float = 0.05, min_lr_ratio: float = 0.01):
    """Linear warm-up over ``warmup`` (a fraction of all steps when < 1, else a number of
    steps), then cosine decay to ``min_lr_ratio * lr``."""
    warmup_steps = int(round(float(warmup) * total)) if float(warmup) < 1 else int(warmup)
    return torch.optim.lr_scheduler.LambdaLR(optimizer, WarmupCosine(total, warmup_steps, min_lr_ratio))


@scheduler("cosine", "epoch")
def cosine(optimizer, total, T_max: Optional[int] = None, eta_min: float = 0.0):
    """``CosineAnnealingLR`` with ``T_max`` = all epochs unless given."""
    return torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=int(T_max or total), eta_min=eta_min)


@scheduler("step", "epoch")
def step(optimizer, total, step_size: int, gamma: float = 0.1):
    return torch.optim.lr_scheduler.StepLR(optimizer, step_size=int(step_size), gamma=gamma)


@scheduler("multistep", "epoch")
def multistep(optimizer, total, milestones: Sequence[int], gamma: float = 0.1):
    return torch.optim.lr_scheduler.MultiStepLR(optimizer, milestones=list(milestones), gamma=gamma)


@scheduler("onecycle", "step")
def onecycle(optimizer, total, pct_start: float = 0.3, div_factor: float = 25.0, final_div_factor: float = 1e4,
             anneal_strategy: str = "cos"):
    """``OneCycleLR`` with ``max_lr`` = each group's lr and ``total_steps`` = all steps."""
    return torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=[g["lr"] for g in optimizer.param_groups],
                                               total_steps=total, pct_start=pct_start, div_factor=div_factor,
                                               final_div_factor=final_div_factor, anneal_strategy=anneal_strategy)


def check_scheduler_config(cfg: Optional[Mapping[str, Any]]) -> None:
    if cfg is None:
        return
    name, kwargs = _node(SCHEDULERS, cfg, "scheduler")
    interval = kwargs.pop("interval", "step")
    SCHEDULERS.check_arguments(name, kwargs, "scheduler", skip=("optimizer", "total"))
    if interval not in ("step", "epoch"):
        raise ValueError(f"scheduler.interval: expected 'step' or 'epoch', got {interval!r}")
    import inspect

    for p in list(inspect.signature(SCHEDULERS.get(name)).parameters.values())[2:]:
        if p.default is inspect.Parameter.empty and p.name not in kwargs:
            raise ValueError(f"scheduler.{p.name}: required by the {name!r} scheduler")


def build_scheduler(optimizer: torch.optim.Optimizer, cfg: Optional[Mapping[str, Any]], total_steps: int, max_epochs: int) -> Optional[Dict[str, Any]]:
    """A Lightning ``lr_scheduler`` dict (scheduler + interval) or None."""
    check_scheduler_config(cfg)
    if cfg is None:
        return None
    name, kwargs = _node(SCHEDULERS, cfg, "scheduler")
    fn = SCHEDULERS.get(name)
    interval = kwargs.pop("interval", getattr(fn, "interval", "step"))
    total = total_steps if interval == "step" else max_epochs
    if name != "constant" and (total is None or not math.isfinite(total) or total <= 0):
        raise ValueError(
            f"scheduler {name!r}: needs a finite number of {'steps' if interval == 'step' else 'epochs'} "
            f"(set trainer.max_epochs or trainer.max_steps), got {total!r}"
        )
    sched = fn(optimizer, int(total) if name != "constant" else total, **kwargs)
    return None if sched is None else {"scheduler": sched, "interval": interval, "frequency": 1}


__all__ = [
    "OPTIMIZERS",
    "SCHEDULERS",
    "build_optimizer",
    "build_scheduler",
    "check_optimizer_config",
    "check_scheduler_config",
    "scheduler",
    "WarmupCosine",
]
