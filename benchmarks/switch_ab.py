"""Two settings of a class attribute against each other in one process, paired call by call.

    python benchmarks/switch_ab.py gmnn.models.neighbourhood:Neighbourhood.trim=true,false
    python benchmarks/switch_ab.py gmnn.models.mixers:CCMMixer.edge_impl=auto,grouped --rounds 6
    python benchmarks/switch_ab.py gmnn.models.neighbourhood:Neighbourhood.trim=true,false --block 256,31,4
    python benchmarks/switch_ab.py gmnn.models.neighbourhood:Neighbourhood.trim=true,false -- ++model.backbone.mixer.inter_k=16
    python benchmarks/switch_ab.py gmnn.models.unet:MixerBlock.compile_from=none,256 --bench 10000

The implementation switches (``Neighbourhood.trim``, ``CCMMixer.edge_impl``,
``IntraSet.score_impl``, ``InverseMixing.scatter_impl``, ...) have no config key; this sets
one to its first value (A) or its second (B) around each call. On this VM separate runs
swing by up to 2x between hours, so only such pairs resolve a change of a few per cent.

Default: the default run's batches (``conf/train.yaml`` with the Hydra overrides after
``--``, as ``python train.py``): two copies of one model, each with its own AdamW; per round
and batch a training step of each, then an eval forward of the validation batch of each,
back to back, the order alternating. ``--block C,NODES,GRAPHS``: one CCM MixerBlock of
width C over GRAPHS graphs of NODES / GRAPHS uniform random points (k = 64; a graph shorter
than that is padded), eval forward and training forward + backward. ``--bench N``: models_bench's
forward of one N-event graph and training step on 4 x N/2 events (``--variant``). Values
true / false / none and integers are parsed. Prints the medians and
the median of the paired ratios B / A (above 1: A is the faster) with their quartiles; the
first round is a warm-up. Not part of the package: a measurement for docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import copy
import importlib
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))  # learning_probe, compile_probe


def parse_switch(text: str):
    """``module:Class.attr=a,b`` -> (class, attribute name, (a, b)); true/false and integers parsed."""
    target, sep, values = text.partition("=")
    module, colon, path = target.partition(":")
    cls_name, dot, attr = path.rpartition(".")
    pair = values.split(",")
    if not (sep and colon and dot and len(pair) == 2):
        raise SystemExit(f"switch: expected module:Class.attribute=A,B, got {text!r}")
    cls = getattr(importlib.import_module(module), cls_name)
    if not hasattr(cls, attr):
        raise SystemExit(f"switch: {module}.{cls_name} has no attribute {attr!r}")

    def value(v):
        if v in ("true", "false"):
            return v == "true"
        if v == "none":
            return None
        try:
            return int(v)
        except ValueError:
            return v

    return cls, attr, tuple(value(v) for v in pair)


def timed(switch, setting, fn) -> float:
    cls, attr, values = switch
    old = getattr(cls, attr)
    setattr(cls, attr, values[setting])
    try:
        t0 = time.perf_counter()
        fn()
        return time.perf_counter() - t0
    finally:
        setattr(cls, attr, old)


def run_calls(switch, calls, rounds: int):
    """calls: {label: [(fn_for_A, fn_for_B), ...]}; returns {label: (times A, times B, ratios)}."""
    out = {label: ([], [], []) for label in calls}
    for rnd in range(rounds + 1):
        for label, pairs in calls.items():
            for i, fns in enumerate(pairs):
                order = (0, 1) if (rnd + i) % 2 == 0 else (1, 0)
                t = {s: timed(switch, s, fns[s]) for s in order}
                if rnd:
                    a, b, r = out[label]
                    a.append(t[0])
                    b.append(t[1])
                    r.append(t[1] / t[0])
    return out


def run_batches(overrides, seed):
    from learning_probe import build_run

    cfg, model, criterion, dm = build_run(overrides, seed, "outputs/switch_ab")
    batches = [b for _, b in zip(range(4), dm.train_dataloader())]
    val = next(iter(dm.val_dataloader()))
    models = [model, copy.deepcopy(model)]
    opts = [torch.optim.AdamW(m.parameters(), lr=1e-3) for m in models]

    def step(s, b):
        def fn():
            m = models[s].train()
            loss = criterion(m(b), b.y)
            opts[s].zero_grad()
            loss.backward()
            opts[s].step()
        return fn

    def infer(s):
        def fn():
            m = models[s].eval()
            with torch.inference_mode():
                m(val)
        return fn

    desc = f"the default run's batches ({len(batches)} x {batches[0].num_graphs} graphs; overrides: " \
           f"{' '.join(overrides) or '-'})"
    return desc, {"training step": [(step(0, b), step(1, b)) for b in batches],
                  "eval forward": [(infer(0), infer(1))]}


def run_bench(n: int, variant: str):
    """models_bench's graphs: the forward of one n-event graph, a training step on 4 x n/2."""
    from models_bench import build, graph
    from torch_geometric.data import Batch

    torch.manual_seed(0)
    model = build(variant)
    one = Batch.from_data_list([graph(n, 1)])
    train = Batch.from_data_list([graph(n // 2, 100 + i) for i in range(4)])
    labels = torch.randint(0, 16, (train.pos.shape[0],), generator=torch.Generator().manual_seed(3))
    opt = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9)

    def infer():
        model.eval()
        with torch.inference_mode():
            model(one)

    def step():
        model.train()
        opt.zero_grad()
        torch.nn.functional.cross_entropy(model(train), labels).backward()
        opt.step()

    return f"models_bench's {variant}: forward of 1 x {n} events, training step 4 x {n // 2}", \
        {"eval forward": [(infer, infer)], "training step": [(step, step)]}


def run_block(spec):
    from compile_probe import block_setup
    from gmnn.models.neighbourhood import Neighbourhood

    try:
        channels, nodes, graphs = (int(v) for v in spec.split(","))
    except ValueError:
        raise SystemExit(f"--block: expected C,NODES,GRAPHS, got {spec!r}") from None
    pos, batch, block, x = block_setup(channels, nodes, graphs, value_pos=True)   # GMNN's values

    def infer():
        block.eval()
        with torch.no_grad():
            block(x, Neighbourhood.query(pos, batch, 64))

    def train():
        block.train()
        x.grad = None
        block(x, Neighbourhood.query(pos, batch, 64)).sum().backward()

    return f"one CCM block, C = {channels}, {graphs} graph(s) of {nodes} nodes in all", \
        {"eval forward": [(infer, infer)] * 4, "training fwd + bwd": [(train, train)] * 4}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("switch", help="module:Class.attribute=A,B")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--block", default=None, help="C,NODES,GRAPHS: one CCM block instead of the run's batches")
    ap.add_argument("--bench", type=int, default=None, metavar="N",
                    help="models_bench's graphs instead (forward of N events, training step 4 x N/2)")
    ap.add_argument("--variant", default="gmnn", help="with --bench: a models_bench variant (gmnn@inter_k=16, ...)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of conf/train.yaml (after --)")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        raise SystemExit(f"--rounds: expected >= 1, got {args.rounds}")
    switch = parse_switch(args.switch)
    desc, calls = run_block(args.block) if args.block else run_bench(args.bench, args.variant) if args.bench \
        else run_batches(args.overrides, args.seed)
    cls, attr, values = switch
    print(f"# switch_ab: {cls.__name__}.{attr} A = {values[0]!r} against B = {values[1]!r}; {desc}; "
          f"{torch.get_num_threads()} thread(s), {args.rounds} rounds after a warm-up")
    for label, (a, b, r) in run_calls(switch, calls, args.rounds).items():
        q = statistics.quantiles(r, n=4) if len(r) > 1 else [r[0]] * 3
        print(f"{label:20s} A {1e3 * statistics.median(a):8.2f} ms   B {1e3 * statistics.median(b):8.2f} ms   "
              f"B/A paired median {statistics.median(r):.3f} (quartiles {q[0]:.3f}-{q[2]:.3f}, n = {len(r)})")


if __name__ == "__main__":
    main()
