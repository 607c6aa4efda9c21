"""The recording conditions the report breaks results down by, and their sort order.

Shared by the report's tables (:mod:`gmnn.evaluation.report`) and its plots
(:mod:`gmnn.evaluation.plots`), which import it rather than each other.
"""

from __future__ import annotations

FACTOR_TITLES = {
    "n_objects": "number of objects",
    "lighting": "lighting",
    "motion": "motion",
    "speed": "speed",
    "height_cm": "camera height (cm)",
}


def natural_key(v: str):
    """Numbers in numeric order, then words alphabetically ("2" < "10" < "dark")."""
    try:
        return (0, float(v), "")
    except ValueError:
        return (1, 0.0, v)


__all__ = ["FACTOR_TITLES", "natural_key"]
