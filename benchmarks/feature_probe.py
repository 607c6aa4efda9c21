"""Does a model's backbone carry the object class? A linear probe on its features pooled per
ground-truth object (issue 28, docs/training.md).

    python benchmarks/feature_probe.py random pretrained outputs/<run>/checkpoints/best-*.ckpt
    python benchmarks/feature_probe.py pretrained --max-windows 128 data=synthetic ++model.backbone.mixer.inter_k=16

Each model (``random``: the config's model as initialised; ``pretrained``: the same warm-started
from the packaged object-vs-background GMNN, as ``init_from=pretrained``; else a checkpoint)
runs in eval mode over the windows of ``data=synthetic`` (Hydra overrides as positional
arguments); every object instance (graph, instance id > 0, class >= 1) becomes the mean of its
events' backbone features (the input of the per-event head), and a softmax regression
(benchmarks/class_probe.py's ``fit_softmax``) is fitted on the training split's objects and
scored on the val and test_known objects. High probe accuracy with a low per-event identity
means the class is in the features but the per-event head does not read it out; a probe at
chance means the backbone does not encode it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

SPLITS = ("train", "val", "test_known")


@torch.inference_mode()
def event_features(model, batch) -> torch.Tensor:
    """[N, C] backbone features of a batch's events (the input of the per-event head), in eval mode."""
    feat, pos, b = model.features(batch)
    return model._backbone(feat, pos, b)


@torch.inference_mode()
def pooled(model, ds, max_windows=None):
    """(features [K, C], classes [K]) of the object instances of ``ds``: mean backbone feature per object."""
    from torch_geometric.data import Batch

    from gmnn.training.object_losses import object_index

    feats, labels = [], []
    n = len(ds) if max_windows is None else min(len(ds), max_windows)
    for i in range(n):
        b = Batch.from_data_list([ds[i]])
        x = event_features(model, b)
        has, idx, cls = object_index(b.y, b.instance, b.batch)
        if not bool(has.any()):
            continue
        k = cls.numel()
        sums = x.new_zeros(k, x.shape[1]).index_add_(0, idx, x[has])
        feats.append(sums / torch.bincount(idx, minlength=k).to(x)[:, None])
        labels.append(cls)
    return torch.cat(feats).numpy(), torch.cat(labels).numpy()


def build(spec: str, overrides):
    """(model, data module) for ``random`` / ``pretrained`` (the config's model) or a checkpoint path."""
    from hydra.utils import instantiate

    from gmnn.training.config import compose
    from gmnn.training.train import build_module

    cfg = compose("train", ["data=synthetic", "data.progress=false", "output_dir=/tmp/feature_probe"] + list(overrides))
    if spec in ("random", "pretrained"):
        torch.manual_seed(0)
        model = build_module(cfg).model
        if spec == "pretrained":
            from gmnn.training.warm_start import warm_start

            warm_start(model, "pretrained")
    else:
        from gmnn.training.checkpoint import load_model

        model, _ = load_model(spec, map_location="cpu")
    dm = instantiate(cfg.data, _convert_="all")
    dm.prepare_data()
    dm.setup("fit")
    dm.setup("test")
    return model.eval(), dm


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="+", help="random | pretrained | a checkpoint path; further words are Hydra overrides")
    ap.add_argument("--max-windows", type=int, default=None, help="windows per split (default: all)")
    args = ap.parse_intermixed_args(argv)
    specs = [m for m in args.models if "=" not in m]
    overrides = [m for m in args.models if "=" in m]

    from class_probe import accuracy, fit_softmax

    for spec in specs:
        model, dm = build(spec, overrides)
        data = {s: pooled(model, dm.dataset(s), args.max_windows) for s in SPLITS}
        mu, sd = data["train"][0].mean(0), data["train"][0].std(0) + 1e-6
        num_classes = int(model.num_classes)
        lin = fit_softmax((data["train"][0] - mu) / sd, data["train"][1], num_classes, steps=500)
        acc = {s: accuracy(lin, ((x - mu) / sd).astype(np.float32), y) for s, (x, y) in data.items()}
        majority = {s: float(np.bincount(y).max() / len(y)) for s, (_, y) in data.items()}
        print(f"{spec}: pooled-feature probe, object accuracy train / val / test_known "
              + " / ".join(f"{100 * acc[s]:.1f}" for s in SPLITS) + " % (objects "
              + " / ".join(str(len(data[s][1])) for s in SPLITS) + ", majority "
              + " / ".join(f"{100 * majority[s]:.0f}" for s in SPLITS) + " %)", flush=True)


if __name__ == "__main__":
    main()
