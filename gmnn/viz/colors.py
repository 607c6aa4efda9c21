"""One class palette and the class names for every picture.

Class 0 (background) is light grey so that objects stand out; unlabelled events (-1)
are a darker grey; object classes take distinct, saturated colours (matplotlib's
tab10 then the saturated half of tab20, without its greys), the same colour for the
same id in every picture.

Instances (:func:`instance_colors`) take a colour from their id alone (golden-ratio hues
over three saturation/brightness steps), so an id that stays the same across the windows of
a stream (:class:`gmnn.instances.IdTracker`) keeps its colour in every picture, and
consecutive ids differ clearly; id 0 (no instance: background, unassigned) is the
background grey.
"""

from __future__ import annotations

from typing import Any, Dict, Iterable, List, Mapping, Optional, Tuple

import numpy as np

BACKGROUND_RGB = (0.78, 0.78, 0.78)
UNLABELLED_RGB = (0.35, 0.35, 0.35)

# tab10 without its grey (index 7), then tab20's light shades without grey: 18 object colours
_OBJECT_HEX = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf",
    "#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#dbdb8d", "#9edae5",
)


def _hex_to_rgb(h: str) -> Tuple[float, float, float]:
    return tuple(int(h[i:i + 2], 16) / 255.0 for i in (1, 3, 5))


def palette(num_classes: int) -> np.ndarray:
    """RGB colours [num_classes, 3] in [0, 1]: 0 background grey, 1.. distinct colours
    (cycling after 18 object classes)."""
    if isinstance(num_classes, bool) or int(num_classes) < 1:
        raise ValueError(f"num_classes: expected a positive integer, got {num_classes!r}")
    cols = [BACKGROUND_RGB] + [_hex_to_rgb(_OBJECT_HEX[(i - 1) % len(_OBJECT_HEX)]) for i in range(1, int(num_classes))]
    return np.asarray(cols, dtype=np.float64)


def label_colors(labels, num_classes: int) -> np.ndarray:
    """RGB [n, 3] for class ids ``labels`` (-1 unlabelled grey; ids >= num_classes cycle)."""
    lab = np.asarray(labels, dtype=np.int64)
    pal = palette(max(1, int(num_classes), int(lab.max()) + 1 if lab.size else 1))
    out = np.empty((lab.shape[0], 3), dtype=np.float64)
    neg = lab < 0
    out[neg] = UNLABELLED_RGB
    out[~neg] = pal[lab[~neg]]
    return out


_GOLDEN = 0.6180339887498949
# (saturation, value) steps: neighbouring ids differ in hue by 0.382 turns and in this step
_INSTANCE_SV = ((0.85, 0.90), (0.65, 0.70), (1.00, 0.55))


def instance_rgb(instance_id: int) -> Tuple[float, float, float]:
    """The colour of instance ``instance_id`` (>= 1), from the id alone: the same in every
    picture and every window of a stream."""
    import colorsys

    k = int(instance_id)
    if k < 1:
        raise ValueError(f"instance_id: expected an id >= 1 (0 = no instance), got {instance_id!r}")
    s, v = _INSTANCE_SV[(k - 1) % len(_INSTANCE_SV)]
    return colorsys.hsv_to_rgb(((k - 1) * _GOLDEN) % 1.0, s, v)


def instance_colors(ids) -> np.ndarray:
    """RGB [n, 3] for instance ids ``ids``: :func:`instance_rgb` per id >= 1, the background
    grey for 0 (no instance) and the unlabelled grey for negative ids."""
    ids = np.asarray(ids, dtype=np.int64).ravel()
    out = np.empty((ids.shape[0], 3), dtype=np.float64)
    out[ids == 0] = BACKGROUND_RGB
    out[ids < 0] = UNLABELLED_RGB
    uniq, inv = np.unique(ids, return_inverse=True)
    pos = uniq > 0
    if pos.any():
        table = np.zeros((uniq.size, 3))
        table[pos] = [instance_rgb(k) for k in uniq[pos]]
        sel = ids > 0
        out[sel] = table[inv.reshape(-1)[sel]]
    return out


def class_names(num_classes: int, data_config: Optional[Mapping[str, Any]] = None) -> Dict[int, str]:
    """Class id -> name for legends and outputs.

    Class-agnostic models: background / object. Otherwise background for 0, the data
    source's object names (:data:`gmnn.data.sources.SOURCES`; the synthetic object types,
    or ESD's 1-10 known + 11-15 unknown objects, which share those slots; another source's
    as ESD's) for ids 1-15, and ``class <id>`` beyond.
    """
    n = int(num_classes)
    dc = dict(data_config or {})
    if dc.get("class_agnostic") or n == 2:
        return {0: "background", 1: "object"}
    from gmnn.data.sources import SOURCES

    source = str(dc.get("source", "synthetic")).lower()
    names: Dict[int, str] = {0: "background"}
    # the source's own names (synthetic: its object types; ESD: known 1-10, unknown 11-15)
    known = (SOURCES.get(source) if source in SOURCES else SOURCES.get("esd")).object_names()
    for i in range(1, n):
        names[i] = known.get(i, f"class {i}")
    return names


def legend_entries(labels: Iterable[int], names: Optional[Mapping[int, str]], num_classes: int) -> List[Tuple[str, tuple]]:
    """``(text, rgb)`` for each class present in ``labels``, in id order (unlabelled last)."""
    present = sorted({int(v) for v in np.unique(np.asarray(list(labels) if not isinstance(labels, np.ndarray) else labels))})
    pal = palette(max(1, int(num_classes), (present[-1] + 1) if present else 1))
    names = dict(names or {})
    out = []
    for c in present:
        if c < 0:
            continue
        out.append((f"{c}: {names.get(c, f'class {c}')}", tuple(pal[c])))
    if present and present[0] < 0:
        out.append(("unlabelled", UNLABELLED_RGB))
    return out


def to_hex(rgb) -> str:
    r, g, b = (int(round(float(v) * 255)) for v in rgb[:3])
    return f"#{r:02x}{g:02x}{b:02x}"


__all__ = ["palette", "label_colors", "instance_rgb", "instance_colors", "class_names", "legend_entries", "to_hex", "BACKGROUND_RGB", "UNLABELLED_RGB"]
