"""Variants are configs: ``conf/model/<variant>.yaml`` over ``segmentation_net.yaml``.

:func:`build_variant` builds one from Python with the packaged YAML's values (the one
place they are written) and your overrides. ``GMNN``, ``PointMixerNet`` and ``GTNN`` are
such builders under the names the variant classes had: ``GMNN(num_classes=3)`` still
works, and checkpoints written before the classes went (``_target_: gmnn.models.GMNN``)
rebuild through them (they are registered in ``gmnn.registry.MODELS``) as a
:class:`~gmnn.models.segmentation.SegmentationNet` with their stored arguments.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Dict

from gmnn.models.segmentation import SegmentationNet

MODEL_CONFIGS = Path(__file__).resolve().parents[1] / "conf" / "model"  # the packaged configs
BASE = "segmentation_net"


@functools.lru_cache(maxsize=None)
def _variant_yaml(name: str) -> Dict[str, Any]:
    from omegaconf import OmegaConf

    path = MODEL_CONFIGS / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in MODEL_CONFIGS.glob("*.yaml"))
        raise ValueError(f"variant {name!r}: no {path.name} in {MODEL_CONFIGS}; known: {known}")
    node = OmegaConf.load(path)
    parents = [d for d in node.pop("defaults", []) if d != "_self_"]
    merged = OmegaConf.merge(*[OmegaConf.create(_variant_yaml(p)) for p in parents], node)
    return OmegaConf.to_container(merged, resolve=True)  # ${oc.select:data.num_classes,16} -> 16 without data


def variant_config(name: str) -> Dict[str, Any]:
    """The arguments of variant ``name`` as its packaged YAML gives them (no ``_target_``)."""
    cfg = dict(_variant_yaml(name))
    target = cfg.pop("_target_", None)
    if target != "gmnn.models.SegmentationNet":
        raise ValueError(f"variant {name!r}: {MODEL_CONFIGS / (name + '.yaml')} builds {target!r}, not a SegmentationNet")
    return cfg


def build_variant(variant: str, /, **overrides: Any) -> SegmentationNet:
    """``SegmentationNet`` with ``variant``'s config and ``overrides`` (per key; a stored
    config's own ``name`` may be among them)."""
    return SegmentationNet(**{**variant_config(variant), **overrides})


class VariantBuilder:
    """``GMNN(**overrides)`` -> :func:`build_variant` ``("gmnn", **overrides)``; ``.DEFAULTS``:
    the variant's config, read from its YAML."""

    def __init__(self, variant: str, class_name: str):
        self.variant, self.__name__, self.__qualname__ = variant, class_name, class_name
        self.__module__ = "gmnn.models"

    @property
    def DEFAULTS(self) -> Dict[str, Any]:  # noqa: N802  (the name the variant classes had)
        return variant_config(self.variant)

    def __call__(self, **overrides: Any) -> SegmentationNet:
        return build_variant(self.variant, **overrides)

    def __repr__(self) -> str:
        return f"<variant {self.variant!r}: gmnn.models.build_variant({self.variant!r}, ...)>"


GMNN = VariantBuilder("gmnn", "GMNN")
PointMixerNet = VariantBuilder("pointmixer", "PointMixerNet")
GTNN = VariantBuilder("gtnn", "GTNN")

__all__ = ["build_variant", "variant_config", "VariantBuilder", "GMNN", "PointMixerNet", "GTNN", "MODEL_CONFIGS"]
