"""GMNN with the fused edge inter-set kernel against the tensor path it replaced, in one run.

    python benchmarks/edge_mix_bench.py                 # forward of 1 x 10000 events, train step 4 x 5000
    python benchmarks/edge_mix_bench.py --threads 1 --cpu-time --impls torch,kernels
    python benchmarks/edge_mix_bench.py --impls no_gsum,kernels      # the gather-sum backward kernel
    python benchmarks/edge_mix_bench.py --impls b3a5f72,kernels --threads 2 --repeats 6   # the kernel rules
    python benchmarks/edge_mix_bench.py --threads 2 --blocks --repeats 5  # one CCM block per resolution, each kernel

Both paths compute the same function (tests/models/test_edge_mix_kernel.py, test_score_fold_kernel.py); only
``CCMMixer.edge_impl`` and ``IntraSet.score_impl`` differ. Forward (eval, ``torch.inference_mode``) and training
step (forward, cross-entropy, backward, SGD) are timed round-robin with a pykdtree
k = 64 query on the same 10000 points, so a loaded machine slows all of them alike:
``/kd`` is each median over the query's median. Prints the max |difference| of the
outputs and of the gradients between the paths as well. ``--blocks``: instead, one
GMNN block (MixerBlock with CCM) at each resolution's width and the training batch's node
count, training forward + backward and eval forward, the tensor paths against each kernel
alone (what ``gmnn.ops.edge_mix.pays`` and the score kernel's default were chosen from).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch


from models_bench import graph, kdtree_query  # noqa: E402

from gmnn.models import GMNN, CCMMixer  # noqa: E402
from gmnn.ops import GatherSum  # noqa: E402
from gmnn.models.mixers import IntraSet, InverseMixing  # noqa: E402
from torch_geometric.data import Batch  # noqa: E402

IMPLS = ("torch", "edge", "kernels", "no_gsum", "b3a5f72")
CLOCK = time.perf_counter


def set_impl(model, impl: str, training: bool) -> None:
    """``torch``: the tensor paths (main before issue 14's kernels); ``edge``: the edge inter-set
    kernel forced everywhere, scores on the tensor path; ``kernels``: the defaults (``auto``: the
    edge kernel where gmnn.ops.edge_mix.pays says it is faster, the gather-sum backward and
    weighted-scatter kernels; the grouped edge path elsewhere); ``no_gsum``: the defaults but the gather-sum backward on its
    chunked tensor path; ``b3a5f72``: the rules of main at that commit (score and edge kernels
    at H <= 4 in training, H <= 8 in eval; InverseMixing's tensor form with gradients)."""
    if impl not in IMPLS:
        raise SystemExit(f"--impls: expected names among {IMPLS}, got {impl!r}")
    GatherSum.backward_impl = "auto" if impl in ("edge", "kernels", "b3a5f72") else "torch"
    InverseMixing.scatter_impl = "auto" if impl in ("edge", "kernels", "no_gsum") else "torch"
    old_rule = lambda heads: "kernel" if heads <= (4 if training else 8) else "torch"  # noqa: E731
    for m in model.modules():
        if isinstance(m, CCMMixer):
            m.edge_impl = old_rule(m.intra.heads) if impl == "b3a5f72" else \
                {"torch": "torch", "edge": "kernel", "kernels": "auto", "no_gsum": "auto"}[impl]
        if isinstance(m, IntraSet):
            m.score_impl = old_rule(m.heads) if impl == "b3a5f72" and m.impl == "fused" else "torch"


def blocks(repeats: int, inter_ks) -> None:
    """One CCM block per resolution at the training batch's node counts (4 x 5000 events),
    training forward + backward and eval forward: the tensor paths, the edge kernel alone, the
    grouped edge path alone and the score kernel alone, each as a median and as the median of
    paired ratios."""
    from gmnn.models.neighbourhood import Neighbourhood
    from gmnn.models.unet import MixerBlock

    print(f"# one CCM block, {torch.get_num_threads()} thread(s), load avg {_load():.1f}, "
          f"{'CPU' if CLOCK is time.process_time else 'wall'} ms, median of {repeats} (x: paired speed-up)")
    print(f"{'C':>4} {'nodes':>6} {'H':>3} {'inter_k':>7} {'mode':>5} {'tensors':>8} {'edge kernel':>15} "
          f"{'edge grouped':>15} {'score kernel':>15}")
    combos = {"tensors": ("torch", "torch"), "edge": ("kernel", "torch"), "grouped": ("grouped", "torch"),
              "score": ("torch", "kernel")}
    for C, n in [(32, 20000), (64, 5000), (128, 1250), (256, 316), (512, 80)]:
        for ik in inter_ks:
            torch.manual_seed(0)
            pos = torch.rand(n, 3)
            nb = Neighbourhood.query(pos, torch.zeros(n, dtype=torch.long), 64)
            nb.inverse(64), nb.inverse(16), nb.rel   # noqa: B018  (the stage's shared caches)
            blk = MixerBlock(C, "ccm", [16, 32, 48, 64], {"norm": "batch", "inter_k": ik})
            x = torch.randn(n, C, requires_grad=True)
            for mode in ("train", "eval"):
                ts = {c: [] for c in combos}
                for rep in range(repeats + 1):       # the first round warms up
                    for c, (edge, score) in combos.items():
                        blk.mixer.edge_impl, blk.mixer.intra.score_impl = edge, score
                        blk.train(mode == "train")
                        with torch.inference_mode(mode == "eval"):
                            t0 = CLOCK()
                            y = blk(x, nb)
                            if mode == "train":
                                y.sum().backward()
                            dt = CLOCK() - t0
                        if rep:
                            ts[c].append(dt)
                med = {c: statistics.median(v) * 1e3 for c, v in ts.items()}
                x_of = {c: statistics.median(a / b for a, b in zip(ts["tensors"], ts[c])) for c in combos if c != "tensors"}
                print(f"{C:>4} {n:>6} {C // 8:>3} {str(ik):>7} {mode:>5} {med['tensors']:>8.0f} "
                      + " ".join(f"{med[c]:>7.0f} ({x_of[c]:.2f}x)" for c in ("edge", "grouped", "score")))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=10000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--impls", default=",".join(IMPLS))
    p.add_argument("--cpu-time", action="store_true",
                   help="time the process's CPU seconds instead of wall time (steadier on a loaded machine; "
                        "with --threads 1 it is the work done)")
    p.add_argument("--blocks", action="store_true", help="one CCM block per resolution instead")
    p.add_argument("--inter-k", default="none,16", help="GMNN's mixer_args.inter_k values, one run each (none: all slots)")
    a = p.parse_args(argv)
    global CLOCK
    CLOCK = time.process_time if a.cpu_time else time.perf_counter
    if a.threads:
        torch.set_num_threads(a.threads)
    if a.blocks:
        blocks(a.repeats, [None if v == "none" else int(v) for v in a.inter_k.split(",")])
        return
    for ik in [None if v == "none" else int(v) for v in a.inter_k.split(",")]:
        compare(a.impls.split(","), a.n, a.repeats, ik)


def compare(impls, n: int, repeats: int, inter_k) -> None:
    """The whole GMNN (``mixer_args.inter_k`` = inter_k), forward and training step, per impl."""
    torch.manual_seed(0)
    model = GMNN(num_classes=16, mixer_args={"inter_k": inter_k})  # merged into the variant's mixer node
    seq = graph(n, 1)          # models_bench's graphs and baseline
    kd_query = kdtree_query(seq.pos)
    train = Batch.from_data_list([graph(n // 2, 100 + i) for i in range(4)])
    y = torch.randint(0, 16, (train.num_nodes,), generator=torch.Generator().manual_seed(0))
    opt = torch.optim.SGD(model.parameters(), lr=0.0)   # lr 0: every repeat trains the same weights
    state = copy.deepcopy(model.state_dict())   # each call starts from the same norms' statistics
    times = {("kd", ""): []}
    outs = {}

    def fwd(impl):
        model.load_state_dict(state)
        model.eval()
        set_impl(model, impl, training=False)
        with torch.inference_mode():
            t0 = CLOCK()
            out = model(seq)
            return CLOCK() - t0, out

    def step(impl):
        model.load_state_dict(state)
        model.train()
        set_impl(model, impl, training=True)
        torch.manual_seed(0)
        t0 = CLOCK()
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(model(train), y)
        loss.backward()
        opt.step()
        dt = CLOCK() - t0
        return dt, [q.grad.clone() for q in model.parameters() if q.grad is not None]

    for impl in impls:   # warm-up (numba compiles or loads its cache)
        fwd(impl)
        step(impl)
    for _ in range(repeats):
        for impl in impls:
            dt, outs[("fwd", impl)] = fwd(impl)
            times.setdefault(("fwd", impl), []).append(dt)
            t0 = CLOCK()
            kd_query()
            times[("kd", "")].append(CLOCK() - t0)
            dt, outs[("train", impl)] = step(impl)
            times.setdefault(("train", impl), []).append(dt)
    kd = statistics.median(times[("kd", "")])
    print(f"# edge_mix_bench: GMNN inter_k={inter_k}, {torch.get_num_threads()} thread(s), load avg {_load():.1f}, "
          f"{'CPU' if CLOCK is time.process_time else 'wall'} time, "
          f"pykdtree k=64 median {kd * 1e3:.1f} ms (in-run baseline)")
    print(f"{'what':<8} {'impl':<8} {'median ms':>10} {'min ms':>8} {'/kd':>6}")
    for (what, impl), ts in times.items():
        if what == "kd":
            continue
        med = statistics.median(ts)
        print(f"{what:<8} {impl:<8} {med * 1e3:>10.1f} {min(ts) * 1e3:>8.1f} {med / kd:>6.1f}")
    ref = impls[0]
    for got in impls[1:]:
        d_out = (outs[("fwd", ref)] - outs[("fwd", got)]).abs().max().item()
        d_grad = max((g1 - g2).abs().max().item() for g1, g2 in zip(outs[("train", ref)], outs[("train", got)]))
        g_max = max(g.abs().max().item() for g in outs[("train", ref)])
        for what in ("fwd", "train"):
            r = statistics.median(times[(what, ref)]) / statistics.median(times[(what, got)])
            paired = statistics.median(a / b for a, b in zip(times[(what, ref)], times[(what, got)]))
            print(f"# {what}: {got} {r:.2f}x faster than {ref} (medians; paired rounds: {paired:.2f}x)")
        print(f"# max |out {ref} - out {got}| = {d_out:.2e}; max |gradient difference| {d_grad:.2e} "
              f"(largest gradient {g_max:.2e})")


def _load() -> float:
    try:
        import os

        return os.getloadavg()[0]
    except OSError:
        return float("nan")


if __name__ == "__main__":
    main()
