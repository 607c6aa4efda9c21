"""Per-event segmentation metrics of the paper, as one accumulator.

:class:`SegmentationMetrics` is a :class:`torchmetrics.Metric`: every state is a sum,
so batches may come in any order and any split, and under DDP ``compute()`` sums the
states of all processes first (``torch.distributed`` all-reduce, done by torchmetrics).

Definitions (events whose target is :data:`IGNORE_INDEX` = -1 count nowhere):

* **confusion matrix** ``confmat[t, p]``: events of true class ``t`` predicted ``p``.
* **IoU of class c** = ``cm[c, c] / (sum_row_c + sum_col_c - cm[c, c])``. A class that
  appears neither in the truth nor in the predictions has no IoU (NaN) and is left out
  of the mean; a class predicted but never true has IoU 0 and counts.
* **mIoU** = mean IoU over the classes that have one (background included unless
  ``include_background=False``). ``miou_all_classes`` is the paper's formula read
  literally: an absent class scores 0 (its ``max(1, ·)`` denominator) and the mean runs
  over all C classes (docs/evaluation.md compares the two readings).
* **OA** (overall accuracy) = correctly labelled events / labelled events.
* **Acc** (the paper's) = mean over *objects* of (correct events / ground-truth events
  of that object). An object is a pair (window, class > 0) with at least one
  ground-truth event in that window: each graph of a batch is one window (told apart
  by ``batch``), and each object class in it one object, so an object seen in ten
  windows counts ten times. Background is not an object. In a class-agnostic setup
  (two classes) all objects of a window form one "object".
* **object vs background**: ``TP`` object events predicted as some object (any object
  class), ``FP`` background events predicted as object, ``TN`` background predicted as
  background, ``FN`` object events predicted as background.
* **matching** (``matching="hungarian"``, for objects the model never saw in training,
  whose class ids it cannot know): per window, the predicted object labels are first
  matched one-to-one to the window's ground-truth objects, maximising the number of
  shared events (Hungarian assignment on the object-by-label overlap); a matched label
  is renamed to its object's class, an unmatched one to a class absent from the window
  (so it counts as wrong). Background stays background. All metrics above are then
  computed on the renamed predictions; object-vs-background counts do not change.
  ``matching="none"`` (default) compares class ids as they are.
* **false positives on object boundaries**: per window and object (class > 0), the
  object's filled mask is built from the pixels of its events over the window: a
  morphological closing with a disc of radius ``boundary_close_px`` (default 3 px)
  bridges the gaps between its sparse events, then holes are filled (so an object seen
  only through the events of its edges becomes its whole silhouette). The contour is
  the mask's pixels with a 4-neighbour outside it; the band is every pixel within
  ``boundary_px`` (Euclidean, default 2 px) of the contour, inside or outside. A false
  positive lies on a boundary when its pixel is in the band of some object of its
  window. ``fp_boundary_share`` = such FPs / all FPs. Needs ``pix``; without it the
  boundary counts stay 0. With class-agnostic labels all objects of a window form one
  mask, so the contour between two touching objects is not a boundary.
"""

from __future__ import annotations

import math
from typing import Any, Dict, Optional

import torch
from torch import Tensor
from torchmetrics import Metric

from gmnn.config.report import BOUNDARY_CLOSE_PX, BOUNDARY_PX, MATCHING  # written once, with the report's settings

IGNORE_INDEX = -1


def match_objects(pred: Tensor, target: Tensor, batch: Tensor, num_classes: int, ignore_index: int = IGNORE_INDEX) -> Tensor:
    """Predictions with their object labels renamed per window to the best-overlapping
    ground-truth objects (one-to-one, Hungarian); see the module docstring."""
    from scipy.optimize import linear_sum_assignment

    out = pred.clone()
    c = num_classes
    for g in torch.unique(batch).tolist():
        m = batch == g
        t, p = target[m], pred[m]
        lab = t != ignore_index
        objs = torch.unique(t[lab & (t > 0)])
        labels = torch.unique(p[p > 0])
        if labels.numel() == 0:
            continue
        mapping = {}
        if objs.numel():
            tl, pl = t[lab], p[lab]
            both = (tl > 0) & (pl > 0)
            inter = torch.bincount(tl[both] * c + pl[both], minlength=c * c).view(c, c)[objs][:, labels]
            rows, cols = linear_sum_assignment(-inter.cpu().numpy())
            for r, k in zip(rows.tolist(), cols.tolist()):
                if int(inter[r, k]) > 0:
                    mapping[int(labels[k])] = int(objs[r])
        # unmatched labels: any object class not present in this window (counts as wrong)
        free = [k for k in range(1, c) if k not in set(objs.tolist())]
        for lbl in labels.tolist():
            if lbl not in mapping:
                mapping[lbl] = lbl if lbl not in set(objs.tolist()) else (free[0] if free else lbl)
        p_new = p.clone()
        for src, dst in mapping.items():
            p_new[p == src] = dst
        out[m] = p_new
    return out


def _disk(radius: float):
    """Boolean disc structuring element of ``radius`` pixels (Euclidean)."""
    import numpy as np

    r = int(math.floor(radius))
    ax = np.arange(-r, r + 1, dtype=np.float64)
    return ax[:, None] ** 2 + ax[None, :] ** 2 <= radius * radius + 1e-6


def object_mask(xs, ys, close_px: float = BOUNDARY_CLOSE_PX, pad: int = 0):
    """The filled mask of one object from the pixels ``(xs, ys)`` (NumPy ints) of its events:
    closing with a disc of ``close_px``, then hole filling. Returns ``(mask, x0, y0)``, the
    mask over a crop whose pixel (0, 0) is ``(x0, y0)``, with ``pad`` extra pixels around."""
    import numpy as np
    from scipy import ndimage

    margin = int(math.ceil(close_px)) + 1 + int(pad)
    x0, y0 = int(xs.min()) - margin, int(ys.min()) - margin
    w, h = int(xs.max()) - x0 + margin + 1, int(ys.max()) - y0 + margin + 1
    mask = np.zeros((h, w), dtype=bool)
    mask[ys - y0, xs - x0] = True
    if close_px > 0:  # the margin keeps the dilation off the crop's border, so closing adds no border artefacts
        mask = ndimage.binary_closing(mask, structure=_disk(close_px))
    return ndimage.binary_fill_holes(mask), x0, y0


def boundary_mask(pix: Tensor, target: Tensor, radius: float = BOUNDARY_PX, close_px: float = BOUNDARY_CLOSE_PX) -> Tensor:
    """For the events of ONE window: True where the event's pixel lies within ``radius``
    pixels of the contour of a ground-truth object's filled mask (see the module docstring).

    ``pix`` long [N, 2] = (x, y); ``target`` long [N] with -1 for unlabelled events.
    Works on a crop around each object, so the sensor size is not needed.
    """
    import numpy as np
    from scipy import ndimage

    if pix.ndim != 2 or pix.shape[1] != 2 or pix.shape[0] != target.shape[0]:
        raise ValueError(f"pix: expected shape [N, 2] matching target [N], got {tuple(pix.shape)} and {tuple(target.shape)}")
    if radius < 0 or close_px < 0:
        raise ValueError(f"radius / close_px: expected distances in pixels >= 0, got {radius!r} / {close_px!r}")
    n = target.shape[0]
    out = np.zeros(n, dtype=bool)
    t = target.detach().cpu().numpy()
    if n and (t > 0).any():
        p = pix.detach().cpu().long().numpy()
        px, py = p[:, 0], p[:, 1]
        for label in np.unique(t[t > 0]).tolist():
            own = t == label
            mask, x0, y0 = object_mask(px[own], py[own], close_px, pad=int(math.ceil(radius)) + 1)
            contour = mask & ~ndimage.binary_erosion(mask, border_value=0)  # 4-neighbour structure
            band = ndimage.distance_transform_edt(~contour) <= radius + 1e-6
            cx, cy = px - x0, py - y0
            inside = (cx >= 0) & (cx < mask.shape[1]) & (cy >= 0) & (cy < mask.shape[0])
            out[inside] |= band[cy[inside], cx[inside]]
    return torch.from_numpy(out).to(target.device)


class SegmentationMetrics(Metric):
    """Confusion-matrix based accumulator of the paper's metrics (see module docstring).

    ``update(pred, target, batch=None, pix=None)``: ``pred`` is either logits [N, C] or
    class ids [N]; ``target`` long [N] (-1 = ignore); ``batch`` long [N] graph index of
    each event (all one graph when None); ``pix`` long [N, 2] pixel coordinates for the
    boundary analysis. ``compute()`` returns a dict (see :meth:`compute`).
    """

    full_state_update = False
    is_differentiable = False
    higher_is_better = True

    def __init__(
        self,
        num_classes: int,
        ignore_index: int = IGNORE_INDEX,
        include_background: bool = True,
        boundary_px: float = BOUNDARY_PX,
        boundary: bool = True,
        boundary_close_px: float = BOUNDARY_CLOSE_PX,
        matching: str = "none",
        **kwargs: Any,
    ):
        super().__init__(**kwargs)
        if isinstance(num_classes, bool) or int(num_classes) != num_classes or num_classes < 2:
            raise ValueError(f"num_classes: expected an integer >= 2, got {num_classes!r}")
        for name, v in (("boundary_px", boundary_px), ("boundary_close_px", boundary_close_px)):
            if v < 0:
                raise ValueError(f"{name}: expected a distance in pixels >= 0, got {v!r}")
        self.num_classes = int(num_classes)
        self.ignore_index = int(ignore_index)
        self.include_background = bool(include_background)
        self.boundary_px = float(boundary_px)
        self.boundary_close_px = float(boundary_close_px)
        self.boundary = bool(boundary)
        if matching not in MATCHING:
            raise ValueError(f"matching: expected one of {MATCHING}, got {matching!r}")
        self.matching = matching
        c = self.num_classes
        self.add_state("confmat", torch.zeros(c, c, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("object_acc_sum", torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("num_objects", torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")
        # tp, fp, tn, fn, fp on a boundary
        self.add_state("binary", torch.zeros(5, dtype=torch.long), dist_reduce_fx="sum")

    # -- accumulation -----------------------------------------------------------------
    def update(self, pred: Tensor, target: Tensor, batch: Optional[Tensor] = None, pix: Optional[Tensor] = None) -> None:
        c = self.num_classes
        if pred.ndim == 2:
            if pred.shape[1] != c:
                raise ValueError(f"pred: logits with {pred.shape[1]} classes, expected num_classes={c}")
            pred = pred.argmax(dim=1)
        if pred.ndim != 1 or target.ndim != 1 or pred.shape[0] != target.shape[0]:
            raise ValueError(
                f"pred/target: expected [N] class ids (or [N, C] logits) and [N] targets, "
                f"got {tuple(pred.shape)} and {tuple(target.shape)}"
            )
        pred = pred.long()
        target = target.long()
        if batch is None:
            batch = torch.zeros_like(target)
        elif batch.shape[0] != target.shape[0]:
            raise ValueError(f"batch: expected one graph index per event ({target.shape[0]}), got {batch.shape[0]}")
        batch = batch.long()
        valid = target != self.ignore_index
        if bool(((target[valid] < 0) | (target[valid] >= c)).any()):
            bad = target[valid][(target[valid] < 0) | (target[valid] >= c)][0].item()
            raise ValueError(f"target: class id {bad} outside [0, {c}) (ignore label is {self.ignore_index})")
        if bool(((pred < 0) | (pred >= c)).any()):
            raise ValueError(f"pred: class ids must lie in [0, {c})")
        if self.matching == "hungarian":
            pred = match_objects(pred, target, batch, c, self.ignore_index)

        t, p, b = target[valid], pred[valid], batch[valid]
        self.confmat += torch.bincount(t * c + p, minlength=c * c).view(c, c).to(self.confmat)

        # paper's Acc: one ratio per (graph, object class) present in the truth
        if t.numel():
            n_graphs = int(b.max()) + 1
            key = b * c + t
            gt = torch.bincount(key, minlength=n_graphs * c).view(n_graphs, c)[:, 1:]
            ok = torch.bincount(key[t == p], minlength=n_graphs * c).view(n_graphs, c)[:, 1:]
            present = gt > 0
            ratio = ok[present].double() / gt[present].double()
            self.object_acc_sum += ratio.sum().to(self.object_acc_sum)
            self.num_objects += int(present.sum())

        t_obj, p_obj = t > 0, p > 0
        fp = p_obj & ~t_obj
        counts = torch.stack(
            [
                (p_obj & t_obj).sum(),
                fp.sum(),
                (~p_obj & ~t_obj).sum(),
                (~p_obj & t_obj).sum(),
                torch.zeros((), dtype=torch.long, device=t.device),
            ]
        )
        if self.boundary and pix is not None and bool(fp.any()):
            counts[4] = self._fp_on_boundary(pred, target, batch, pix)
        self.binary += counts.to(self.binary)

    def _fp_on_boundary(self, pred: Tensor, target: Tensor, batch: Tensor, pix: Tensor) -> Tensor:
        if pix.shape[0] != target.shape[0]:
            raise ValueError(f"pix: expected one pixel per event ({target.shape[0]}), got {pix.shape[0]}")
        fp_all = (pred > 0) & (target == 0)
        total = torch.zeros((), dtype=torch.long, device=target.device)
        for g in torch.unique(batch[fp_all]).tolist():
            m = batch == g
            t = target[m]
            # boundary_mask skips labels < 0; map another ignore_index onto that convention
            near = boundary_mask(pix[m], torch.where(t == self.ignore_index, -1, t), self.boundary_px, self.boundary_close_px)
            total += (near & fp_all[m]).sum()
        return total

    # -- results ------------------------------------------------------------------------
    def compute(self) -> Dict[str, Any]:
        """``miou``, ``miou_all_classes`` (absent classes as 0), ``acc`` (paper), ``oa`` (floats in
        [0, 1], NaN when undefined);
        ``iou`` [C] (NaN = class absent from truth and prediction); ``confmat`` [C, C];
        ``tp``, ``fp``, ``tn``, ``fn``, ``fp_boundary`` (ints), ``fp_boundary_share``;
        ``num_objects``, ``num_events``."""
        cm = self.confmat.double()
        inter = cm.diag()
        union = cm.sum(0) + cm.sum(1) - inter
        iou = torch.where(union > 0, inter / union.clamp(min=1), torch.full_like(inter, float("nan")))
        used = iou if self.include_background else iou[1:]
        every = torch.nan_to_num(used, nan=0.0)  # the paper's reading: absent classes score 0
        used = used[~torch.isnan(used)]
        total = cm.sum()
        tp, fp, tn, fn, fpb = (int(v) for v in self.binary.tolist())
        n_obj = int(self.num_objects)
        return {
            "miou": float(used.mean()) if used.numel() else float("nan"),
            "miou_all_classes": float(every.mean()) if total > 0 else float("nan"),
            "acc": float(self.object_acc_sum) / n_obj if n_obj else float("nan"),
            "oa": float(inter.sum() / total) if total > 0 else float("nan"),
            "iou": iou.float(),
            "confmat": self.confmat.clone(),
            "tp": tp,
            "fp": fp,
            "tn": tn,
            "fn": fn,
            "fp_boundary": fpb,
            "fp_boundary_share": fpb / fp if fp else float("nan"),
            "num_objects": n_obj,
            "num_events": int(total),
        }


def scalar_metrics(result: Dict[str, Any]) -> Dict[str, float]:
    """The scalar entries of a :meth:`SegmentationMetrics.compute` result (for logging)."""
    return {k: v for k, v in result.items() if isinstance(v, (int, float))}


__all__ = ["SegmentationMetrics", "boundary_mask", "object_mask", "match_objects", "scalar_metrics", "IGNORE_INDEX",
           "BOUNDARY_PX", "BOUNDARY_CLOSE_PX", "MATCHING"]
