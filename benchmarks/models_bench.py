"""Speed of the model variants and of fused vs reference CCM, printed as one table.

    python benchmarks/models_bench.py                    # all variants, defaults below
    python benchmarks/models_bench.py --quick            # smaller batch mode, fewer repeats
    python benchmarks/models_bench.py --threads 1 --variants gmnn,gtnn
    python benchmarks/models_bench.py --quick --no-ccm --variants evsegnet,ess   # frame baselines
    python benchmarks/models_bench.py --profile --variants gmnn,gtnn   # + per-stage table of gmnn
    python benchmarks/models_bench.py --quick --no-ccm --variants gmnn,gmnn@inter_k=16   # mixer_args changed

Columns (eval mode under torch.inference_mode unless said otherwise):
  seq ms       forward of one N-event graph (batch 1, "sequential mode"), median and
               minimum of repeats run round-robin over the variants
  batch ms     forward of G graphs batched together ("batch mode"; sizes uniform in
               [lo, hi] events, seeded), total, and per graph; /seq: batch time over
               the time of the same G graphs run one by one (<= 1: batching pays)
  train ms     one training step (forward, cross-entropy, backward, SGD step) on a
               batch of 4 graphs of N/2 events each, median
  peak MB      peak resident-memory growth during each measurement (psutil sampling
               every 2 ms, so short spikes may be missed; RSS, not torch allocations)
  /kd          the time over one pykdtree k = 64 query on the same 10000 points (the
               sequential graph), timed round-robin with the sequential forwards: the
               in-run baseline that makes figures comparable across loaded machines
  gtnn/x       how many times faster than gtnn (the Point Transformer U-Net built from
               torch-geometric's PointTransformerConv) in the same run
--profile adds the per-stage table of the first variant (benchmarks/stage_profile.py):
inference forward of the N-event graph and the training step's forward and backward.
The CCM rows time one CCM mixer (C = 32, levels 16..64, inter-set at k = 16) on
the N-event graph: fused (one kNN query at k = 64, one weighted sum) vs the
per-level reference (a kNN query and a softmax per level, plus its inter-set
query), kNN included, and the mixing alone on precomputed neighbourhoods; the
four are run alternately and the speed-up is the median of paired ratios.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import psutil
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))  # stage_profile

from torch_geometric.data import Batch, Data  # noqa: E402

from gmnn.models import ESS, GMNN, GTNN, CCMMixer, CCMReferenceMixer, EVSegNet, PointMixerNet, count_parameters  # noqa: E402
from gmnn.models.neighbourhood import Neighbourhood  # noqa: E402

VARIANTS = {"gmnn": GMNN, "pointmixer": PointMixerNet, "gtnn": GTNN, "evsegnet": EVSegNet, "ess": ESS}


class PeakRSS:
    """Peak RSS growth (MB) over a block, by sampling in a thread."""

    def __init__(self, every_s: float = 0.002):
        self.proc, self.every = psutil.Process(), every_s

    def __enter__(self):
        self.base = self.peak = self.proc.memory_info().rss
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self.proc.memory_info().rss)
            time.sleep(self.every)

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self.proc.memory_info().rss)
        self.mb = (self.peak - self.base) / 2**20


def timed(fn, repeats: int):
    """(median seconds, peak MB) of ``repeats`` calls after one warm-up call."""
    fn()
    times = []
    with PeakRSS() as mem:
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    return statistics.median(times), mem.mb


def graph(n: int, seed: int) -> Data:
    g = torch.Generator().manual_seed(seed)
    # p: polarity 0/1, read by the frame baselines only (as the data module's graphs carry it)
    return Data(pos=torch.rand(n, 3, generator=g), p=torch.randint(0, 2, (n,), generator=g))


def build(name):
    """A variant by name; ``gmnn@inter_k=16`` (``@key=value``, several joined by ``@``): with
    those ``mixer_args`` over the variant's own (true / false, integers, floats or strings);
    a key ``down.<key>`` goes to its ``down_args`` instead (``gmnn@value_pos=false@down.value_pos=false``)."""
    base, *pairs = name.split("@")   # main() has checked that base is a variant
    extra = {"mixer_args": {}, "down_args": {}}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"--variants: expected key=value after '@' in {name!r}, got {pair!r}")
        group, key = ("down_args", key[5:]) if key.startswith("down.") else ("mixer_args", key)
        if value in ("true", "false"):
            extra[group][key] = value == "true"
            continue
        for cast in (int, float, str):
            try:
                extra[group][key] = cast(value)
                break
            except ValueError:
                continue
    torch.manual_seed(0)
    if not pairs:
        return VARIANTS[base](num_classes=16)
    if not isinstance(getattr(VARIANTS[base], "DEFAULTS", None), dict):
        raise SystemExit(f"--variants: {base!r} has no mixer node to change ({name!r})")
    # the flat mixer_args / down_args merge into the variant's mixer / down nodes (gmnn.models.convert)
    return VARIANTS[base](num_classes=16, **{g: e for g, e in extra.items() if e})


def kdtree_query(pos: torch.Tensor):
    """One pykdtree k = 64 query of the points among themselves (the in-run baseline)."""
    from pykdtree.kdtree import KDTree

    p = pos.numpy()
    return lambda: KDTree(p, leafsize=16).query(p, k=64, sqr_dists=True)


KD = "pykdtree k=64 query"


def bench_sequential(models, args):
    """Sequential mode, round-robin over the variants (and the kd-tree baseline) so that
    load changes hit all alike."""
    one = graph(args.n, 1)
    fns = dict(models)
    fns[KD] = None
    kd = kdtree_query(one.pos)
    times = {n: [] for n in fns}
    peak = {n: 0.0 for n in fns}
    with torch.inference_mode():
        for m in models.values():
            m.eval()(one)
        kd()
        for _ in range(args.repeats):
            for n, m in fns.items():
                if m is None:
                    t0 = time.perf_counter()
                    kd()
                    times[n].append(time.perf_counter() - t0)
                    continue
                with PeakRSS() as mem:
                    t0 = time.perf_counter()
                    m(one)
                    times[n].append(time.perf_counter() - t0)
                peak[n] = max(peak[n], mem.mb)
    return {n: (statistics.median(t), min(t), peak[n]) for n, t in times.items()}


def bench_variant(name, model, args):
    params = count_parameters(model)
    model.eval()
    g = torch.Generator().manual_seed(2)
    sizes = torch.randint(args.lo, args.hi + 1, (args.graphs,), generator=g).tolist()
    many = Batch.from_data_list([graph(s, 10 + i) for i, s in enumerate(sizes)])

    def infer(d):
        with torch.inference_mode():
            return model(d)

    bat_s, bat_mb = timed(lambda: infer(many), args.batch_repeats)
    singles = [graph(s, 10 + i) for i, s in enumerate(sizes)]
    one_by_one = timed(lambda: [infer(d) for d in singles], args.batch_repeats)[0]

    model.train()
    train = Batch.from_data_list([graph(args.n // 2, 100 + i) for i in range(4)])
    labels = torch.randint(0, 16, (train.pos.shape[0],), generator=g)
    opt = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9)

    def step():
        opt.zero_grad(set_to_none=True)
        torch.nn.functional.cross_entropy(model(train), labels).backward()
        opt.step()

    tr_s, tr_mb = timed(step, args.train_repeats)
    kd = kdtree_query(graph(args.n, 1).pos)
    kd_s = timed(kd, 5)[0]  # the baseline again, right after the training steps
    return dict(kd=kd_s, one_by_one=one_by_one, name=name, params=params, bat=bat_s, bat_mb=bat_mb, per_graph=bat_s / args.graphs,
                train=tr_s, train_mb=tr_mb, events=sum(sizes))


def bench_ccm(args):
    """Fused vs reference CCM, run alternately (paired) so that load changes hit both."""
    from gmnn.ops import masked_softmax, weighted_gather

    torch.manual_seed(0)
    # the summary inter-set at k = 16 (the fold is what this times; ref_mixing_only calls it)
    fused = CCMMixer(32, inter="summary").eval()
    ref = CCMReferenceMixer(32, inter="summary").eval()
    ref.load_state_dict(fused.state_dict())
    d = graph(args.n, 1)
    batch = torch.zeros(args.n, dtype=torch.long)
    x = torch.randn(args.n, 32)
    with torch.inference_mode():
        nb = Neighbourhood.query(d.pos, batch, 64)
        nb.padded, nb.inverse(16)  # noqa: B018  (warm the caches a stage shares between its layers)
        level_nbs = [Neighbourhood.query(d.pos, batch, k) for k in (16, 32, 48, 64)]
        for lnb in level_nbs:
            lnb.padded  # noqa: B018

        def ref_mixing_only():
            # the reference's arithmetic on precomputed per-level maps (its kNN queries left out)
            intra = ref.intra
            prep = intra.score.prepare(x, x, nb)
            values = intra.value(x)
            u = 0
            for l, lnb in enumerate(level_nbs):
                s = intra.score(prep, lnb, slice(None), lnb.k)
                u = u + intra.levels.weight[l] * weighted_gather(values, lnb.idx, masked_softmax(s))
            return u + ref.inter(x, u, level_nbs[0])

        fns = {
            "fused": lambda: fused(x, Neighbourhood.query(d.pos, batch, 64)),
            "reference": lambda: ref(x, Neighbourhood.query(d.pos, batch, 16)),  # queries its own levels
            "fused, mixing only": lambda: fused(x, nb),
            "reference, mixing only": ref_mixing_only,
        }
        err = float((fns["fused"]() - fns["reference"]()).abs().max())
        times = {k: [] for k in fns}
        with PeakRSS() as mem:
            for _ in range(max(args.repeats, 3)):
                for k, f in fns.items():
                    t0 = time.perf_counter()
                    f()
                    times[k].append(time.perf_counter() - t0)
    rows = {k: statistics.median(v) for k, v in times.items()}
    ratios = {
        "incl. kNN": statistics.median(r / f for r, f in zip(times["reference"], times["fused"])),
        "mixing only": statistics.median(r / f for r, f in zip(times["reference, mixing only"],
                                                               times["fused, mixing only"])),
    }
    return rows, ratios, err, mem.mb


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=10000, help="events of the sequential-mode graph")
    p.add_argument("--graphs", type=int, default=40, help="graphs in batch mode")
    p.add_argument("--lo", type=int, default=2000, help="smallest batch-mode graph")
    p.add_argument("--hi", type=int, default=10000, help="largest batch-mode graph")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--batch-repeats", type=int, default=2)
    p.add_argument("--train-repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    p.add_argument("--variants", default="gmnn,pointmixer,gtnn")
    p.add_argument("--quick", action="store_true", help="10 graphs in batch mode, 2 repeats")
    p.add_argument("--no-ccm", action="store_true", help="skip the fused vs reference CCM rows")
    p.add_argument("--profile", action="store_true", help="also print the per-stage table of the first variant")
    p.add_argument("--profile-repeats", type=int, default=3)
    args = p.parse_args(argv)
    if args.quick:
        args.graphs, args.repeats, args.batch_repeats, args.train_repeats = 10, 2, 1, 1
    if args.threads:
        torch.set_num_threads(args.threads)
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    for v in names:
        if v.split("@")[0] not in VARIANTS:
            p.error(f"--variants: unknown variant {v!r}; known: {', '.join(VARIANTS)}")

    models = {v: build(v) for v in names}
    seq = bench_sequential(models, args)
    results = [bench_variant(v, models[v], args) for v in names]
    ccm = None if args.no_ccm else bench_ccm(args)

    kd_ms = seq[KD][0] * 1e3
    print(f"# models_bench: torch {torch.__version__}, {torch.get_num_threads()} thread(s), "
          f"{psutil.cpu_count()} CPU(s), load avg {psutil.getloadavg()[0]:.1f}, "
          f"GOMP_SPINCOUNT {os.environ.get('GOMP_SPINCOUNT') or 'libgomp default'}")
    print(f"# seq: 1 graph of {args.n} events; batch: {args.graphs} graphs of {args.lo}-{args.hi} events "
          f"({results[0]['events'] if results else 0} in all); train: batch of 4 x {args.n // 2} events")
    print(f"# in-run baseline: {KD} on the seq graph, median {kd_ms:.1f} ms (round-robin with seq); "
          "train /kd uses the same query timed right after that variant's training steps")
    width = max([12] + [len(v) + 1 for v in names])
    head = (f"{'variant':<{width}}{'params':>10}{'seq ms':>9}{'(min)':>8}{'/kd':>6}{'gtnn/x':>7}{'MB':>6}"
            f"{'batch ms':>10}{'ms/graph':>10}{'/seq':>6}{'MB':>7}{'train ms':>10}{'/kd':>6}{'MB':>7}")
    print(head)
    print("-" * len(head))
    gt = seq.get("gtnn", (None,))[0]
    for r in results:
        med, best, mb = seq[r["name"]]
        speed = f"{gt / med:>7.1f}" if gt else f"{'':>7}"
        print(f"{r['name']:<{width}}{r['params'] / 1e6:>9.2f}M{med * 1e3:>9.1f}{best * 1e3:>8.1f}{med * 1e3 / kd_ms:>6.1f}"
              f"{speed}{mb:>6.0f}{r['bat'] * 1e3:>10.0f}{r['per_graph'] * 1e3:>10.1f}{r['bat'] / r['one_by_one']:>6.2f}"
              f"{r['bat_mb']:>7.0f}"
              f"{r['train'] * 1e3:>10.0f}{r['train'] / r['kd']:>6.1f}{r['train_mb']:>7.0f}")
    if args.profile and names:
        profile(names[0], models[names[0]], args, seq[names[0]][0], results[0]["train"])
    if ccm is not None:
        print_ccm(args.n, *ccm)
    print("# timings on a shared machine are noisy; rerun on an idle one for reported figures")


def profile(name, model, args, seq_s, train_s):
    """The per-stage table (see benchmarks/stage_profile.py) of one variant."""
    import stage_profile as sp

    one = graph(args.n, 1)
    model.eval()

    def infer():
        with torch.inference_mode():
            model(one)

    f_inf = sp.profile_model(model, infer, args.profile_repeats)
    model.train()
    train = Batch.from_data_list([graph(args.n // 2, 100 + i) for i in range(4)])
    labels = torch.randint(0, 16, (train.pos.shape[0],), generator=torch.Generator().manual_seed(3))
    opt = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9)

    def step():
        opt.zero_grad(set_to_none=True)
        torch.nn.functional.cross_entropy(model(train), labels).backward()
        opt.step()

    f_tr = sp.profile_model(model, step, args.profile_repeats)
    sp.print_table(f"# per-stage profile of {name}: inference forward of 1 x {args.n} events; training step "
                   f"(4 x {args.n // 2} events) forward and backward; ms, median of {args.profile_repeats} "
                   "profiled runs", model, f_inf, f_tr, {"infer": seq_s * 1e3, "train": train_s * 1e3})


def print_ccm(n, ccm, ratios, err, ccm_mb):
    print()
    print(f"{'CCM mixer (C=32, N=%d)' % n:<32}{'ms':>9}   (peak {ccm_mb:.0f} MB over all four)")
    for k, sec in ccm.items():
        print(f"{k:<32}{sec * 1e3:>9.1f}")
    print(f"speed-up fused vs reference (median of paired runs): {ratios['incl. kNN']:.1f}x incl. kNN, "
          f"{ratios['mixing only']:.1f}x mixing only (max |fused - reference| = {err:.2e}, float32)")


if __name__ == "__main__":
    main()
