"""How fast a configuration learns: a plain training loop (no Lightning, no checkpoints)
that prints train and validation figures every few steps.

    python benchmarks/learning_probe.py --steps 120                          # the default run's config
    python benchmarks/learning_probe.py --steps 180 data=synthetic           # the 16-class task
    python benchmarks/learning_probe.py --steps 150 --lr 1e-2 data=synthetic data.subsample=uniform
    python benchmarks/learning_probe.py --steps 500 data=synthetic object_loss.weight=1   # + the per-object term
    python benchmarks/learning_probe.py --steps 150 --memorise 4 data=synthetic           # can it fit 16 windows?
    python benchmarks/learning_probe.py --steps 400 --zero-stem-xy data=synthetic         # no absolute x, y input

Positional arguments are Hydra overrides of conf/train.yaml, so the model, the data and
the loss are exactly those of ``python train.py ...``. The optimiser is AdamW with a
20-step linear warm-up and then a constant lr (``--lr``, ``--weight-decay``), so runs of
different lengths are comparable step by step. Every ``--every`` steps it prints the mean
training loss since the last line and, in eval mode: overall accuracy (OA), mIoU over the
classes present, object-vs-background accuracy and object identity accuracy (of the
object events predicted as an object, the share given their own class), on the training
windows (augmented, as served) and on the validation windows. Used for the choice of the
default task in docs/training.md. ``--memorise N`` trains on the first N training batches
only, unaugmented, and scores those (a model that cannot fit them cannot learn the task;
one that fits them fast but not the whole split lacks the general rule, not capacity).
``--zero-stem-xy`` zeroes the absolute x, y columns of the stem's input (the positions still
build the kNN maps and the offsets): whether the network leans on where an object is rather
than on its shape. Run one probe at a time: two torch processes on two
cores are several times slower each.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch


def scores(model, loader, num_classes: int, max_batches=None):
    """(OA, mIoU over present classes, object-vs-background accuracy, object identity
    accuracy, per-class IoU) of ``model`` on ``loader``, from the project's own metrics
    (gmnn.metrics). Identity accuracy: of the object events predicted as some object, the
    share given their own class; it separates naming an object from finding it (chance
    is about 1 / the number of object classes present)."""
    from gmnn.metrics import SegmentationMetrics

    was_training = model.training
    model.eval()
    m = SegmentationMetrics(num_classes, sync_on_compute=False)
    with torch.no_grad():
        for i, b in enumerate(loader):
            if max_batches is not None and i >= max_batches:
                break
            m.update(model(b).argmax(1), b.y, b.batch)
    model.train(was_training)
    r = m.compute()
    binary = r["tp"] + r["fp"] + r["tn"] + r["fn"]
    objects = r["confmat"][1:, 1:].double()  # rows: truth, columns: prediction, background (0) left out
    predicted = float(objects.sum())
    identity = float(objects.trace()) / predicted if predicted else float("nan")  # nan: no object predicted
    return float(r["oa"]), float(r["miou"]), (r["tp"] + r["tn"]) / max(binary, 1), identity, r["iou"]


def build_run(overrides, seed: int, output_dir: str):
    """(cfg, model, criterion, data module) of ``python train.py <overrides>``: the model and
    its loss built, the data set up for fitting, the class weights taken from the training
    split as train.py's ``on_fit_start`` does (also used by train_profile.py)."""
    from gmnn.training.config import compose
    from gmnn.training.train import build_module, instantiate_clearly, validate_config

    cfg = compose("train", [f"output_dir={output_dir}", "data.progress=false"] + list(overrides))
    validate_config(cfg)
    torch.manual_seed(seed)
    module = build_module(cfg)
    dm = instantiate_clearly(cfg.data, "data", _convert_="all")
    dm.prepare_data()
    dm.setup("fit")
    module.criterion.weights_from_data(dm)
    return cfg, module.model, module.criterion, dm


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--every", type=int, default=30)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--weight-decay", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-batches", type=int, default=None,
                    help="score at most this many batches of each split (default: all; large datasets)")
    ap.add_argument("--init-from", default=None,
                    help="warm start: a checkpoint (or 'pretrained') whose tensors of matching name and shape are loaded")
    ap.add_argument("--per-class", action="store_true",
                    help="with every line, print each class's IoU on the train and val windows")
    ap.add_argument("--tensor-backward", action="store_true",
                    help="the gather-sum backward on its chunked tensor path (main before gmnn.ops.gather_sum_grad): "
                         "checks that the kernel leaves learning unchanged")
    ap.add_argument("--memorise", type=int, default=None, metavar="N",
                    help="train on the first N training batches only (unaugmented) and score those")
    ap.add_argument("--zero-stem-xy", action="store_true",
                    help="zero the absolute x, y inputs of the stem (kNN and offsets still use the positions)")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of conf/train.yaml")
    args = ap.parse_args(argv)
    if args.memorise is not None:
        if args.memorise < 1:
            ap.error(f"--memorise: expected a number of batches >= 1, got {args.memorise}")
        args.overrides = ["data.augment.enabled=false", *args.overrides]
    if args.zero_stem_xy:
        _zero_stem_xy()
    if args.tensor_backward:
        from gmnn.ops import GatherSum

        GatherSum.backward_impl = "torch"

    cfg, model, criterion, dm = build_run(args.overrides, args.seed, "outputs/learning_probe")
    if args.init_from:
        from gmnn.training.warm_start import warm_start

        ws = warm_start(model, args.init_from)
        print(f"init_from {args.init_from}: {len(ws['loaded'])} tensors loaded, afresh: {', '.join(ws['skipped'])}")
    num_classes = int(cfg.data.num_classes)
    from omegaconf import OmegaConf

    from gmnn.training.object_losses import build_object_loss

    node = cfg.get("object_loss")  # object_loss.weight > 0: its term is added, as train.py does
    object_criterion = build_object_loss(None if node is None else OmegaConf.to_container(node, resolve=True))
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / 20))
    train_loader, val_loader = dm.train_dataloader(), dm.val_dataloader()
    if args.memorise is not None:  # the same N batches for training and for the "train" scores
        train_loader = [b for _, b in zip(range(args.memorise), train_loader)]
    n_train = len(dm.dataset('train')) if args.memorise is None else sum(int(b.num_graphs) for b in train_loader)
    print(f"{cfg.model._target_} on {n_train} train / {len(dm.dataset('val'))} val windows, "
          f"{num_classes} classes, lr {args.lr:g}; overrides: {' '.join(args.overrides) or '-'}")
    print(f"{'step':>5} {'s':>6} {'loss':>6} | {'train OA':>8} {'mIoU':>6} {'obj/bg':>6} {'ident':>6} | "
          f"{'val OA':>6} {'mIoU':>6} {'obj/bg':>6} {'ident':>6}")
    if args.per_class:
        print(f"  (per-class IoU lines: classes 0..{num_classes - 1}; -: absent from truth and prediction)")
    step, t0, losses = 0, time.perf_counter(), []
    model.train()
    while step < args.steps:
        for batch in train_loader:
            logits = model(batch)
            loss = criterion(logits, batch.y)
            if object_criterion is not None:
                loss = loss + object_criterion(logits, batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
            step += 1
            if step % args.every == 0 or step == args.steps:
                tr = scores(model, train_loader, num_classes, args.eval_batches)
                va = scores(model, val_loader, num_classes, args.eval_batches)
                recent = losses[-args.every:]
                print(f"{step:5d} {time.perf_counter() - t0:6.0f} {sum(recent) / len(recent):6.3f} | "
                      f"{tr[0]:8.3f} {tr[1]:6.3f} {tr[2]:6.3f} {tr[3]:6.3f} | "
                      f"{va[0]:6.3f} {va[1]:6.3f} {va[2]:6.3f} {va[3]:6.3f}", flush=True)
                if args.per_class:
                    print(f"  train {_per_class(tr[4])}\n  val   {_per_class(va[4])}", flush=True)
            if step >= args.steps:
                break


def _zero_stem_xy() -> None:
    """Make every segmentor's input features (x, y, t[, ...]) carry 0 in place of x and y."""
    from gmnn.models.segmentation import SegmentationNet

    features = SegmentationNet.features

    def without_xy(self, data):
        feat, pos, batch = features(self, data)
        feat = feat.clone()
        feat[:, :2] = 0
        return feat, pos, batch

    SegmentationNet.features = without_xy


def _per_class(iou) -> str:
    """One line of per-class IoU; '-' for a class absent from both truth and prediction."""
    return " ".join("   -  " if v != v else f"{v:6.3f}" for v in iou.tolist())


if __name__ == "__main__":
    main()
