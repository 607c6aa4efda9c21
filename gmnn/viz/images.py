"""PNG pictures of events coloured by class: x–y and x–t projections, prediction beside truth.

Everything draws on :class:`matplotlib.figure.Figure` objects with the Agg canvas,
never through pyplot, so plotting works headless and touches no global state.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Optional, Sequence, Tuple

import numpy as np

from gmnn.data.events import DAVIS346, UNLABELLED, EventStream
from gmnn.data.formats import as_event_packet
from gmnn.viz.colors import instance_colors, label_colors, legend_entries


def _events_and_size(events, sensor_size) -> Tuple[np.ndarray, Tuple[int, int]]:
    if isinstance(events, EventStream):
        return events.events, tuple(sensor_size or events.sensor_size)
    return as_event_packet(events, "events"), tuple(sensor_size or DAVIS346)


def _labels_of(labels, n: int, name: str) -> Optional[np.ndarray]:
    if labels is None:
        return None
    if hasattr(labels, "labels") and not isinstance(labels, np.ndarray):  # a Prediction
        labels = labels.labels
    lab = np.asarray(labels).astype(np.int64, copy=False)
    if lab.shape != (n,):
        raise ValueError(f"{name}: expected one label per event ({n}), got shape {lab.shape}")
    return lab


def _instances_of(instances, pred, n: int, name: str) -> Optional[np.ndarray]:
    if instances is None and pred is not None and getattr(pred, "instances", None) is not None \
            and not isinstance(pred, np.ndarray):  # a Prediction carries its own ids
        instances = pred.instances
    return _labels_of(instances, n, name)


def _truth_of(given, from_events, n: int, name: str) -> Optional[np.ndarray]:
    """``None``: ``from_events()`` (the events' own column, or None); ``False``: none; else ``given``, checked."""
    if given is None:
        return from_events()
    if given is False:
        return None
    return _labels_of(given, n, name)


def prepare_instances(events, pred=None, instances=None, truth_instances=None, sensor_size=None, t_range_us=None):
    """Predicted and true instance ids per event (None where absent) restricted to
    ``t_range_us``: ``instances`` default to a Prediction's own ids; ``truth_instances=None``
    takes the events' instance column when predicted ids are shown and any event has one;
    False shows none."""
    ev, _ = _events_and_size(events, sensor_size)
    n = ev.shape[0]
    inst = _instances_of(instances, pred, n, "instances")
    def events_ids():  # shown beside predicted ids only, and only when some event has one
        has = inst is not None and "instance" in (ev.dtype.names or ()) and n and bool((ev["instance"] > 0).any())
        return ev["instance"].astype(np.int64) if has else None

    truth_instances = _truth_of(truth_instances, events_ids, n, "truth_instances")
    sel = time_selection(ev, t_range_us)
    if sel is not None:
        inst = None if inst is None else inst[sel]
        truth_instances = None if truth_instances is None else truth_instances[sel]
    return inst, truth_instances


def prepare(events, pred=None, truth=None, sensor_size=None, t_range_us=None):
    """Events, predicted and true labels (None where absent) restricted to ``t_range_us``
    (``[start, end)``); ``truth=None`` takes the events' labels when any are set,
    ``truth=False`` shows none. Returns ``(events, pred, truth, sensor_size)``."""
    ev, size = _events_and_size(events, sensor_size)
    n = ev.shape[0]
    pred = _labels_of(pred, n, "pred")
    truth = _truth_of(truth, lambda: ev["label"].astype(np.int64) if n and bool((ev["label"] != UNLABELLED).any()) else None,
                      n, "truth")
    sel = time_selection(ev, t_range_us)
    if sel is not None:
        ev = ev[sel]
        pred = None if pred is None else pred[sel]
        truth = None if truth is None else truth[sel]
    return ev, pred, truth, size


def time_selection(ev: np.ndarray, t_range_us) -> Optional[np.ndarray]:
    """The mask of the events in ``t_range_us`` (``[start, end)``); None for all."""
    if t_range_us is None:
        return None
    lo, hi = (int(v) for v in t_range_us)
    if hi <= lo:
        raise ValueError(f"t_range_us: expected (start, end) with end > start, got {t_range_us!r}")
    return (ev["t"] >= lo) & (ev["t"] < hi)


def subsample_index(n: int, max_points: Optional[int]) -> np.ndarray:
    """Indices of at most ``max_points`` of ``n`` items, evenly spread and in order."""
    if max_points is None or n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, int(max_points)).astype(np.int64))


def _draw_order(lab: np.ndarray) -> np.ndarray:
    # background and unlabelled first, so object events are drawn on top of them
    return np.argsort(lab > 0, kind="stable")


def _scatter(ax, u, v, colours, lab, size):
    order = _draw_order(lab)
    ax.scatter(u[order], v[order], c=colours[order], s=size, marker="o", linewidths=0, rasterized=True)


def plot_window(events, pred=None, truth=None, sensor_size=None, path=None, *, num_classes: Optional[int] = None,
                class_names: Optional[Mapping[int, str]] = None, title: Optional[str] = None,
                t_range_us: Optional[Sequence[int]] = None, max_points: Optional[int] = 200_000,
                point_size: float = 2.5, dpi: int = 110, overwrite: bool = True, instances=None, truth_instances=None):
    """Events coloured by predicted class (and by truth where labels exist, beside it), each
    as an x–y image and an x–t projection; with instance ids, a row per instance colouring
    below its class row (:func:`gmnn.viz.colors.instance_colors`: one colour per id).

    ``events``: EventStream or structured array; ``pred``/``truth``: one label per event
    (``truth`` defaults to the events' own labels); ``instances``/``truth_instances``: one
    instance id per event (``instances`` defaults to a Prediction's own ids;
    ``truth_instances`` to the events' instance column where predicted ids are shown and
    ``truth`` is not False; False: none); ``t_range_us``: the window to show. Returns the Figure, or
    writes a PNG to ``path`` (atomically) and returns the path.
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    inst, t_inst = prepare_instances(events, pred, instances, truth_instances, sensor_size, t_range_us)
    if truth is False and truth_instances is None:
        t_inst = None  # no truth asked for: neither its classes nor its instances
    ev, pred, truth, (w, h) = prepare(events, pred, truth, sensor_size, t_range_us)
    rows = [(name, lab, kind) for name, lab, kind in (("predicted", pred, "class"), ("predicted instances", inst, "instance"),
                                                      ("ground truth", truth, "class"), ("true instances", t_inst, "instance"))
            if lab is not None]
    if not any(kind == "class" for _, _, kind in rows):
        rows = [("events (no labels)", np.full(ev.shape[0], UNLABELLED, np.int64), "class")] + rows
    n_all = ev.shape[0]
    idx = subsample_index(n_all, max_points)
    ev = ev[idx]
    rows = [(name, lab[idx], kind) for name, lab, kind in rows]
    present = np.concatenate([lab for _, lab, kind in rows if kind == "class"]) if ev.shape[0] else np.zeros(0, np.int64)
    nc = max(1, int(num_classes or (int(present.max()) + 1 if present.size else 1)))
    t_ms = (ev["t"].astype(np.float64)) / 1000.0

    fig = Figure(figsize=(10.5, 3.3 * len(rows) + 0.6), dpi=dpi, layout="constrained")
    axes = fig.subplots(len(rows), 2, squeeze=False, gridspec_kw={"width_ratios": [w / h, 1.6]})
    for r, (name, lab, kind) in enumerate(rows):
        ax_xy, ax_xt = axes[r]
        colours = label_colors(lab, nc) if kind == "class" else instance_colors(lab)
        if kind == "instance":
            name = f"{name} ({np.unique(lab[lab > 0]).size})"
        _scatter(ax_xy, ev["x"], ev["y"], colours, lab, point_size)
        ax_xy.set_xlim(-0.5, w - 0.5)
        ax_xy.set_ylim(h - 0.5, -0.5)  # image convention: y down
        ax_xy.set_aspect("equal")
        ax_xy.set_title(f"{name}: x–y", fontsize=9)
        ax_xy.set_xlabel("x [px]", fontsize=8)
        ax_xy.set_ylabel("y [px]", fontsize=8)
        _scatter(ax_xt, t_ms, ev["x"], colours, lab, point_size)
        ax_xt.set_ylim(-0.5, w - 0.5)
        ax_xt.set_title(f"{name}: x–t", fontsize=9)
        ax_xt.set_xlabel("t [ms]", fontsize=8)
        ax_xt.set_ylabel("x [px]", fontsize=8)
        for ax in (ax_xy, ax_xt):
            ax.tick_params(labelsize=7)
    handles = [Line2D([], [], marker="o", linestyle="", markersize=6, markerfacecolor=rgb, markeredgewidth=0, label=text)
               for text, rgb in legend_entries(present, class_names, nc)]
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=min(6, len(handles)), fontsize=7, frameon=False)
    shown = f"{n_all} events" + (f" ({ev.shape[0]} drawn)" if ev.shape[0] < n_all else "")
    fig.suptitle(f"{title}: {shown}" if title else shown, fontsize=10)
    if path is None:
        return fig
    return save_png(fig, path, overwrite=overwrite)


def save_png(fig, path, overwrite: bool = True) -> Path:
    """Write a Figure as PNG via a temp file renamed into place."""
    from gmnn.viz._files import atomic_picture

    path = Path(path)
    with atomic_picture(path, (".png",), overwrite=overwrite) as tmp:
        fig.savefig(tmp, format="png")
    return path


__all__ = ["plot_window", "prepare", "prepare_instances", "time_selection", "subsample_index", "save_png"]
