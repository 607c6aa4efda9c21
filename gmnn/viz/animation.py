"""A GIF of the stream over time: each frame shows the events of a time slice in x–y,
coloured by class, or by instance id with ``instances`` (matplotlib's FuncAnimation +
PillowWriter)."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Optional

import numpy as np

from gmnn.data.events import UNLABELLED
from gmnn.viz.colors import instance_colors, label_colors, legend_entries
from gmnn.viz.images import prepare, subsample_index


def animate(events, labels=None, sensor_size=None, path="stream.gif", *, num_frames: int = 40,
            frame_us: Optional[int] = None, fps: int = 10, num_classes: Optional[int] = None,
            class_names: Optional[Mapping[int, str]] = None, max_points_per_frame: int = 20_000,
            point_size: float = 3.0, dpi: int = 80, title: str = "", overwrite: bool = True, instances=None) -> Path:
    """Write a GIF of ``events`` coloured by ``labels`` (default: the events' own labels),
    or by ``instances`` (one instance id per event; one colour per id, the same as in the
    other pictures, so an id kept across windows keeps its colour from frame to frame).

    The stream's time span is cut into ``num_frames`` steps; frame ``i`` shows the events
    in ``[t_i, t_i + frame_us)`` (``frame_us`` defaults to the step, so every event appears
    once; longer values leave trails). Returns ``path``.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from gmnn.viz._files import atomic_picture

    if isinstance(num_frames, bool) or int(num_frames) < 1:
        raise ValueError(f"num_frames: expected a positive integer, got {num_frames!r}")
    if isinstance(fps, bool) or int(fps) < 1:
        raise ValueError(f"fps: expected a positive integer, got {fps!r}")
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"{path}: expected a file name ending in .gif, got {path.suffix or '(no suffix)'!r}")
    ev, lab, truth, (w, h) = prepare(events, labels, None, sensor_size)
    if lab is None:  # no labels given: colour by the events' own labels (if any)
        lab = truth
    if lab is None:
        lab = np.full(ev.shape[0], UNLABELLED, np.int64)
    if ev.shape[0] == 0:
        raise ValueError("events: nothing to animate (no events)")
    if instances is not None:
        lab = np.asarray(instances).astype(np.int64, copy=False)
        if lab.shape != (ev.shape[0],):
            raise ValueError(f"instances: expected one id per event ({ev.shape[0]}), got shape {lab.shape}")
    t = ev["t"].astype(np.int64)
    t_lo, t_hi = int(t[0]), int(t[-1]) + 1
    step = max(1, -(-(t_hi - t_lo) // int(num_frames)))
    frame_us = step if frame_us is None else int(frame_us)
    if frame_us <= 0:
        raise ValueError(f"frame_us: expected a positive duration in µs, got {frame_us!r}")
    nc = max(1, int(num_classes or int(lab.max()) + 1))
    starts = t_lo + step * np.arange(int(num_frames), dtype=np.int64)
    i0 = np.searchsorted(t, starts, side="left")
    i1 = np.searchsorted(t, starts + frame_us, side="left")

    fig = Figure(figsize=(max(3.0, 4.2 * w / h), 4.4), dpi=dpi, layout="constrained")
    ax = fig.subplots()
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    scat = ax.scatter([], [], s=point_size, marker="o", linewidths=0)
    handles = [] if instances is not None else [
        Line2D([], [], marker="o", linestyle="", markersize=5, markerfacecolor=rgb, markeredgewidth=0, label=text)
        for text, rgb in legend_entries(lab, class_names, nc)]
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=min(5, len(handles)), fontsize=6, frameon=False)

    def draw(i):
        a, b = int(i0[i]), int(i1[i])
        sel = a + subsample_index(b - a, max_points_per_frame)
        order = sel[np.argsort(lab[sel] > 0, kind="stable")]  # objects on top of background
        scat.set_offsets(np.stack([ev["x"][order], ev["y"][order]], axis=1).astype(np.float64).reshape(-1, 2))
        scat.set_facecolors(label_colors(lab[order], nc) if instances is None else instance_colors(lab[order]))
        ax.set_title(f"{title + ': ' if title else ''}t = {(starts[i] - t_lo) / 1000:.1f} ms, {b - a} events",
                     fontsize=8)
        return (scat,)

    anim = FuncAnimation(fig, draw, frames=int(num_frames), blit=False, repeat=False)
    with atomic_picture(path, (".gif",), overwrite=overwrite) as tmp:
        anim.save(str(tmp), writer=PillowWriter(fps=int(fps)), dpi=dpi)
    return path


__all__ = ["animate"]
