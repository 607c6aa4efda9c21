"""Where a training run's time goes: the per-stage table on the run's own batches.

    python benchmarks/train_profile.py                       # the default run (conf/train.yaml)
    python benchmarks/train_profile.py data=synthetic ++model.backbone.mixer.inter_k=16
    python benchmarks/train_profile.py --batches 8 --repeats 3 model=pointmixer

Positional arguments are Hydra overrides of conf/train.yaml, so model, data and loss are
those of ``python train.py ...``. Takes the first ``--batches`` training batches (as
served: augmented, subsampled) and the first validation batch; times a training step
(forward, the run's loss, backward, AdamW) on each, unprofiled (median), and an eval
forward of the validation batch; then prints the per-stage table of
``benchmarks/stage_profile.py`` (the same as ``models_bench.py --profile``) for the first
training batch and the validation batch. ``models_bench.py`` times uniform random graphs of
fixed size; a run's batches are smaller and event-ordered, so its shares differ
(docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))  # stage_profile

from learning_probe import build_run  # noqa: E402
from stage_profile import print_table, profile_model  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", type=int, default=4, help="training batches timed (default 4)")
    ap.add_argument("--repeats", type=int, default=2, help="timed passes over them, and profiled runs (default 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of conf/train.yaml")
    args = ap.parse_args(argv)
    if args.batches < 1 or args.repeats < 1:
        raise SystemExit(f"--batches and --repeats: expected >= 1, got {args.batches} and {args.repeats}")

    cfg, model, criterion, dm = build_run(args.overrides, args.seed, "outputs/train_profile")
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    batches = [b for _, b in zip(range(args.batches), dm.train_dataloader())]
    val = next(iter(dm.val_dataloader()))

    def step(b):
        model.train()
        loss = criterion(model(b), b.y)
        opt.zero_grad()
        loss.backward()
        opt.step()

    def infer():
        model.eval()
        with torch.inference_mode():
            model(val)

    for b in batches:   # warm-up: compilation, allocator, caches
        step(b)
    infer()
    steps, fwds = [], []
    for _ in range(args.repeats):
        for b in batches:
            t0 = time.perf_counter()
            step(b)
            steps.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        infer()
        fwds.append(time.perf_counter() - t0)
    sizes = [int(b.pos.shape[0]) for b in batches]
    print(f"# train_profile: {cfg.model._target_}, {torch.get_num_threads()} thread(s); overrides: "
          f"{' '.join(args.overrides) or '-'}")
    print(f"# training batches: {len(batches)} of {batches[0].num_graphs} graphs, {min(sizes)}-{max(sizes)} events; "
          f"step median {1e3 * statistics.median(steps):.1f} ms")
    print(f"# validation batch: {val.num_graphs} graphs, {int(val.pos.shape[0])} events; "
          f"eval forward median {1e3 * statistics.median(fwds):.1f} ms")
    train = profile_model(model, lambda: step(batches[0]), args.repeats)
    inf = profile_model(model, infer, args.repeats)
    print_table(f"# per-stage profile: eval forward of the validation batch; training step on the first "
                f"training batch ({sizes[0]} events); ms, median of {args.repeats} profiled runs",
                model, inf, train, {"infer": 1e3 * statistics.median(fwds),
                                    "train": 1e3 * statistics.median(steps[::len(batches)])})   # the first batch's


if __name__ == "__main__":
    main()
