"""Named registries of interchangeable implementations (operators, backends, mixers).

One :class:`Registry` per kind of thing. Implementations register with a decorator
and a name; configs then refer to them by that name. Two rules make mistakes cheap:

* a duplicate name raises and says where the first registration came from;
* an unknown name raises, lists the known names and, for an optional backend that
  failed to import, shows the import error that kept it out.
"""

from __future__ import annotations

import inspect
from typing import Any, Dict, Iterator, List, Optional, Tuple, TypeVar

T = TypeVar("T")


class RegistryError(KeyError):
    """A lookup or registration in a :class:`Registry` failed."""

    def __str__(self) -> str:  # KeyError quotes its message; we want it readable.
        return str(self.args[0]) if self.args else ""


def _caller_location(depth: int) -> str:
    frame = inspect.stack()[depth]
    return f"{frame.filename}:{frame.lineno}"


class Registry:
    """A mapping from names to objects of one kind.

    >>> KNN = Registry("knn")
    >>> @KNN.register("brute")
    ... def brute(query, source, k): ...
    >>> KNN.get("brute") is brute
    True
    """

    def __init__(self, kind: str):
        self.kind = kind
        self._items: Dict[str, Any] = {}
        self._origins: Dict[str, str] = {}
        self._unavailable: Dict[str, str] = {}

    # -- registration -----------------------------------------------------------
    def register(self, name: str, obj: Any = None, *, force: bool = False):
        """Register ``obj`` under ``name``; usable as ``@registry.register("name")``.

        ``force=True`` replaces an existing entry (for tests and deliberate overrides).
        """
        if not isinstance(name, str) or not name:
            raise ValueError(f"{self.kind} registry: name must be a non-empty string, got {name!r}")

        def _do(o: T) -> T:
            origin = _origin_of(o)
            if name in self._items and not force:
                raise RegistryError(
                    f"{self.kind} registry: name {name!r} is already registered "
                    f"(first registered by {self._origins[name]}); the second one "
                    f"comes from {origin}. Pick another name or pass force=True."
                )
            self._items[name] = o
            self._origins[name] = origin
            self._unavailable.pop(name, None)
            return o

        if obj is not None:
            return _do(obj)
        return _do

    def register_unavailable(self, name: str, reason: str) -> None:
        """Record that optional ``name`` could not be loaded, and why (shown on lookup)."""
        if name not in self._items:
            self._unavailable[name] = reason

    def unregister(self, name: str) -> None:
        self._items.pop(name, None)
        self._origins.pop(name, None)

    # -- lookup -----------------------------------------------------------------
    def get(self, name: str) -> Any:
        try:
            return self._items[name]
        except (KeyError, TypeError):
            pass
        known = ", ".join(sorted(self._items)) or "(none)"
        msg = f"unknown {self.kind} {name!r}; registered {self.kind} names: {known}"
        if name in self._unavailable:
            msg += f". {name!r} is an optional backend that is not available: {self._unavailable[name]}"
        elif self._unavailable:
            missing = ", ".join(f"{n} ({r})" for n, r in sorted(self._unavailable.items()))
            msg += f"; unavailable optional ones: {missing}"
        raise RegistryError(msg)

    def build(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """Look up ``name`` and call it with the given arguments.

        A failure inside the constructor is re-raised naming what failed to build.
        """
        factory = self.get(name)
        try:
            return factory(*args, **kwargs)
        except Exception as exc:  # re-raise with context, same type where possible
            raise type(exc)(f"building {self.kind} {name!r} ({self._origins[name]}) failed: {exc}") from exc

    # -- the building rule: a config node {name: <registered name>, ...its arguments} --------
    def split_node(self, node: Any, what: Optional[str] = None) -> Tuple[str, Dict[str, Any]]:
        """``(name, arguments)`` of a config node ``{name: ..., **arguments}`` (a bare string
        is a node without arguments); arguments set to null are dropped, so a config may
        list an option another entry does not take. ``what`` names the config key in errors."""
        what = what or self.kind
        if isinstance(node, str):
            return node, {}
        if not hasattr(node, "items") or "name" not in node:
            raise ValueError(f"{what}: expected a mapping with a 'name' key (a registered {self.kind} name), got {node!r}")
        args = {str(k): v for k, v in node.items() if k != "name" and v is not None}
        return str(node["name"]), args

    def check_arguments(self, name: str, args: Dict[str, Any], what: Optional[str] = None,
                        skip: Tuple[str, ...] = ()) -> None:
        """Raise ValueError when ``name`` is unknown or its signature does not take ``args``
        (``skip``: the parameters the caller passes itself, e.g. an optimiser's ``params``)."""
        what = what or self.kind
        entry = self.get(name)
        try:
            params = inspect.signature(entry).parameters
        except (TypeError, ValueError):  # a builtin without a signature: nothing to check
            return
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            return
        accepted = sorted(p for p in params if p not in ("self", *skip))
        unknown = sorted(set(args) - set(accepted))
        if unknown:
            raise ValueError(f"{what}: unknown option(s) {unknown} not accepted by {name!r}; accepted: {accepted}")

    def build_node(self, node: Any, *args: Any, what: Optional[str] = None, **fixed: Any) -> Any:
        """Build a config node: ``registry.get(node.name)(*args, **fixed, **node's arguments)``."""
        name, kwargs = self.split_node(node, what)
        self.check_arguments(name, kwargs, what, skip=tuple(fixed))
        return self.build(name, *args, **fixed, **kwargs)

    def origin(self, name: str) -> str:
        self.get(name)
        return self._origins[name]

    def names(self) -> List[str]:
        return sorted(self._items)

    def unavailable(self) -> Dict[str, str]:
        return dict(self._unavailable)

    def items(self) -> Iterator[Tuple[str, Any]]:
        return iter(sorted(self._items.items()))

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, names={self.names()})"


def _origin_of(obj: Any) -> str:
    """Where ``obj`` was defined, as ``module.qualname (file:line)``; best effort."""
    module = getattr(obj, "__module__", None) or "?"
    qual = getattr(obj, "__qualname__", None) or type(obj).__name__
    try:
        src = inspect.getsourcefile(obj) or "?"
        line = inspect.getsourcelines(obj)[1]
        return f"{module}.{qual} ({src}:{line})"
    except (TypeError, OSError):
        return f"{module}.{qual}"


def import_user_modules(modules: Optional[List[str]]) -> None:
    """Import the modules a config names (``plugins: [my_pkg.my_mixer]``) so that
    their ``@register`` decorators run before anything is built."""
    import importlib

    for mod in modules or []:
        try:
            importlib.import_module(mod)
        except ImportError as exc:
            raise ImportError(f"plugin module {mod!r} listed in the config could not be imported: {exc}") from exc


# The classes a checkpoint may build (gmnn.training.checkpoint): registration is the
# allow-list. gmnn registers its model variants and its data module; a plugin module
# registers its own (``MODELS.register("my_net", MyNet)``) and is named in ``plugins``.
MODELS = Registry("model")
DATA_MODULES = Registry("data module")


__all__ = ["Registry", "RegistryError", "import_user_modules", "MODELS", "DATA_MODULES"]

