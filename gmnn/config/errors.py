"""A config mistake as one line: :class:`ConfigError`, the nearest valid key
(:func:`nearest`), and Hydra's composition errors turned into that line
(:func:`from_composition`), so every entry point says the same thing and exits 2.

``data.nmax: unknown key; did you mean data.n_max?`` ·
``data.n_max: expected an integer >= 1, got 'abc'`` ·
``model: no config 'unknown_net'; known: ess, evsegnet, gmnn, ...``
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Iterable, Optional, Sequence


class ConfigError(ValueError):
    """A config key unknown, or its value of the wrong type or out of range (message: one line)."""


def nearest(key: str, known: Iterable[str]) -> Optional[str]:
    """The known key closest to ``key`` (difflib), or None when none is close."""
    known = list(known)
    leaf = key.rsplit(".", 1)[-1]
    by_leaf = {k.rsplit(".", 1)[-1]: k for k in known}
    hit = difflib.get_close_matches(leaf, list(by_leaf), n=1, cutoff=0.6)
    return by_leaf[hit[0]] if hit else None


def unknown_key(key: str, known: Sequence[str]) -> str:
    """``<key>: unknown key; did you mean <nearest>?`` (else the known keys of its section)."""
    near = nearest(key, known)
    if near is not None:
        return f"{key}: unknown key; did you mean {near}?"
    parent = key.rsplit(".", 1)[0] if "." in key else ""
    where = f"keys of {parent}" if parent else "top-level keys"
    return f"{key}: unknown key; {where}: {', '.join(sorted(k.rsplit('.', 1)[-1] for k in known))}"


def one_line(text: str) -> str:
    return " ".join(str(text).split())


def from_composition(exc: BaseException, schema: Optional[type] = None) -> ConfigError:
    """Hydra's error while composing a config (an override, a group option, a YAML value)
    as one :class:`ConfigError` line, using the config's dataclass ``schema`` for the
    expected values and the nearest key."""
    from hydra.errors import MissingConfigException
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError, ValidationError

    from gmnn.config.checks import bad_value, field_at, keys_at, spec_of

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


__all__ = ["ConfigError", "nearest", "unknown_key", "from_composition", "one_line"]
