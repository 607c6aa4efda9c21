"""The converter: model configs of the flat layout (before issue 31) -> the node layout.

Until 0.x a segmentor took 25 flat arguments (``widths``, ``mixer`` + ``mixer_args``,
``down`` + ``down_args``, ``ratio``, ``head_hidden``, ...). Checkpoints store them, the
packaged model included, and command lines and tests still use some (``++model.widths=``).
:func:`to_nodes` moves each flat key to its node:

==========================================================  ======================================
flat                                                        node
==========================================================  ======================================
widths, enc_blocks, dec_blocks, levels, weights,             ``backbone: {name: unet, <key>: ...}``
learnable_weights, share_planes, stage_levels, norm,
mix_norm, knn_backend, mid
mixer + mixer_args                                           ``backbone.mixer: {name: <mixer>, **mixer_args}``
down + down_args, ratio, sampler, sampler_backend            ``backbone.down: {name: <down>, ratio: ..., **down_args}``
up + up_args                                                 ``backbone.up: {name: <up>, **up_args}``
head_hidden, head_dropout                                    ``head: {name: linear, hidden: ..., dropout: ...}``
name, num_classes, in_channels, instance_head, plugins       unchanged
==========================================================  ======================================

A stored config (:func:`upgrade_stored`) is complete: the keys it lacks take the values
the flat layout's YAML gave them (``FLAT_BASE``, ``FLAT_VARIANTS``: frozen here, as they
were at the last flat commit, so later changes of a variant never change an old model).
``ratio``, ``sampler`` and ``sampler_backend`` went to every transition down, which took
them or swallowed them (``**unused``): they go into the down node only when its class
takes them. Every other key goes where it was given, so an unknown one (``mixer_args:
{inter_kk: 16}``) is refused when the model is built, naming its node path.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any, Dict, Optional

from gmnn.models import nodes
from gmnn.models.registries import DOWN

BACKBONE_KEYS = ("widths", "enc_blocks", "dec_blocks", "levels", "weights", "learnable_weights", "share_planes",
                 "stage_levels", "norm", "mix_norm", "knn_backend", "mid")
SAMPLING_KEYS = ("ratio", "sampler", "sampler_backend")
HEAD_KEYS = {"head_hidden": "hidden", "head_dropout": "dropout"}
PARTS = {"mixer": "mixer_args", "down": "down_args", "up": "up_args"}
FLAT_KEYS = frozenset(BACKBONE_KEYS + SAMPLING_KEYS + tuple(HEAD_KEYS) + tuple(PARTS) + tuple(PARTS.values()))

# conf/model/segmentation_net.yaml and the variants over it at the last flat commit (5f631a7);
# the variants' values serve the checkpoints of the variant classes (``_target_: gmnn.models.GMNN``),
# which predate the instance heads (hence none here); a flat SegmentationNet stored all 25 arguments
# and, before issue 29, no instance_head (None, FLAT_BASE's)
FLAT_BASE: Dict[str, Any] = {
    "name": "segmentation_net", "num_classes": 16, "in_channels": 0, "widths": [32, 64, 128, 256, 512],
    "enc_blocks": [0, 1, 1, 1, 1], "dec_blocks": [1, 1, 1, 1, 0], "mixer": "ccm", "mixer_args": {},
    "stage_levels": None, "levels": [16, 32, 48, 64], "weights": None, "learnable_weights": False, "share_planes": 8,
    "down": "mix", "down_args": {}, "up": "reuse", "up_args": {}, "mid": "mlp", "ratio": 0.25, "sampler": "fps",
    "sampler_backend": "auto", "knn_backend": "auto", "norm": "batch", "mix_norm": "layer", "head_hidden": None,
    "head_dropout": 0.0, "instance_head": None,
}
FLAT_VARIANTS: Dict[str, Dict[str, Any]] = {
    "segmentation_net": {},
    "gmnn": {"name": "gmnn", "enc_blocks": [0, 1, 2, 4, 1], "dec_blocks": [1, 1, 1, 2, 0],
             "weights": [0.1, 0.2, 0.3, 0.4],
             "mixer_args": {"score": "ccm", "inter": "edges", "inter_k": None, "value_pos": True},
             "down_args": {"value_pos": True}},
    "pointmixer": {"name": "pointmixer", "enc_blocks": [1, 2, 3, 5, 2], "dec_blocks": [1, 1, 1, 1, 1],
                   "mixer": "pointmixer", "levels": [16], "stage_levels": [[8], [16], [16], [16], [16]],
                   "mixer_args": {"inter": "edges"}, "down": "symmetric", "up": "symmetric", "mid": "global"},
    "gtnn": {"name": "gtnn", "enc_blocks": [1, 1, 2, 2, 1], "mixer": "point_transformer", "levels": [16],
             "down": "maxpool", "up": "interpolate", "up_args": {"k": 3}},
}
# the variant classes' targets (checkpoints written before the variants became configs)
LEGACY_TARGETS = {"gmnn.models.GMNN": "gmnn", "gmnn.models.PointMixerNet": "pointmixer", "gmnn.models.GTNN": "gtnn"}
NODE_TARGET = "gmnn.models.SegmentationNet"


def is_flat(cfg: Mapping[str, Any]) -> bool:
    """Whether ``cfg`` holds any key of the flat layout."""
    return any(k in FLAT_KEYS for k in cfg)


def _takes(registry, name: Any, key: str) -> bool:
    """Whether the registered ``name`` takes ``key`` (True when it cannot be told: an unknown
    name, refused later with its own message, or ``**kwargs``)."""
    if not isinstance(name, str) or name not in registry:
        return True
    params, var_kw = nodes.parameters(registry.get(name))
    return var_kw or key in params


def to_nodes(cfg: Mapping[str, Any], stored: bool = False) -> Dict[str, Any]:
    """``cfg`` with its flat keys moved into nodes (merged into the nodes it may hold already,
    the flat keys winning). ``stored``: a complete config from a checkpoint, whose sampling
    keys go into the down node only when its class takes them."""
    cfg = copy.deepcopy(dict(cfg))
    backbone: Dict[str, Any] = {k: cfg.pop(k) for k in BACKBONE_KEYS if k in cfg}
    for part, args_key in PARTS.items():
        node: Dict[str, Any] = {}
        if part in cfg:
            node["name"] = cfg.pop(part)
        if args_key in cfg:
            node.update(cfg.pop(args_key) or {})
        if part == "down":
            for k in SAMPLING_KEYS:
                if k in cfg:
                    value = cfg.pop(k)
                    if not stored or _takes(DOWN, node.get("name"), k):
                        node[k] = value
        if node:
            backbone[part] = node
    head = {new: cfg.pop(old) for old, new in HEAD_KEYS.items() if old in cfg}
    if backbone:
        cfg["backbone"] = nodes.merge(cfg.get("backbone", {"name": "unet"}) or {"name": "unet"},
                                      {"name": "unet", **backbone} if stored else backbone)
    if head:
        cfg["head"] = nodes.merge(cfg.get("head", {"name": "linear"}) or {"name": "linear"}, head)
    return cfg


def upgrade_stored(config: Mapping[str, Any]) -> Dict[str, Any]:
    """A model config stored in a checkpoint (``_target_`` and its arguments), in the node
    layout: the flat layout's are completed with its defaults and converted; a config of
    the node layout, or of another model (the frame baselines), is returned as it is."""
    config = dict(config)
    target = config.get("_target_")
    variant: Optional[str] = LEGACY_TARGETS.get(str(target))
    if variant is not None and ("backbone" in config or "head" in config):
        return config  # the node layout under a variant builder: the builder merges it over its table
    if variant is None and not (target == NODE_TARGET and is_flat(config)):
        return config
    args = {k: v for k, v in config.items() if k != "_target_"}
    flat = {**FLAT_BASE, **copy.deepcopy(FLAT_VARIANTS[variant] if variant else {}), **args}
    return {"_target_": NODE_TARGET, **to_nodes(flat, stored=True)}


__all__ = ["to_nodes", "upgrade_stored", "is_flat", "FLAT_KEYS", "FLAT_BASE", "FLAT_VARIANTS", "LEGACY_TARGETS"]
