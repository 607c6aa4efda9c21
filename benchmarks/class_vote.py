"""How much of the 16-class mIoU a vote within object groups adds (issue 28, docs/training.md).

    python benchmarks/class_vote.py outputs/<run>/checkpoints/best-*.ckpt
    python benchmarks/class_vote.py CKPT --splits val test_known --max-windows 64

Per checkpoint and split (the data config stored in the checkpoint): mIoU, Acc and the
per-class IoU of the per-event argmax, then of the same events after a vote: every event
predicted as an object takes the class of the summed class probabilities of its group
(events predicted as background keep it). Groups: the model's instances (its instance head,
or the pixel components of its object events without one), and, as an upper bound of what
a vote could give, the ground-truth instances (the oracle grouping); last the all-background
reference (every event background). A vote that helps with
the model's own groups is what an inference-time majority vote would gain.

A model with an object head (``model.object_head``, gmnn.models.object_heads) is scored
on its per-event head alone (``argmax``, the votes over it) and fused: ``object_model``,
what the model outputs (the object head's class on the instance head's groups);
``object_truth``, the object head on the ground-truth instances (the per-event head still
deciding object against background); ``object_oracle``, the object head's class for the
true instances' events and background for the rest (the object head alone).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def vote(prob: torch.Tensor, pred: torch.Tensor, groups: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
    """``pred`` with every object event (pred > 0, group id > 0) given the argmax over classes >= 1
    of its group's summed probabilities; a group is the pair (graph, id)."""
    from gmnn.models.object_heads import group_index

    obj, idx, k = group_index(groups, batch, pred > 0)
    if k == 0:
        return pred.clone()
    sums = prob.new_zeros(k, prob.shape[1]).index_add_(0, idx, prob[obj])
    out = pred.clone()
    out[obj] = sums[:, 1:].argmax(1)[idx] + 1
    return out


@torch.inference_mode()
def score_split(model, ds, num_classes: int, max_windows=None):
    from torch_geometric.data import Batch

    from gmnn.evaluation.panoptic_eval import instance_ids, model_outputs
    from gmnn.metrics import SegmentationMetrics

    head = getattr(model, "object_head", None)
    keys = ["argmax", "vote_model", "vote_truth", "all_background"]
    keys += ["object_model", "object_truth", "object_oracle"] if head is not None else []
    ms = {k: SegmentationMetrics(num_classes, sync_on_compute=False) for k in keys}
    n = len(ds) if max_windows is None else min(len(ds), max_windows)
    for i in range(n):
        b = Batch.from_data_list([ds[i]])
        if head is not None:
            fused, _ = model_outputs(model, b)
            ms["object_model"].update(fused.argmax(1), b.y, b.batch)
            logits, raw = model.event_outputs(b)  # the per-event head alone
            ms["object_truth"].update(head.fuse(logits, b.pos, b.instance, b.batch).argmax(1), b.y, b.batch)
            truth_obj = torch.where(b.y > 0, torch.full_like(logits[:, 0], -1e4), torch.full_like(logits[:, 0], 1e4))
            oracle = head.fuse(torch.cat([truth_obj[:, None], logits[:, 1:] * 0], 1), b.pos, b.instance * (b.y > 0), b.batch)
            ms["object_oracle"].update(oracle.argmax(1), b.y, b.batch)
        else:
            logits, raw = model_outputs(model, b)
        prob, pred = logits.softmax(1), logits.argmax(1)
        ms["argmax"].update(pred, b.y, b.batch)
        ms["vote_model"].update(vote(prob, pred, instance_ids(model, b, pred, raw), b.batch), b.y, b.batch)
        ms["vote_truth"].update(vote(prob, pred, b.instance, b.batch), b.y, b.batch)
        ms["all_background"].update(torch.zeros_like(pred), b.y, b.batch)
    return {k: m.compute() for k, m in ms.items()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("ckpt", nargs="+")
    ap.add_argument("--splits", nargs="*", default=["val", "test_known"])
    ap.add_argument("--max-windows", type=int, default=None)
    args = ap.parse_args(argv)

    from gmnn.evaluation.evaluate import build_datamodule
    from gmnn.metrics import scalar_metrics
    from gmnn.training.checkpoint import load_model

    for path in args.ckpt:
        model, info = load_model(path, map_location="cpu")
        model.eval()
        dm = build_datamodule(info["data_config"], stored_in=Path(path))
        dm.setup("test")
        num_classes = int(model.num_classes)
        print(f"== {path}")
        for split in args.splits:
            ds = dm.dataset(split)
            if not len(ds):
                continue
            for k, r in score_split(model, ds, num_classes, args.max_windows).items():
                s = scalar_metrics(r)
                per = " ".join("  -  " if v != v else f"{100 * v:5.1f}" for v in r["iou"].tolist())
                print(f"{split:10s} {k:10s} mIoU {s['miou']:.1%} Acc {s['acc']:.1%} OA {s['oa']:.1%} | IoU {per}",
                      flush=True)


if __name__ == "__main__":
    main()
