"""The one conversion of config values to plain Python: OmegaConf containers (resolved),
mappings, lists and tuples become dicts and lists of primitives.

Models keep their constructor arguments this way (``model.config``, what a checkpoint
stores), the training module its hyper-parameters (loadable with ``weights_only=True``),
the data module its option dicts.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

PRIMITIVES = (bool, int, float, str)


def to_plain(value: Any, what: str = "value", strict: bool = True) -> Any:
    """``value`` with OmegaConf containers resolved into dicts and lists, recursively.

    ``strict``: any object other than None, a bool, number or string raises a ValueError
    naming ``what`` (the config key); otherwise such objects are kept as they are."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(value, (DictConfig, ListConfig)):
            value = OmegaConf.to_container(value, resolve=True)
    except ImportError:  # pragma: no cover - omegaconf ships with hydra
        pass
    if isinstance(value, Mapping):
        return {str(k): to_plain(v, f"{what}.{k}", strict) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v, f"{what}[{i}]", strict) for i, v in enumerate(value)]
    if not strict or value is None or isinstance(value, PRIMITIVES):
        return value
    raise ValueError(f"{what}: expected primitives (dict/list/str/number/bool/None) only, so that checkpoints "
                     f"rebuild it and load with weights_only=True; got a {type(value).__name__}: {value!r}")


__all__ = ["to_plain", "PRIMITIVES"]
