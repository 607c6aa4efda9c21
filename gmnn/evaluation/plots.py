"""PNG plots of the report (matplotlib, Agg backend: no display needed).

* ``conditions_<split>.png``  mIoU and Acc per value of each recording condition, one
  group of bars per run;
* ``confusion_<run>_<split>.png``  row-normalised confusion matrix (rows = truth);
* ``windows_<run>.png``  a few windows: events at their pixels coloured by ground truth
  (left) and by prediction (right); grey = unlabelled; where the windows carry instance
  ids, two more columns coloured by true and predicted instance (one colour per id,
  :func:`gmnn.viz.colors.instance_colors`; grey = no instance).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import List

import numpy as np

from gmnn.atomic import atomic_output
from gmnn.evaluation.factors import FACTOR_TITLES, natural_key


def _plt():
    from gmnn._optional import require

    mpl = require("matplotlib", "plots in reports")
    mpl.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", s).strip("_") or "run"


def _save(fig, path: Path) -> str:
    try:
        with atomic_output(path, keep_suffix=True) as tmp:
            fig.savefig(tmp, dpi=100)
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return str(path)


def plot_conditions(results, split: str, path: Path):

    factors = [f for f in FACTOR_TITLES if any(f in r.splits.get(split, {}).get("conditions", {}) for r in results)]
    if not factors:
        return None
    plt = _plt()
    fig, axes = plt.subplots(2, len(factors), figsize=(3.2 * len(factors), 5.5), squeeze=False)
    fig.subplots_adjust(hspace=0.45, wspace=0.3)
    width = 0.8 / max(1, len(results))
    for j, f in enumerate(factors):
        values = sorted({v for r in results for v in r.splits.get(split, {}).get("conditions", {}).get(f, {})}, key=natural_key)
        x = np.arange(len(values))
        for row, metric in enumerate(("miou", "acc")):
            ax = axes[row, j]
            for i, r in enumerate(results):
                d = r.splits.get(split, {}).get("conditions", {}).get(f, {})
                h = [100 * (d.get(v, {}).get(metric) or 0.0) for v in values]
                ax.bar(x + i * width - 0.4 + width / 2, h, width, label=r.name)
            ax.set_xticks(x, values, rotation=30, fontsize=8)
            ax.set_ylim(0, 100)
            ax.set_title(f"{FACTOR_TITLES[f]}", fontsize=9)
            if j == 0:
                ax.set_ylabel({"miou": "mIoU (%)", "acc": "Acc (%)"}[metric])
    axes[0, -1].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{split} objects: per recording condition")
    return _save(fig, path)


def plot_confusion(confmat, title: str, path: Path):
    plt = _plt()
    cm = np.asarray(confmat, dtype=np.float64)
    rows = cm.sum(axis=1, keepdims=True)
    norm = np.divide(cm, rows, out=np.zeros_like(cm), where=rows > 0)
    n = cm.shape[0]
    fig, ax = plt.subplots(figsize=(0.38 * n + 2.5, 0.38 * n + 2), constrained_layout=True)
    im = ax.imshow(norm, vmin=0, vmax=1, cmap="Blues")
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class")
    ax.set_xticks(range(n))
    ax.set_yticks(range(n))
    ax.tick_params(labelsize=7)
    for i in range(n):
        for j in range(n):
            if norm[i, j] >= 0.01:
                ax.text(j, i, f"{100 * norm[i, j]:.0f}", ha="center", va="center", fontsize=6, color="white" if norm[i, j] > 0.5 else "black")
    fig.colorbar(im, ax=ax, fraction=0.046, label="share of the true class's events")
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def class_colours(n_classes: int) -> np.ndarray:
    """RGBA per class: background dark grey, objects saturated hues spread by the golden
    ratio (neighbouring class ids get distant hues); no greys, which mean "unlabelled"."""
    import matplotlib.colors as mcolors

    out = np.zeros((max(n_classes, 1), 4))
    out[0] = (0.15, 0.15, 0.15, 1.0)
    for k in range(1, n_classes):
        hue = (0.07 + 0.618034 * (k - 1)) % 1.0
        out[k, :3] = mcolors.hsv_to_rgb((hue, 0.85, 0.9 if k % 2 else 0.7))
        out[k, 3] = 1.0
    return out


def _colours(labels: np.ndarray, n_classes: int):
    col = class_colours(n_classes)
    out = np.tile(np.array([[0.8, 0.8, 0.8, 1.0]]), (labels.shape[0], 1))  # unlabelled: light grey
    ok = (labels >= 0) & (labels < len(col))
    out[ok] = col[labels[ok]]
    return out


def plot_windows(run, path: Path):
    if not run.samples:
        return None
    plt = _plt()
    from gmnn.viz.colors import instance_colors

    n = len(run.samples)
    cols = [("y", "ground truth"), ("pred", "prediction")]
    if all("pred_instance" in s for s in run.samples):
        cols += [("instance", "true instances"), ("pred_instance", "predicted instances")]
    fig, axes = plt.subplots(n, len(cols), figsize=(4.5 * len(cols), 3.4 * n), squeeze=False, constrained_layout=True)
    for i, s in enumerate(run.samples):
        for j, (key, what) in enumerate(cols):
            ax = axes[i, j]
            xy, lab = s["xy"], np.asarray(s[key])
            size = np.where(lab > 0, 3.0, 0.8)  # objects drawn larger than background
            colours = _colours(lab, run.num_classes) if key in ("y", "pred") else instance_colors(lab)
            if key not in ("y", "pred"):
                what = f"{what} ({np.unique(lab[lab > 0]).size})"
            ax.scatter(xy[:, 0], xy[:, 1], c=colours, s=size, linewidths=0)
            ax.set_aspect("equal")
            if s["is_pixels"]:
                ax.invert_yaxis()  # image rows grow downwards
            ax.set_title(f"{s.get('split', '')} {s['title']} — {what}", fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(f"{run.name}: events by class (dark = background, light grey = unlabelled)", fontsize=9)
    return _save(fig, path)


def write_plots(results, out_dir: Path) -> List[str]:
    """All plots for ``results`` into ``out_dir``; returns the written paths."""
    out: List[str] = []
    splits = [s for s in ("known", "unknown") if any(s in r.splits for r in results)]
    for split in splits:
        p = plot_conditions(results, split, out_dir / f"conditions_{split}.png")
        if p:
            out.append(p)
    for r in results:
        for split, d in r.splits.items():
            title = f"{r.name}, {split} objects" + (", object labels matched per window" if d.get("matching", "none") != "none" else "")
            out.append(plot_confusion(d["overall"]["confmat"], title, out_dir / f"confusion_{_slug(r.name)}_{split}.png"))
        p = plot_windows(r, out_dir / f"windows_{_slug(r.name)}.png")
        if p:
            out.append(p)
    return out


__all__ = ["write_plots", "plot_conditions", "plot_confusion", "plot_windows"]
