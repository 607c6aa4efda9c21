"""The model and loss sections until they are nodes: types and ranges of the free-form
``model``, ``loss`` and ``instance_loss`` sections of a composed ``train`` config.

Every other section is a dataclass of :mod:`gmnn.config` (keys, types, defaults and ranges
written once; Hydra refuses an unknown key). These three are free-form there, because a
model config's keys depend on the model (``conf/model/*.yaml``), so their keys are checked
here, one entry per key, ``"section.key": spec`` (``*`` matches one path segment), by
:func:`check_config`, which the train entry point calls before the run folder is made
(:func:`gmnn.training.train.validate_config`). tests/reliability/test_config_errors.py
fails for a key of conf/model/ that has no entry. :class:`ConfigError` is
:class:`gmnn.config.errors.ConfigError`.
"""

from __future__ import annotations

import fnmatch
from typing import Any, Dict, Mapping, Optional, Sequence

from gmnn.config.checks import (ANY, BOOL, FRACTION, INTS, MAPPING, MISSING, MODULES, NONNEG_INT, POS_INT, STR, Spec,
                                list_of, number, one_of, optional)
from gmnn.config.errors import ConfigError

NORM = STR | list_of(STR, nonempty=True)

# keys shared by the model configs of conf/model/ (each constructor checks its own as well)
MODEL: Dict[str, Spec] = {
    "model": MAPPING, "model._target_": STR, "model.num_classes": POS_INT, "model.in_channels": NONNEG_INT,
    "model.widths": list_of(POS_INT, nonempty=True), "model.enc_blocks": INTS, "model.dec_blocks": INTS,
    "model.name": STR, "model.mixer": STR, "model.levels": POS_INT | list_of(POS_INT, nonempty=True),
    "model.weights": optional(list_of(number(0), nonempty=True)), "model.learnable_weights": BOOL,
    "model.share_planes": POS_INT, "model.mixer_args": optional(MAPPING), "model.mixer_args.score": STR,
    "model.mixer_args.inter": BOOL | STR, "model.mixer_args.inter_k": optional(POS_INT),
    "model.mixer_args.value_pos": BOOL, "model.down_args.value_pos": BOOL,
    "model.down": STR, "model.down_args": optional(MAPPING), "model.down_args.impl": STR, "model.down_args.score": STR,
    "model.up": STR, "model.up_args": optional(MAPPING), "model.up_args.k": POS_INT, "model.up_args.score": STR,
    "model.ratio": number(0, 1, lo_open=True), "model.sampler": STR, "model.sampler_backend": STR,
    "model.knn_backend": STR, "model.norm": NORM, "model.mix_norm": NORM, "model.mid": STR,
    "model.stage_levels": optional(list_of(list_of(POS_INT, nonempty=True), nonempty=True)),
    "model.head_hidden": optional(POS_INT | list_of(POS_INT)), "model.head_dropout": FRACTION, "model.plugins": MODULES,
    # the instance head (gmnn.models.instance_heads): its constructor checks the rest
    "model.instance_head": optional(MAPPING), "model.instance_head.name": STR,
    "model.instance_head.hidden": optional(POS_INT), "model.instance_head.radius": number(0, lo_open=True),
    "model.instance_head.min_size": POS_INT, "model.instance_head.dim": POS_INT,
    "model.instance_head.delta_v": number(0, lo_open=True), "model.instance_head.delta_d": number(0, lo_open=True),
    # frame baselines
    "model.width": POS_INT, "model.height": POS_INT, "model.downsample": POS_INT, "model.encoder": STR,
    "model.encoder_args": optional(MAPPING), "model.encoder_args.bins": POS_INT, "model.encoder_args.normalize": BOOL,
    "model.encoder_args.log_counts": BOOL, "model.blocks": INTS, "model.entry_convs": POS_INT,
    "model.middle_convs": NONNEG_INT, "model.dropout": FRACTION, "model.base": POS_INT, "model.res_blocks": NONNEG_INT,
    "model.bins_per_step": POS_INT,
}

LOSS: Dict[str, Spec] = {
    "loss": optional(MAPPING), "loss.name": STR,
    "loss.class_weights": optional(one_of("inverse_frequency") | list_of(number(0), nonempty=True)),
    "loss.label_smoothing": optional(FRACTION), "loss.gamma": optional(number(0)),
    "instance_loss": optional(MAPPING), "instance_loss.weight": number(0), "instance_loss.name": optional(STR),
    "instance_loss.delta_v": optional(number(0, lo_open=True)), "instance_loss.delta_d": optional(number(0, lo_open=True)),
    "instance_loss.gamma": optional(number(0)),
}

SECTIONS = ("model", "loss", "instance_loss")
SCHEMA: Dict[str, Spec] = {**MODEL, **LOSS}


def spec_for(schema: Mapping[str, Spec], key: str) -> Optional[Spec]:
    """The entry of ``key`` (exact, else the first matching ``*`` pattern), or None."""
    if key in schema:
        return schema[key]
    for pattern, spec in schema.items():
        if "*" in pattern and pattern.count(".") == key.count(".") and fnmatch.fnmatchcase(key, pattern):
            return spec
    return None


def _plain(cfg) -> Any:
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(cfg, (DictConfig, ListConfig)):
        cfg = OmegaConf.to_container(cfg, resolve=False)
    return cfg


def _resolved(cfg, key: str, raw: Any) -> Any:
    """The value of ``key`` with interpolations resolved (``raw`` if they cannot be here,
    e.g. ``${hydra:...}`` outside a Hydra run)."""
    if not (isinstance(raw, str) and "${" in raw):
        return raw
    from omegaconf import OmegaConf

    try:
        return OmegaConf.select(cfg, key, throw_on_resolution_failure=True)
    except Exception:
        return raw


def leaves(cfg, prefix: str = "") -> Dict[str, Any]:
    """``{"a.b.c": value}`` for every key of a (possibly nested) config; a mapping's own
    path is listed too, so that ``scheduler: null`` or ``data.augment: {}`` is checked."""
    out: Dict[str, Any] = {}
    node = _plain(cfg)
    if isinstance(node, Mapping):
        for k, v in node.items():
            if prefix == "" and k == "hydra":
                continue
            path = f"{prefix}{k}"
            out[path] = v
            if isinstance(v, Mapping):
                out.update(leaves(v, path + "."))
    return out


def check_config(cfg, extra: Optional[Mapping[str, Spec]] = None) -> None:
    """Raise :class:`ConfigError` for the first key of the ``model``, ``loss`` and
    ``instance_loss`` sections of ``cfg`` whose value does not fit its entry (plus
    ``extra``); ``???`` (required, unset) is left to the caller, which knows what to say
    about it."""
    schema = {**SCHEMA, **(extra or {})}
    for key, raw in leaves(cfg).items():
        if key.split(".", 1)[0] not in SECTIONS:
            continue
        spec = spec_for(schema, key)
        if spec is None or raw == MISSING:
            continue
        value = _resolved(cfg, key, raw)
        if value == MISSING or (isinstance(value, str) and "${" in value):
            continue
        if not spec(value):
            shown = f"a mapping {dict(value)!r}" if isinstance(value, Mapping) else repr(value)
            raise ConfigError(f"{key}: expected {spec.expected}, got {shown}")


def uncovered(cfg) -> Sequence[str]:
    """Keys of the model and loss sections of ``cfg`` without an entry (for the coverage test)."""
    return sorted(k for k in leaves(cfg) if k.split(".", 1)[0] in SECTIONS and spec_for(SCHEMA, k) is None)


__all__ = ["ConfigError", "Spec", "check_config", "uncovered", "leaves", "spec_for", "SCHEMA", "MODEL", "LOSS",
           "SECTIONS", "ANY"]
