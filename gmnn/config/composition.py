"""Hydra's errors while composing a config (an override, a group option, a YAML value) as
one :class:`~gmnn.config.errors.ConfigError` line (:func:`from_composition`)."""

from __future__ import annotations

import dataclasses
import difflib
from typing import Optional

from gmnn.config.checks import bad_value, field_at, keys_at, spec_of
from gmnn.config.errors import ConfigError, one_line, unknown_key


def from_composition(exc: BaseException, schema: Optional[type] = None) -> ConfigError:
    """Hydra's error while composing a config (an override, a group option, a YAML value)
    as one :class:`ConfigError` line, using the config's dataclass ``schema`` for the
    expected values and the nearest key."""
    from hydra.errors import MissingConfigException
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError, ValidationError

    if isinstance(exc, MissingConfigException):
        missing = str(getattr(exc, "missing_cfg_file", "") or "")
        options = list(getattr(exc, "options", None) or [])
        if "/" in missing and options:
            group, choice = missing.rsplit("/", 1)
            near = difflib.get_close_matches(choice, options, n=1, cutoff=0.6)
            hint = f"did you mean {near[0]}? " if near else ""
            return ConfigError(f"{group.replace('/', '.')}: no config {choice!r}; {hint}known: {', '.join(sorted(options))}")
        return ConfigError(one_line(str(exc).split("Config search path")[0]))
    cause = exc.__cause__ if exc.__cause__ is not None else exc
    full_key = str(getattr(cause, "full_key", "") or "")
    parent, _, leaf = full_key.rpartition(".")
    # the dataclass the key lives in (DataConfig below the untyped `data` of TrainConfig)
    owner = getattr(cause, "object_type", None)
    owner = owner if dataclasses.is_dataclass(owner) else None
    if isinstance(cause, (ConfigAttributeError, ConfigKeyError)) and full_key:
        known = keys_at(owner, "") if owner is not None else keys_at(schema, parent) if schema is not None else None
        node = getattr(cause, "parent_node", None)
        if known is None and node is not None and hasattr(node, "keys"):
            known = tuple(str(k) for k in node.keys())
        return ConfigError(unknown_key(full_key, [f"{parent}.{k}" if parent else k for k in (known or ())]))
    if isinstance(cause, ValidationError) and full_key:
        found = field_at(owner, leaf) if owner is not None else field_at(schema, full_key) if schema is not None else None
        value = getattr(cause, "value", None)
        if found is not None:
            return bad_value(full_key, spec_of(*found), value)
        return ConfigError(f"{full_key}: {one_line(getattr(cause, 'msg', '') or cause).split(' full_key')[0]}")
    text = str(exc)
    if cause is not exc and str(cause):
        text = f"{text}: {cause}" if "\n" not in str(cause) else f"{text}: {str(cause).splitlines()[0]}"
    return ConfigError(one_line(text))


__all__ = ["from_composition"]
