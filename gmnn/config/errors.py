"""A config mistake as one line: :class:`ConfigError` and the nearest valid key
(:func:`nearest`); :mod:`gmnn.config.composition` turns Hydra's composition errors into
that line, so every entry point says the same thing and exits 2.

``data.nmax: unknown key; did you mean data.n_max?`` ·
``data.n_max: expected an integer >= 1, got 'abc'`` ·
``model: no config 'unknown_net'; known: ess, evsegnet, gmnn, ...``
"""

from __future__ import annotations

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


__all__ = ["ConfigError", "nearest", "unknown_key", "one_line"]
