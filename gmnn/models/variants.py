"""The variants and the one build path of a model config.

A variant is a node table over :class:`~gmnn.models.segmentation.SegmentationNet`'s
signature defaults (:data:`VARIANT_NODES`, written here once): ``GMNN(**overrides)``,
``PointMixerNet``, ``GTNN`` (and ``build_variant(name, **overrides)``) merge the overrides
into it, node by node (:func:`gmnn.models.nodes.merge`), and build. conf/model/<variant>.yaml
names the builder (``_target_: gmnn.models.GMNN``); ``++model.backbone.mixer.inter_k=16``
on the command line is such an override. Overrides in the flat layout (``widths=``,
``mixer_args=``) are moved into their nodes first (:mod:`gmnn.models.convert`).

:func:`build_model` is the one way from a model config (``_target_`` + arguments) to a
model, for training, the Python API and (after :func:`gmnn.models.convert.upgrade_stored`)
checkpoints: ``_target_`` must name a class or builder registered in
:data:`gmnn.registry.MODELS`. :func:`check_model_config` runs the same build on the meta
device: every key and value is checked (one-line :class:`~gmnn.config.ConfigError`) and no
tensor storage is allocated.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any, Callable, Dict, Tuple

from gmnn.models import nodes
from gmnn.models.convert import is_flat, to_nodes
from gmnn.models.segmentation import SegmentationNet
from gmnn.plain import to_plain
from gmnn.config.errors import ConfigError

# each variant's values, as nodes over the signature defaults (the paper's GMNN: docs/models.md)
VARIANT_NODES: Dict[str, Dict[str, Any]] = {
    # the generic segmentor: every value its signature's (unet of ccm mixers, mix down, reuse up)
    "segmentation_net": {"name": "segmentation_net"},
    # GMNN, about 3.83 M parameters: CCM (levels 16, 32, 48, 64 with weights 0.1..0.4, then PointMixer's
    # inter-set mixing of the per-edge terms through the inverse map) in the blocks, CCM aggregation in
    # the transitions down (FPS /4), transitions up through the inverted down map, positions in the
    # values (value_pos), the offsets instance head
    "gmnn": {"name": "gmnn",
             "backbone": {"name": "unet", "enc_blocks": [0, 1, 2, 4, 1], "dec_blocks": [1, 1, 1, 2, 0],
                          "weights": [0.1, 0.2, 0.3, 0.4], "mixer": {"name": "ccm", "value_pos": True},
                          "down": {"name": "mix", "value_pos": True}},
             "instance_head": {"name": "offsets"}},
    # PointMixer (Choe et al., ECCV 2022) as its segmentation code builds it, about 6.42 M parameters:
    # intra-set, inter-set (edges) and hierarchical mixing, symmetric transitions, k = 8 at full
    # resolution and 16 below, its global first decoder transition
    "pointmixer": {"name": "pointmixer",
                   "backbone": {"name": "unet", "enc_blocks": [1, 2, 3, 5, 2], "dec_blocks": [1, 1, 1, 1, 1],
                                "levels": [16], "stage_levels": [[8], [16], [16], [16], [16]],
                                "mixer": {"name": "pointmixer"}, "down": {"name": "symmetric"},
                                "up": {"name": "symmetric"}, "mid": "global"}},
    # GTNN-like graph transformer, about 3.97 M parameters: PyG PointTransformerConv at k = 16, FPS + kNN
    # + max-pool down, kNN interpolation (k = 3) up
    "gtnn": {"name": "gtnn",
             "backbone": {"name": "unet", "enc_blocks": [1, 1, 2, 2, 1], "levels": [16],
                          "mixer": {"name": "point_transformer"}, "down": {"name": "maxpool"},
                          "up": {"name": "interpolate"}}},
}


LOSS_KEYS = ("loss", "instance_loss")  # the segmentor's nodes that the training builds


def variant_config(variant: str, /, **overrides: Any) -> Dict[str, Any]:
    """The arguments of ``SegmentationNet`` for ``variant`` with ``overrides`` (flat keys
    moved into their nodes, then merged node by node)."""
    if variant not in VARIANT_NODES:
        raise ConfigError(f"model: unknown variant {variant!r}{nodes.nearest(variant, list(VARIANT_NODES))}; "
                          f"known: {', '.join(sorted(VARIANT_NODES))}")
    over = to_plain(overrides, nodes.here())
    base = nodes.merge(nodes.skeleton(SegmentationNet), copy.deepcopy(VARIANT_NODES[variant]))
    return nodes.merge(base, to_nodes(over) if is_flat(over) else over)


def build_variant(variant: str, /, **overrides: Any) -> SegmentationNet:
    """``SegmentationNet`` of ``variant`` with ``overrides`` (see :func:`variant_config`)."""
    return call(SegmentationNet, variant_config(variant, **overrides))


def call(cls: Callable, kwargs: Mapping[str, Any]) -> Any:
    """``cls(**kwargs)`` for the node being built: its keys checked against ``cls``'s signature
    (a class taking ``**kwargs``, such as the frame models, checks its own), its own errors as
    one-line ConfigErrors (:func:`gmnn.models.nodes.construct`)."""
    nodes.check_keys(cls, kwargs, nodes.here(), (), getattr(cls, "__name__", ""))
    return nodes.construct(cls, nodes.here(), **kwargs)


class VariantBuilder:
    """``GMNN(**overrides)`` -> :func:`build_variant` ``("gmnn", **overrides)``; ``.DEFAULTS``:
    the variant's node table."""

    def __init__(self, variant: str, class_name: str):
        self.variant, self.__name__, self.__qualname__ = variant, class_name, class_name
        self.__module__ = "gmnn.models"

    @property
    def DEFAULTS(self) -> Dict[str, Any]:  # noqa: N802  (the name the variant classes had)
        return copy.deepcopy(VARIANT_NODES[self.variant])

    def config(self, **overrides: Any) -> Dict[str, Any]:
        return variant_config(self.variant, **overrides)

    def __call__(self, **overrides: Any) -> SegmentationNet:
        return build_variant(self.variant, **overrides)

    def __repr__(self) -> str:
        return f"<variant {self.variant!r}: gmnn.models.build_variant({self.variant!r}, ...)>"


GMNN = VariantBuilder("gmnn", "GMNN")
PointMixerNet = VariantBuilder("pointmixer", "PointMixerNet")
GTNN = VariantBuilder("gtnn", "GTNN")


def target_of(obj: Any) -> str:
    """The ``_target_`` naming a registered model class or builder (``gmnn.models.GMNN``)."""
    import sys

    package = sys.modules.get("gmnn.models")  # the package that imports this module (no import back: no cycle)
    name = getattr(obj, "__name__", "")
    if getattr(package, name, None) is obj or isinstance(obj, VariantBuilder):
        return f"gmnn.models.{name}"
    return f"{obj.__module__}.{obj.__qualname__}"


def _import_module_of(target: str) -> bool:
    """Import the module a live config's ``_target_`` names, as Hydra would (its import registers
    the class); True if one was imported. Checkpoints never get here with an unregistered class:
    :func:`gmnn.training.checkpoint.stored_class` refuses it first, importing nothing."""
    import importlib
    import sys

    parts = target.split(".")
    for i in range(len(parts) - 1, 0, -1):
        name = ".".join(parts[:i])
        if name in sys.modules:
            return False
        try:
            importlib.import_module(name)
            return True
        except ImportError:
            continue
    return False


def registered(target: Any) -> Any:
    """The entry of :data:`gmnn.registry.MODELS` that ``target`` names, else a ConfigError."""
    from gmnn.registry import MODELS

    for attempt in range(2):
        for _, obj in MODELS.items():
            if target_of(obj) == target:
                return obj
        if attempt == 0 and not _import_module_of(str(target)):
            break
    known = [target_of(o) for _, o in MODELS.items()]
    raise ConfigError(f"{nodes.here('_target_')}: {target!r} is not a registered model{nodes.nearest(str(target), known)}; "
                      f"registered: {', '.join(sorted(set(known)))} (a model of your own: "
                      "gmnn.registry.MODELS.register(name, cls) in a plugin module)")


def resolve(model_cfg: Any) -> Tuple[Callable, Dict[str, Any]]:
    """(the class to call, its keyword arguments) of a model config with ``_target_``."""
    cfg = to_plain(model_cfg, nodes.here())
    if not isinstance(cfg, Mapping) or not isinstance(cfg.get("_target_"), str):
        raise ConfigError(f"{nodes.here()}: expected a model config with a '_target_' (a registered model), got {cfg!r}")
    cfg = dict(cfg)
    entry = registered(cfg.pop("_target_"))
    cfg.pop("_convert_", None)
    if isinstance(entry, VariantBuilder):
        return SegmentationNet, entry.config(**cfg)
    if entry is SegmentationNet and is_flat(cfg):  # the flat layout (Python callers): over the default parts
        return SegmentationNet, nodes.merge(nodes.skeleton(SegmentationNet), to_nodes(cfg))
    names, var_kw = nodes.parameters(entry)
    # a model class of one's own that does not keep the loss nodes: they stay the training's alone
    return entry, {k: v for k, v in cfg.items() if var_kw or k in names or k not in LOSS_KEYS}


def build_model(model_cfg: Any, path: str = "model") -> Any:
    """The model of a config (``_target_`` + arguments): the one build path."""
    with nodes.at(path):
        cls, kwargs = resolve(model_cfg)
        return call(cls, kwargs)


def check_model_config(model_cfg: Any, path: str = "model") -> None:
    """Check a whole model config (every node's keys against its part's signature, every
    value by its part's own checks) by building it on the meta device: no tensor storage,
    about 0.1 s for GMNN. Raises :class:`gmnn.config.ConfigError` (one line, the key's full
    path, the nearest valid key). A registered model class of one's own (not a gmnn model)
    is not built: its keys are checked against its signature."""
    import torch

    from gmnn.models.segmentation import EventModel

    with nodes.at(path):
        cls, kwargs = resolve(model_cfg)
        if not (isinstance(cls, type) and issubclass(cls, EventModel)):  # a model class of one's own: its keys
            nodes.check_keys(cls, kwargs, nodes.here(), (), getattr(cls, "__name__", ""))
            return
        with torch.device("meta"):  # gmnn's models build there (their parts are checked as they are built)
            call(cls, kwargs)


def stored_config(model: Any) -> Dict[str, Any]:
    """What a checkpoint stores of ``model``: ``_target_`` and its whole config."""
    return {"_target_": target_of(type(model)), **model.get_config()}


__all__ = ["VARIANT_NODES", "LOSS_KEYS", "build_variant", "variant_config", "VariantBuilder", "GMNN", "PointMixerNet", "GTNN",
           "build_model", "check_model_config", "resolve", "registered", "stored_config", "target_of"]
