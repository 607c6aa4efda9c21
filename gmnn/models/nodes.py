"""The building rule of a model's parts (docs/overview.md, "Building a part").

A part is a node ``{name: <registered name>, ...its own arguments}`` (a bare string is a
node without arguments; a null argument is passed as None, as the flat layout did). :func:`build` builds
it with ONE registry call, ``registry.get(name)(*structural, **fixed, **context, **own)``:

* ``structural`` (positional) and ``fixed`` (keywords): what the parent knows and the node
  cannot set (channels, levels, the input width);
* ``own``: the node's keys, each checked against the entry's signature: an unknown key is
  a :class:`~gmnn.config.ConfigError` naming its full path (``model.backbone.mixer.inter_kk``)
  and the nearest valid key;
* ``context``: values the parent shares with all its parts (``weights``, ``share_planes``,
  ``norm``, ...), passed to an entry only when its signature names them (or takes
  ``**kwargs``), so no constructor needs ``**unused`` to swallow what is not its own; a
  node key of the same name wins.

The path of the node being built is kept in a context variable, so a nested part's error
names its full key without every constructor passing its path on. An error raised by a
constructor's own checks (``ValueError``, ``TypeError``) becomes a one-line ConfigError
prefixed by the path of the innermost node that raised it.
"""

from __future__ import annotations

import contextlib
import contextvars
import difflib
import inspect
from collections.abc import Mapping
from typing import Any, Callable, Dict, Iterator, Optional, Sequence, Tuple

from gmnn.registry import Registry, RegistryError
from gmnn.config.errors import ConfigError

_PATH: contextvars.ContextVar = contextvars.ContextVar("gmnn_model_node", default="model")

# Nodes of a model config that a layer above the models builds (the training's losses,
# ``loss`` and ``instance_loss``): that layer registers a checker ``fn(node, path, model_cfg)``
# here when it is imported, so a model config is checked whole wherever it is built.
EXTERNAL_NODES: Dict[str, Callable[[Any, str, Mapping], None]] = {}


def here(key: str = "") -> str:
    """The full path of ``key`` under the node being built (``model.backbone`` + ``mixer``)."""
    return f"{_PATH.get()}.{key}" if key else _PATH.get()


@contextlib.contextmanager
def at(path: str) -> Iterator[None]:
    """Build under ``path`` (a full key path such as ``model``)."""
    token = _PATH.set(path)
    try:
        yield
    finally:
        _PATH.reset(token)


def nearest(key: str, choices: Sequence[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``choices`` (difflib), else ``""``."""
    near = difflib.get_close_matches(key, list(choices), n=1, cutoff=0.6)
    return f"; did you mean {near[0]!r}?" if near else ""


def parameters(entry: Any) -> Tuple[list, bool]:
    """(parameter names in order, whether it takes ``**kwargs``) of a class or function."""
    try:
        params = inspect.signature(entry).parameters
    except (TypeError, ValueError):  # a builtin without a signature: takes anything
        return [], True
    names = [p for p, v in params.items() if v.kind not in (v.VAR_POSITIONAL, v.VAR_KEYWORD)]
    return names, any(v.kind is v.VAR_KEYWORD for v in params.values())


def split(registry: Registry, node: Any, where: str) -> Tuple[str, Dict[str, Any]]:
    """``(name, own arguments)`` of a node."""
    if isinstance(node, str) and node:
        return node, {}
    if not isinstance(node, Mapping) or not isinstance(node.get("name"), str) or not node.get("name"):
        raise ConfigError(f"{where}: expected a {registry.kind} node {{name: <one of {', '.join(registry.names())}>, "
                          f"...its arguments}}, got {node!r}")
    return str(node["name"]), {str(k): v for k, v in node.items() if k != "name"}


def lookup(registry: Registry, name: str, where: str) -> Any:
    try:
        return registry.get(name)
    except RegistryError as exc:
        raise ConfigError(f"{where}.name: {exc}{nearest(name, registry.names())}") from None


def check_keys(entry: Any, keys, where: str, taken: Sequence[str] = (), what: str = "") -> None:
    """ConfigError for the first of ``keys`` that ``entry``'s signature does not take
    (``taken``: the parameters its parent passes itself)."""
    names, var_kw = parameters(entry)
    if var_kw:
        return
    accepted = sorted(set(names) - set(taken) - {"self"})
    for key in sorted(keys):
        if key not in accepted:
            owner = f" of {what}" if what else ""
            raise ConfigError(f"{where}.{key}: unknown key{owner}{nearest(key, accepted)} "
                              f"(its keys: {', '.join(accepted) or 'none'})")


def offered(entry: Any, context: Optional[Mapping[str, Any]], own: Mapping[str, Any], taken: Sequence[str]) -> Dict[str, Any]:
    """The shared ``context`` values that ``entry`` names in its signature and the node does not set."""
    if not context:
        return {}
    names, var_kw = parameters(entry)
    return {k: v for k, v in context.items() if k not in own and k not in taken and (var_kw or k in names)}


def build(registry: Registry, key: str, node: Any, *structural: Any, context: Optional[Mapping[str, Any]] = None,
          **fixed: Any) -> Any:
    """Build the node at ``key`` (relative to the node being built) from ``registry``."""
    where = here(key)
    name, own = split(registry, node, where)
    entry = lookup(registry, name, where)
    names, _ = parameters(entry)
    taken = list(names[:len(structural)]) + list(fixed)
    check_keys(entry, own, where, taken, f"{registry.kind} {name!r}")
    with at(where):
        return construct(entry, where, *structural, **fixed, **offered(entry, context, own, taken), **own)


def construct(factory: Callable, where: str, *args: Any, **kwargs: Any) -> Any:
    """``factory(*args, **kwargs)``; its own ValueError / TypeError as a ConfigError naming ``where``."""
    try:
        return factory(*args, **kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"{where}: {msg}") from exc


def merge(base: Any, override: Any) -> Any:
    """``override`` over ``base``, node by node: a mapping updates a mapping key by key,
    except that a node naming another part (a different ``name``) replaces it whole (its
    arguments are another entry's); anything else replaces."""
    if isinstance(base, str) and isinstance(override, Mapping):
        base = {"name": base}  # a bare name is a node without arguments
    if not isinstance(base, Mapping) or not isinstance(override, Mapping):
        return override
    if "name" in override and "name" in base and override["name"] != base["name"]:
        return dict(override)
    out = dict(base)
    for k, v in override.items():
        out[k] = merge(base[k], v) if k in base else v
    return out


def skeleton(entry: Any) -> Dict[str, Any]:
    """The part names ``entry`` builds by default, as nodes: ``{key: {name: <its signature
    default>, ...that part's own skeleton}}`` for each key of its ``NODES`` (key -> registry),
    e.g. SegmentationNet's ``{backbone: {name: unet, mixer: {name: ccm}, ...}, head: {name: linear}}``.
    A variant and its overrides merge over it, so a node given without a name (``up:
    {weights: ...}``) updates the default part."""
    out: Dict[str, Any] = {}
    try:
        params = inspect.signature(entry).parameters
    except (TypeError, ValueError):
        return out
    for key, registry in getattr(entry, "NODES", {}).items():
        default = params[key].default if key in params else None
        if isinstance(default, str) and default in registry:
            out[key] = {"name": default, **skeleton(registry.get(default))}
    return out


def check_external(cfg: Mapping[str, Any]) -> None:
    """Run the registered checkers of the nodes built above the models layer (the losses)."""
    for key, check in EXTERNAL_NODES.items():
        if cfg.get(key) is not None:
            check(cfg[key], here(key), cfg)


__all__ = ["build", "construct", "merge", "skeleton", "split", "lookup", "check_keys", "nearest", "here", "at", "parameters",
           "EXTERNAL_NODES", "check_external"]
