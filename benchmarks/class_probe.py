"""Is the object class recoverable from the events a graph shows? An oracle probe.

    python benchmarks/class_probe.py data=synthetic                       # the 16-class default data
    python benchmarks/class_probe.py data=synthetic data.n_max=100000     # whole 100 ms windows
    python benchmarks/class_probe.py data=synthetic data.synthetic.n_train=40 data.synthetic.duration_s=0.2

For every object instance of every window (its events cut out with the true labels, so
the segmentation is given), a handful of shape statistics — event count, extent along the
principal axes, occupied pixels, fill of the extent, radial profile — feed a softmax
regression fitted on the training split and scored on val and test_known. It is an upper
bound on nothing and a lower bound on what the events hold: if a linear model over these
statistics tells the known classes apart across sequences, the class is in the data the
network sees and what is missing is learning; if it cannot, more steps will not help.
Also prints how many distinct scenes each class appears in per split (a class seen in one
training scene cannot generalise) and the per-class event shares.

Positional arguments are Hydra overrides of conf/train.yaml, as in learning_probe.py.
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

RADIAL_BINS = 8


def instance_features(px: np.ndarray, py: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rotation-invariant shape statistics of one object's events (pixel coordinates)."""
    n = len(px)
    xy = np.stack([px, py], 1).astype(np.float64)
    c = xy.mean(0)
    d = xy - c
    cov = d.T @ d / max(n - 1, 1)
    ev, vec = np.linalg.eigh(cov)
    proj = d @ vec                                    # principal axes (minor, major)
    lo, hi = np.percentile(proj, [2, 98], axis=0)
    ext = np.maximum(hi - lo, 1.0)
    pix = len(np.unique(px.astype(np.int64) * 4096 + py.astype(np.int64)))
    r = np.hypot(d[:, 0], d[:, 1])
    rms = max(float(np.sqrt((r ** 2).mean())), 1e-6)
    hist = np.histogram(r / rms, bins=RADIAL_BINS, range=(0, 2.5))[0] / n
    return np.concatenate([
        [np.log(n), np.log(ext[1]), np.log(ext[0]), ext[0] / ext[1], np.log(pix), pix / (ext[0] * ext[1]),
         np.log(rms), float(np.std(t)), n / pix],
        hist,
    ])


def collect(dataset, width: int, height: int, min_events: int):
    feats, labels, scenes = [], [], []
    for i in range(len(dataset)):
        g = dataset[i]
        y = g.y.numpy()
        px = g.pos[:, 0].numpy() * width
        py = g.pos[:, 1].numpy() * height
        t = g.pos[:, 2].numpy()
        for c in np.unique(y):
            if c == 0:
                continue
            m = y == c
            if m.sum() < min_events:
                continue
            feats.append(instance_features(px[m], py[m], t[m]))
            labels.append(int(c))
            scenes.append(dataset.sequence_index(i))
    return np.array(feats), np.array(labels), np.array(scenes)


def fit_softmax(x, y, num_classes, steps=2000, wd=1e-3):
    xt, yt = torch.tensor(x, dtype=torch.float32), torch.tensor(y)
    lin = torch.nn.Linear(x.shape[1], num_classes)
    opt = torch.optim.LBFGS(lin.parameters(), max_iter=steps, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(lin(xt), yt) + wd * lin.weight.pow(2).sum()
        loss.backward()
        return loss

    opt.step(closure)
    return lin


def main(argv=None) -> None:
    from gmnn.training.config import compose
    from gmnn.training.train import instantiate_clearly, validate_config

    overrides = list(sys.argv[1:] if argv is None else argv)
    cfg = compose("train", ["output_dir=outputs/class_probe", "data.progress=false", "data.augment.enabled=false"]
                  + overrides)
    validate_config(cfg)
    dm = instantiate_clearly(cfg.data, "data", _convert_="all")
    dm.prepare_data()
    dm.setup("fit")
    dm.setup("test")
    num_classes = int(cfg.data.num_classes)
    width, height = 346, 260
    splits = {}
    for split in ("train", "val", "test_known"):
        ds = dm.dataset(split)
        splits[split] = collect(ds, width, height, min_events=20)
        x, y, s = splits[split]
        per_class = defaultdict(set)
        for c, sc in zip(y, s):
            per_class[int(c)].add(int(sc))
        print(f"{split}: {len(ds)} windows, {len(y)} object instances; scenes per class: "
              + " ".join(f"{c}:{len(per_class.get(c, ()))}" for c in range(1, 11)), flush=True)
    x_tr, y_tr, _ = splits["train"]
    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-6
    lin = fit_softmax((x_tr - mu) / sd, y_tr, num_classes)
    for split in ("train", "val", "test_known"):
        x, y, _ = splits[split]
        with torch.no_grad():
            pred = lin(torch.tensor((x - mu) / sd, dtype=torch.float32)).argmax(1).numpy()
        acc = float((pred == y).mean())
        present = np.unique(y)
        chance = max(float((y == c).mean()) for c in present)
        per = " ".join(f"{c}:{(pred[y == c] == c).mean():.2f}" for c in present)
        print(f"{split:>10}: instance accuracy {acc:.3f} (majority class {chance:.3f}); per class {per}")


if __name__ == "__main__":
    main()
