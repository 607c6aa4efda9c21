"""Can a per-object point classifier learn the 16-class silhouettes quickly? A PointNet probe (issue 28).

    python benchmarks/object_classifier_probe.py                         # x, y, t per event
    python benchmarks/object_classifier_probe.py --polarity              # + polarity
    python benchmarks/object_classifier_probe.py --backbone outputs/<run>/checkpoints/best-010.ckpt  # + its 32 backbone features per event
    python benchmarks/object_classifier_probe.py --backbone pretrained ++model.backbone.mixer.inter_k=16

Every ground-truth object of the train / val / test_known windows of ``data=synthetic``
(a pair window, instance id > 0, its events those with a class >= 1, the class their majority
label: ``gmnn.training.object_losses.object_index``, as the ``object_loss`` pools them) is cut
out once as a point set and kept in memory. Each event becomes [x, y relative to the object's
centroid divided by its RMS radius (objects appear at several heights), t within the object
scaled to [-0.5, 0.5], polarity +-1 with ``--polarity``, the backbone's features with
``--backbone``]; a shared MLP per event, max- and mean-pooled over the object, then an MLP
to the class (the PointNet of Qi et al. 2017 without its transform nets). Trained with AdamW
on batches of training objects, each a random subset of ``--points`` events, rotated by a
random angle and flipped at random; scored on all events of every object of each split.
``--size`` adds the object's log RMS radius and log event count after the pool (absolute size
mixes class and height). The question it answers: does an object-level set function over
each object's events name its class far better than the per-event head (GMNN's ~12-14 % val
mIoU) and the mean of per-event logits (``object_loss`` mean_logits, no gain)? If so, an
object-level classification head is worth building.

Positional arguments are Hydra overrides of conf/train.yaml (``data=synthetic`` is given).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

SPLITS = ("train", "val", "test_known")


def normalise_points(pix: torch.Tensor, t: torch.Tensor, p: torch.Tensor | None = None) -> torch.Tensor:
    """[n, 3 (+1)] point features of one object's events: x, y (pixels) minus their centroid over
    their RMS radius (so the cloud's RMS radius is 1 whatever the object's distance), t
    (any unit) min-max scaled to [-0.5, 0.5] within the object, and polarity (0/1) as -1/+1
    when ``p`` is given."""
    xy = pix.double()
    d = xy - xy.mean(0)
    rms = d.pow(2).sum(1).mean().sqrt().clamp(min=1e-6)
    tt = t.double()
    span = (tt.max() - tt.min()).clamp(min=1e-12)
    cols = [d / rms, ((tt - tt.min()) / span - 0.5)[:, None]]
    if p is not None:
        cols.append((2.0 * p.double() - 1.0)[:, None])
    return torch.cat(cols, 1).float()


def size_features(pix: torch.Tensor) -> torch.Tensor:
    """[2]: log RMS radius (pixels) and log event count of one object: what ``normalise_points`` removes."""
    d = pix.double() - pix.double().mean(0)
    return torch.stack([d.pow(2).sum(1).mean().sqrt().clamp(min=1.0).log(),
                        torch.tensor(float(len(pix))).log()]).float()


def window_objects(g, polarity: bool, extra: torch.Tensor | None = None, min_events: int = 20):
    """[(points [n, C], size [2], class)] of the ground-truth objects of one window ``g`` (a Data
    with ``pix``, ``pos``, ``p``, ``y``, ``instance``); ``extra`` [N, E] per-event features are
    appended to the points. Objects with fewer than ``min_events`` events are left out."""
    from gmnn.training.object_losses import object_index

    has, idx, cls = object_index(g.y, g.instance, torch.zeros_like(g.y))
    out = []
    ev = torch.nonzero(has).squeeze(1)
    for k in range(cls.numel()):
        e = ev[idx == k]
        if e.numel() < min_events:
            continue
        pts = normalise_points(g.pix[e].float(), g.pos[e, 2], g.p[e] if polarity else None)
        if extra is not None:
            pts = torch.cat([pts, extra[e].float()], 1)
        out.append((pts, size_features(g.pix[e].float()), int(cls[k])))
    return out


class PointNet(nn.Module):
    """Shared per-point MLP, max + mean pool over the object's points, MLP to the classes."""

    def __init__(self, in_ch: int, num_classes: int, width: int = 64, pooled: int = 128, extra: int = 0,
                 dropout: float = 0.2):
        super().__init__()

        def layer(a, b):
            return [nn.Linear(a, b), nn.BatchNorm1d(b), nn.ReLU()]
        self.point = nn.Sequential(*layer(in_ch, width), *layer(width, width), *layer(width, pooled))
        self.head = nn.Sequential(*layer(2 * pooled + extra, 128), nn.Dropout(dropout), nn.Linear(128, num_classes))

    def forward(self, pts: torch.Tensor, mask: torch.Tensor, extra: torch.Tensor | None = None) -> torch.Tensor:
        """pts [B, N, C], mask [B, N] (True = a real point) -> logits [B, classes]."""
        b, n, c = pts.shape
        h = self.point(pts.reshape(b * n, c)).reshape(b, n, -1)  # BatchNorm sees padded rows too: harmless in eval
        m = mask[..., None]
        mx = h.masked_fill(~m, float("-inf")).amax(1)
        mean = (h * m).sum(1) / m.sum(1).clamp(min=1)
        z = torch.cat([mx, mean] + ([extra] if extra is not None else []), 1)
        return self.head(z)


def augment(pts: torch.Tensor) -> torch.Tensor:
    """Each object of [B, N, C] rotated by a random angle about its centroid and mirrored with chance 1/2
    (the classes lie on a table seen from above: any in-plane rotation and side is theirs)."""
    a = torch.rand(pts.shape[0]) * 2 * math.pi
    cos, sin = a.cos(), a.sin()
    flip = torch.where(torch.rand(pts.shape[0]) < 0.5, -1.0, 1.0)
    x, y = pts[..., 0] * flip[:, None], pts[..., 1]
    out = pts.clone()
    out[..., 0] = cos[:, None] * x - sin[:, None] * y
    out[..., 1] = sin[:, None] * x + cos[:, None] * y
    return out


def sample_batch(objs, ids, points: int):
    """[B, points, C] random subsets (with replacement where an object has fewer events) of objects ``ids``."""
    rows = []
    for i in ids:
        pts = objs[i][0]
        n = pts.shape[0]
        sel = torch.randperm(n)[:points] if n >= points else torch.randint(n, (points,))
        rows.append(pts[sel])
    return torch.stack(rows)


@torch.no_grad()
def predict(net, objs, size_mu=None, size_sd=None, chunk: int = 64) -> np.ndarray:
    """Class predicted for every object of ``objs`` from all its events (padded, masked; by size to pad little)."""
    net.eval()
    order = sorted(range(len(objs)), key=lambda i: objs[i][0].shape[0])
    pred = np.zeros(len(objs), dtype=np.int64)
    for s in range(0, len(order), chunk):
        ids = order[s:s + chunk]
        n = max(objs[i][0].shape[0] for i in ids)
        c = objs[ids[0]][0].shape[1]
        pts, mask = torch.zeros(len(ids), n, c), torch.zeros(len(ids), n, dtype=torch.bool)
        for j, i in enumerate(ids):
            k = objs[i][0].shape[0]
            pts[j, :k], mask[j, :k] = objs[i][0], True
        extra = None if size_mu is None else (torch.stack([objs[i][1] for i in ids]) - size_mu) / size_sd
        pred[ids] = net(pts, mask, extra).argmax(1).numpy()
    net.train()
    return pred


def load_objects(args, overrides):
    """{split: [(points, size, class)]} of ``data=synthetic``; the windows unaugmented."""
    from hydra.utils import instantiate

    from gmnn.training.config import compose
    from gmnn.training.train import validate_config

    model = None
    if args.backbone:
        from feature_probe import build, event_features
        from torch_geometric.data import Batch

        model, dm = build(args.backbone, ["data.augment.enabled=false"] + overrides)
    else:
        cfg = compose("train", ["data=synthetic", "data.progress=false", "data.augment.enabled=false",
                                "output_dir=/tmp/object_classifier_probe"] + overrides)
        validate_config(cfg)
        dm = instantiate(cfg.data, _convert_="all")
        dm.prepare_data()
        dm.setup("fit")
        dm.setup("test")
    data = {}
    for split in SPLITS:
        ds, objs = dm.dataset(split), []
        n = len(ds) if args.max_windows is None else min(len(ds), args.max_windows)
        for i in range(n):
            g = ds[i]
            extra = None if model is None else event_features(model, Batch.from_data_list([g]))
            objs += window_objects(g, args.polarity, extra, args.min_events)
        data[split] = objs
    if model is not None:  # standardise the backbone channels by the training objects' events
        base = 4 if args.polarity else 3
        allp = torch.cat([o[0][:, base:] for o in data["train"]])
        mu, sd = allp.mean(0), allp.std(0) + 1e-6
        for split in SPLITS:
            data[split] = [(torch.cat([p[:, :base], (p[:, base:] - mu) / sd], 1), s, c) for p, s, c in data[split]]
    return data


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of conf/train.yaml")
    ap.add_argument("--polarity", action="store_true", help="polarity as a point input")
    ap.add_argument("--size", action="store_true", help="log RMS radius and log event count after the pool")
    ap.add_argument("--backbone", default=None, help="random | pretrained | a checkpoint: its per-event features as inputs")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--every", type=int, default=100, help="score the splits every this many steps")
    ap.add_argument("--batch", type=int, default=64, help="objects per step")
    ap.add_argument("--points", type=int, default=256, help="events sampled per object per step")
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--max-windows", type=int, default=None, help="windows per split (default: all)")
    ap.add_argument("--min-events", type=int, default=20, help="objects with fewer events are left out")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    data = load_objects(args, args.overrides)
    num_classes = 1 + max(c for objs in data.values() for _, _, c in objs)
    ys = {s: np.array([c for _, _, c in data[s]]) for s in SPLITS}
    print(f"objects train / val / test_known {' / '.join(str(len(ys[s])) for s in SPLITS)} "
          f"(median events {int(np.median([o[0].shape[0] for o in data['train']]))}; majority "
          + " / ".join(f"{100 * np.bincount(ys[s]).max() / len(ys[s]):.0f}" for s in SPLITS)
          + f" %), {data['train'][0][0].shape[1]} inputs per event; loaded in {time.perf_counter() - t0:.0f} s",
          flush=True)

    torch.manual_seed(args.seed)
    size_mu = size_sd = None
    if args.size:
        sizes = torch.stack([o[1] for o in data["train"]])
        size_mu, size_sd = sizes.mean(0), sizes.std(0) + 1e-6
    train = data["train"]
    net = PointNet(train[0][0].shape[1], num_classes, width=args.width, extra=2 if args.size else 0)
    n_par = sum(q.numel() for q in net.parameters())
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-4)
    warm = max(1, args.steps // 20)  # a linear warm-up over 5 % of the steps, then a cosine to 0
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: min((i + 1) / warm, 0.5 * (1 + math.cos(
        math.pi * min(i / args.steps, 1.0)))))
    y_train = torch.tensor(ys["train"])
    t1, perm, pos = time.perf_counter(), torch.randperm(len(train)), 0
    print(f"PointNet: {n_par / 1e3:.1f} k parameters; {args.steps} steps of {args.batch} objects x {args.points} events",
          flush=True)
    for step in range(1, args.steps + 1):
        if pos + args.batch > len(train):
            perm, pos = torch.randperm(len(train)), 0
        ids = perm[pos:pos + args.batch].tolist()
        pos += args.batch
        pts = augment(sample_batch(train, ids, args.points))
        extra = None if size_mu is None else (torch.stack([train[i][1] for i in ids]) - size_mu) / size_sd
        loss = nn.functional.cross_entropy(net(pts, torch.ones(pts.shape[:2], dtype=torch.bool), extra), y_train[ids])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if step % args.every == 0 or step == args.steps:
            acc = {s: float((predict(net, data[s], size_mu, size_sd) == ys[s]).mean()) for s in SPLITS}
            print(f"step {step}: loss {loss.item():.3f}; object accuracy train / val / test_known "
                  + " / ".join(f"{100 * acc[s]:.1f}" for s in SPLITS)
                  + f" %; {time.perf_counter() - t1:.0f} s", flush=True)
    for s in ("val", "test_known"):
        pred = predict(net, data[s], size_mu, size_sd)
        print(f"per class {s}: " + ", ".join(f"{c}: {100 * (pred[ys[s] == c] == c).mean():.0f}"
                                             for c in np.unique(ys[s])) + " %", flush=True)


if __name__ == "__main__":
    main()
