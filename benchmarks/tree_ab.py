"""Two source trees of gmnn against each other, paired call by call, in two lock-stepped processes.

    python benchmarks/tree_ab.py /work/old_tree /work/new_tree --rounds 3
    python benchmarks/tree_ab.py /work/old_tree /work/new_tree --threads 1 -- ++model.backbone.mixer.inter_k=16
    python benchmarks/tree_ab.py . . --set-b gmnn.models.mixers:CCMMixer.block_impl=ops   # one tree, two settings

``switch_ab.py`` pairs two settings inside one process; two commits cannot share one, so this
starts one worker per tree (``PYTHONPATH`` and cwd set to it; each builds ``python train.py
<overrides>`` with its own code as ``learning_probe.build_run`` does: the module, its losses
and the data set up for fitting) and has them take turns: per round and training
batch one full ``training_step`` of the LightningModule (forward, the semantic and instance
losses, the metrics update; ``self.log`` stubbed) + backward + AdamW step in each tree, then
the validation step of each validation batch (eval mode, ``torch.inference_mode``, as
Lightning runs it), the order alternating. Only one worker computes at a time, so both meet
the same load within seconds; on this VM separate runs swing by up to 2x between hours.
Prints the medians and the median of the paired ratios B / A with their quartiles (above 1:
tree A is the faster); the first round is a warm-up (it also compiles the numba kernels of a
tree whose cache is cold). Not part of the package: a measurement for docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path


def apply_settings(settings) -> None:
    """``module:Class.attr=value`` (true / false / none / integers parsed), set before the build."""
    import importlib

    for text in settings:
        target, sep, value = text.partition("=")
        module, colon, path = target.partition(":")
        cls_name, dot, attr = path.rpartition(".")
        if not (sep and colon and dot):
            raise SystemExit(f"--set-a / --set-b: expected module:Class.attribute=VALUE, got {text!r}")
        cls = getattr(importlib.import_module(module), cls_name)
        if not hasattr(cls, attr):
            raise SystemExit(f"--set-a / --set-b: {module}.{cls_name} has no attribute {attr!r}")
        parsed = {"true": True, "false": False, "none": None}.get(value, value)
        if isinstance(parsed, str) and parsed.lstrip("-").isdigit():
            parsed = int(parsed)
        setattr(cls, attr, parsed)


def worker(overrides, seed: int, n_train: int, settings) -> None:
    """Reads commands from stdin (``train I`` / ``val I`` / ``quit``), answers one JSON line each."""
    import torch

    apply_settings(settings)

    from gmnn.training.config import compose
    from gmnn.training.train import build_module, instantiate_clearly, validate_config

    t0 = time.perf_counter()
    cfg = compose("train", ["output_dir=/tmp/tree_ab", "data.progress=false"] + list(overrides))
    validate_config(cfg)
    torch.manual_seed(seed)
    module = build_module(cfg)
    t1 = time.perf_counter()
    dm = instantiate_clearly(cfg.data, "data", _convert_="all")
    dm.prepare_data()
    dm.setup("fit")
    module.criterion.weights_from_data(dm)
    t2 = time.perf_counter()
    module.log = lambda *a, **k: None  # no trainer: Lightning's logging is out of the measurement
    train = [b for i, b in enumerate(dm.train_dataloader()) if n_train is None or i < n_train]
    val = list(dm.val_dataloader())
    opt = torch.optim.AdamW(module.parameters(), lr=1e-3, weight_decay=0.01)
    out = sys.stdout
    sys.stdout = sys.stderr
    print(json.dumps({"build_s": t1 - t0, "data_s": t2 - t1, "train_batches": len(train), "val_batches": len(val),
                      "threads": torch.get_num_threads(), "events": [int(b.num_nodes) for b in train]}),
          file=out, flush=True)
    for line in sys.stdin:
        cmd, _, arg = line.strip().partition(" ")
        if cmd == "quit":
            break
        i = int(arg)
        w0, c0 = time.perf_counter(), time.process_time()
        if cmd == "train":
            module.train()
            loss = module.training_step(train[i], i)
            opt.zero_grad()
            loss.backward()
            opt.step()
        elif cmd == "val":
            module.eval()
            with torch.inference_mode():
                module.validation_step(val[i], i)
        else:
            raise SystemExit(f"tree_ab worker: unknown command {cmd!r}")
        print(json.dumps({"wall": time.perf_counter() - w0, "cpu": time.process_time() - c0}), file=out, flush=True)


def start(tree: str, settings, args) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=tree)
    if args.threads:
        env["OMP_NUM_THREADS"] = str(args.threads)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--seed", str(args.seed),
           *(["--train-batches", str(args.train_batches)] if args.train_batches is not None else []),
           *(f"--set-a={s}" for s in settings), "--", *args.overrides]
    return subprocess.Popen(cmd, cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def ask(proc: subprocess.Popen, command: str) -> dict:
    proc.stdin.write(command + "\n")
    proc.stdin.flush()
    line = proc.stdout.readline()
    if not line:
        raise SystemExit(f"tree_ab: a worker died on {command!r} (its stderr is above)")
    return json.loads(line)


def summary(label: str, a, b) -> str:
    r = [y / x for x, y in zip(a, b)]
    q = statistics.quantiles(r, n=4) if len(r) > 1 else [r[0]] * 3
    return (f"{label:22s} A {1e3 * statistics.median(a):8.1f} ms   B {1e3 * statistics.median(b):8.1f} ms   "
            f"B/A paired median {statistics.median(r):.3f} (quartiles {q[0]:.3f}-{q[2]:.3f}, n = {len(r)})")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--train-batches", type=int, default=None,
                    help="training batches per round (default: an epoch's, 9 in the default run)")
    ap.add_argument("--threads", type=int, default=None, help="OMP_NUM_THREADS of both workers (default: torch's)")
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--set-a", action="append", default=[], metavar="module:Class.attr=VALUE",
                    help="a class attribute set in worker A before the build (repeatable), e.g. an implementation switch")
    ap.add_argument("--set-b", action="append", default=[], metavar="module:Class.attr=VALUE", help="the same for B")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("rest", nargs="*", metavar="TREE_A TREE_B [-- OVERRIDES]",
                    help="the two source trees (git worktrees of two commits), then Hydra overrides of conf/train.yaml")
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args.rest, args.seed, args.train_batches, args.set_a)
    args.trees, args.overrides = args.rest[:2], args.rest[2:]
    if len(args.trees) != 2 or not all(Path(t, "gmnn").is_dir() for t in args.trees):
        raise SystemExit(f"trees: expected two source trees with a gmnn/ folder, got {args.trees}")
    if args.rounds < 1:
        raise SystemExit(f"--rounds: expected >= 1, got {args.rounds}")
    procs = [start(t, s, args) for t, s in zip(args.trees, (args.set_a, args.set_b))]
    heads = [json.loads(p.stdout.readline() or "null") for p in procs]
    if None in heads:
        raise SystemExit("tree_ab: a worker failed to start (its stderr is above)")
    for name, tree, head, sets in zip("AB", args.trees, heads, (args.set_a, args.set_b)):
        print(f"# tree {name} = {tree} {' '.join(sets)}: build {head['build_s']:.2f} s, data setup "
              f"{head['data_s']:.2f} s, {head['threads']} thread(s), {head['train_batches']} training batches "
              f"({head['events']} events), {head['val_batches']} validation batches")
    if heads[0]["events"] != heads[1]["events"]:
        print("# note: the trees' training batches differ in size")
    calls = [f"train {i}" for i in range(heads[0]["train_batches"])] + [f"val {i}" for i in range(heads[0]["val_batches"])]
    times = {c.split()[0]: ([], [], [], []) for c in calls}
    for rnd in range(args.rounds + 1):
        for j, call in enumerate(calls):
            order = (0, 1) if (rnd + j) % 2 == 0 else (1, 0)
            got = {s: ask(procs[s], call) for s in order}
            if rnd:
                wa, wb, ca, cb = times[call.split()[0]]
                wa.append(got[0]["wall"]), wb.append(got[1]["wall"]), ca.append(got[0]["cpu"]), cb.append(got[1]["cpu"])
    for p in procs:
        p.stdin.write("quit\n")
        p.stdin.flush()
        p.wait()
    print(f"# {args.rounds} rounds after a warm-up; overrides: {' '.join(args.overrides) or '-'}")
    for kind, (wa, wb, ca, cb) in times.items():
        print(summary(f"{kind} step wall", wa, wb))
        print(summary(f"{kind} step cpu", ca, cb))
        print(f"{kind:5s} per round: A {sum(wa) / args.rounds:.2f} s, B {sum(wb) / args.rounds:.2f} s (wall)")


if __name__ == "__main__":
    main()
