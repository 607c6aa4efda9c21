"""What a config value may be: :class:`Spec` (a test and the words for it) and the one
validator, :func:`check_node`, that holds a composed section against its dataclass.

A dataclass field declares its range once, in its metadata: ``batch_size: int =
setting(4, POS_INT)``. Hydra has already converted each value to the field's type
when it composed the config; :func:`check_node` adds what a type cannot say (ranges,
choices, unions such as ``devices``) and refuses a key the dataclass does not declare
(``++data.nmax=5`` gets past Hydra's struct mode).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Callable, Dict, Mapping, Optional, Tuple, Type

from gmnn.config.errors import ConfigError, nearest, unknown_key


class Spec:
    """What a key accepts: a test and the words for it."""

    def __init__(self, test: Callable[[Any], bool], expected: str):
        self.test, self.expected = test, expected

    def __call__(self, v: Any) -> bool:
        try:
            return bool(self.test(v))
        except (TypeError, ValueError):
            return False

    def __or__(self, other: "Spec") -> "Spec":
        return Spec(lambda v: self(v) or other(v), f"{self.expected} or {other.expected}")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _bounds(lo, hi, lo_open: bool, hi_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi}")
    return " and ".join(parts)


def _in(v, lo, hi, lo_open, hi_open) -> bool:
    return ((lo is None or (v > lo if lo_open else v >= lo)) and (hi is None or (v < hi if hi_open else v <= hi)))


def integer(lo: Optional[int] = None, hi: Optional[int] = None) -> Spec:
    b = _bounds(lo, hi, False, False)
    return Spec(lambda v: _is_int(v) and _in(v, lo, hi, False, False), "an integer" + (f" {b}" if b else ""))


def number(lo=None, hi=None, lo_open: bool = False, hi_open: bool = False, finite: bool = False) -> Spec:
    """``finite``: inf refused too (a learning rate of inf passed "> 0" and trained on NaN)."""
    b = _bounds(lo, hi, lo_open, hi_open)
    return Spec(lambda v: _is_num(v) and _in(v, lo, hi, lo_open, hi_open) and (not finite or math.isfinite(v)),
                ("a finite number" if finite else "a number") + (f" {b}" if b else ""))


def one_of(*values: Any) -> Spec:
    return Spec(lambda v: isinstance(v, (str, bool, int, float)) and v in values and type(v) in {type(x) for x in values},
                "one of " + ", ".join(repr(x) for x in values))


def list_of(item: Spec, length: Optional[int] = None, nonempty: bool = False) -> Spec:
    n = f"{length} " if length else ("a non-empty " if nonempty else "a ")
    words = f"a list of {n}({item.expected})" if length else f"{n}list of ({item.expected})"
    return Spec(lambda v: isinstance(v, (list, tuple)) and (length is None or len(v) == length)
                and (not nonempty or len(v) > 0) and all(item(x) for x in v), words)


def optional(spec: Spec) -> Spec:
    return Spec(lambda v: v is None or spec(v), f"{spec.expected} or null")


BOOL = Spec(lambda v: isinstance(v, bool), "true or false")
STR = Spec(lambda v: isinstance(v, str) and v != "", "a non-empty string")
MAPPING = Spec(lambda v: isinstance(v, Mapping), "a mapping (key: value, ...)")
ANY = Spec(lambda v: True, "anything")
POS_INT, NONNEG_INT = integer(1), integer(0)
PROB = number(0, 1)
FRACTION = number(0, 1, hi_open=True)
MODULES = list_of(STR)
INTS = list_of(NONNEG_INT, nonempty=True)
MISSING = "???"


# -- fields ------------------------------------------------------------------------------
def setting(default: Any = dataclasses.MISSING, check: Optional[Spec] = None, *, factory: Any = None) -> Any:
    """A dataclass field with its default (or ``factory``) and its range, ``check``; a
    field typed ``Optional[...]`` accepts null besides what ``check`` says."""
    meta = {"check": check} if check is not None else {}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _strip_optional(hint) -> Tuple[Any, bool]:
    args = typing.get_args(hint)
    if typing.get_origin(hint) is typing.Union and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return (rest[0] if len(rest) == 1 else Any), True
    return hint, False


def dataclass_of(hint) -> Optional[type]:
    """The dataclass a field holds (``Optional[X]`` → X), or None."""
    inner, _ = _strip_optional(hint)
    return inner if dataclasses.is_dataclass(inner) else None


_BY_TYPE = {bool: BOOL, int: integer(), float: number(), str: Spec(lambda v: isinstance(v, str), "a string")}


def _spec_of_type(hint) -> Spec:
    if hint in _BY_TYPE:
        return _BY_TYPE[hint]
    origin = typing.get_origin(hint)
    if origin in (list, tuple, typing.List, typing.Tuple):
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        return list_of(_spec_of_type(args[0]) if args else ANY)
    if origin in (dict, typing.Dict):
        return MAPPING
    return ANY


def spec_of(f: dataclasses.Field, hint) -> Spec:
    """The spec of field ``f`` (type hint ``hint``): its ``check``, else its type's."""
    inner, nullable = _strip_optional(hint)
    spec = f.metadata.get("check") or _spec_of_type(inner)
    return optional(spec) if nullable else spec


def hints_of(cls: type) -> Dict[str, Any]:
    return typing.get_type_hints(cls)


def field_at(cls: type, path: str) -> Optional[Tuple[dataclasses.Field, Any]]:
    """(field, type hint) of the dotted ``path`` below dataclass ``cls`` (None when the path
    leaves the typed part, e.g. inside the free-form ``model`` section)."""
    parts = path.split(".")
    for i, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if part not in fields:
            return None
        hint = hints_of(cls)[part]
        if i == len(parts) - 1:
            return fields[part], hint
        sub = dataclass_of(hint)
        if sub is None:
            return None
        cls = sub
    return None


def keys_at(cls: type, path: str) -> Optional[Tuple[str, ...]]:
    """The keys the dataclass at dotted ``path`` below ``cls`` declares ("" = ``cls``)."""
    for part in [p for p in path.split(".") if p]:
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if part not in fields:
            return None
        sub = dataclass_of(hints_of(cls)[part])
        if sub is None:
            return None
        cls = sub
    return tuple(f.name for f in dataclasses.fields(cls))


def _shown(value: Any) -> str:
    return f"a mapping {dict(value)!r}" if isinstance(value, Mapping) else repr(value)


def bad_value(key: str, spec: Spec, value: Any) -> ConfigError:
    return ConfigError(f"{key}: expected {spec.expected}, got {_shown(value)}")


# -- the validator -----------------------------------------------------------------------
def _value(node, key: str) -> Any:
    """``node[key]`` resolved and plain; ``MISSING`` when it cannot be resolved here (a
    ``${hydra:...}`` outside a Hydra run) or is required and unset (left to the caller)."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(node, DictConfig):
        if OmegaConf.is_missing(node, key):
            return MISSING
        try:
            v = node[key]
        except Exception:  # an interpolation that does not resolve outside a Hydra run
            return MISSING
        if isinstance(v, (DictConfig, ListConfig)):
            try:
                return OmegaConf.to_container(v, resolve=True)
            except Exception:
                return MISSING
        return v
    return node.get(key, MISSING) if isinstance(node, Mapping) else MISSING


def _own_type(node, key: str) -> Optional[type]:
    from omegaconf import DictConfig, OmegaConf

    if not isinstance(node, DictConfig) or OmegaConf.is_missing(node, key):
        return None
    try:
        child = node._get_node(key)
    except Exception:
        return None
    if isinstance(child, DictConfig) and not child._is_none() and not child._is_interpolation():
        t = OmegaConf.get_type(child)
        return t if dataclasses.is_dataclass(t) else None
    return None


def check_node(node, cls: Type, prefix: str = "") -> None:
    """Raise :class:`ConfigError` for the first key of ``node`` (a composed section, or a
    plain dict) that ``cls`` does not declare, or whose value does not fit its field."""
    from omegaconf import DictConfig

    declared = {f.name: f for f in dataclasses.fields(cls)}
    hints = hints_of(cls)
    extra = getattr(cls, "_extra_", None)  # a dataclass open to entries of the user's own that hold this key
    for key in list(node.keys()):
        if prefix == "" and key == "hydra":
            continue
        if extra is not None and key not in declared:
            child = node[key]
            if child is None or (hasattr(child, "keys") and extra in child):
                continue
            if nearest(f"{prefix}{key}", [prefix + k for k in declared]) is not None:  # a misspelt one
                raise ConfigError(unknown_key(f"{prefix}{key}", [prefix + k for k in declared]))
            raise ConfigError(f"{prefix}{key}: expected a mapping with {extra!r} (an entry of your own) or one of "
                              f"{', '.join(declared)}, got {_shown(child)}")
        if key not in declared:
            raise ConfigError(unknown_key(f"{prefix}{key}", [f"{prefix}{k}" for k in declared]))
    for name, f in declared.items():
        if name not in node:
            continue
        full = f"{prefix}{name}"
        sub = dataclass_of(hints[name])
        if sub is not None:
            child = node[name] if isinstance(node, DictConfig) else node.get(name)
            if child is None:
                if not _strip_optional(hints[name])[1]:
                    raise ConfigError(f"{full}: expected a mapping, got None")
                continue
            if not hasattr(child, "keys"):
                raise bad_value(full, MAPPING, child)
            check_node(child, sub, full + ".")
            continue
        own = _own_type(node, name)
        if own is not None:  # an untyped section holding a typed config (data=esd: DataConfig)
            check_node(node[name], own, full + ".")
            continue
        value = _value(node, name)
        if isinstance(value, str) and (value == MISSING or "${" in value):
            continue
        spec = spec_of(f, hints[name])
        if not spec(value):
            raise bad_value(full, spec, value)


__all__ = ["Spec", "setting", "check_node", "spec_of", "field_at", "keys_at", "dataclass_of", "bad_value", "integer",
           "number", "one_of", "list_of", "optional", "BOOL", "STR", "MAPPING", "ANY", "POS_INT", "NONNEG_INT",
           "PROB", "FRACTION", "MODULES", "INTS", "MISSING"]
