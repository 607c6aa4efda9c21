"""Streaming prediction throughput: real-time factor of GMNN at given event rates.

    python benchmarks/predict_bench.py                       # 360 k ev/s and ESD's rates
    python benchmarks/predict_bench.py --rates 360000 --duration 0.3 --threads 1
    python benchmarks/predict_bench.py --batch-size 1        # one window per forward

For each rate, a recording of ``--duration`` seconds (uniform random pixels of a
346 x 260 sensor, time-sorted, 50 % ON) goes through ``Segmenter.predict`` with an
untrained default GMNN, 100 ms windows, ``n_max`` 10000 nodes per window (the
paper's N_max): real-time factor (RTF) = stream duration / wall time (> 1: faster than
the camera). The in-run baseline is one pykdtree k = 64 query on 10000 of the events,
timed in the same run (its ratio makes figures comparable across machines and loads).
Each recording runs twice per round, alternating: with the eval groups side by side
(``gmnn.models.eval_groups``, the default: the windows of a forward run on the threads
at one torch thread each) and with ``eval_groups.PARALLEL`` off (one window after
another, each on all threads); "x" is the paired speed-up of the first.
Rates: 360 k ev/s (the performance issue's stream), 216 k ev/s (a real ESD window:
21.6 k events / 100 ms) and 110 k ev/s (the synthetic dataset's mean window).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import psutil
import torch


from gmnn.data.events import make_events  # noqa: E402
from gmnn.inference import Segmenter  # noqa: E402
from gmnn.models import GMNN, eval_groups  # noqa: E402

def recording(rate: float, duration_s: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = int(rate * duration_s)
    return make_events(rng.integers(0, 346, n), rng.integers(0, 260, n),
                       np.sort(rng.integers(0, int(duration_s * 1e6), n)), rng.integers(0, 2, n))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rates", default="360000,216000,110000", help="events per second, comma-separated")
    p.add_argument("--duration", type=float, default=0.8, help="seconds of stream per rate (0.8: one batch of 8 windows)")
    p.add_argument("--n-max", type=int, default=10000)
    p.add_argument("--batch-size", type=int, default=8, help="windows per forward (predict.py's default)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None)
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    seg = Segmenter(GMNN(num_classes=16), 16, n_max=args.n_max, batch_size=args.batch_size)
    from pykdtree.kdtree import KDTree

    pts = np.random.default_rng(1).random((10000, 3)).astype(np.float32)
    rates = [float(r) for r in args.rates.split(",") if r.strip()]
    streams = {r: recording(r, args.duration, seed=i) for i, r in enumerate(rates)}
    seg.predict(streams[rates[0]][: int(rates[0] * 0.1)])  # warm-up: lazy compilation, allocator
    times = {(r, par): [] for r in rates for par in (True, False)}
    kd = []
    for rnd in range(args.repeats):  # round-robin, so that load changes hit every row alike
        t0 = time.perf_counter()
        KDTree(pts, leafsize=16).query(pts, k=64, sqr_dists=True)
        kd.append(time.perf_counter() - t0)
        for r in rates:
            for par in ((True, False) if rnd % 2 == 0 else (False, True)):
                eval_groups.PARALLEL = par
                t0 = time.perf_counter()
                seg.predict(streams[r])
                times[r, par].append(time.perf_counter() - t0)
    eval_groups.PARALLEL = True
    kd_ms = 1e3 * statistics.median(kd)
    print(f"# predict_bench: torch {torch.__version__}, {torch.get_num_threads()} thread(s), "
          f"load avg {psutil.getloadavg()[0]:.1f}; GMNN untrained, 100 ms windows, n_max {args.n_max}, "
          f"batch_size {args.batch_size}; {args.duration} s per rate; median of {args.repeats}")
    print(f"# in-run baseline: pykdtree k=64 query on 10000 points, median {kd_ms:.1f} ms")
    print(f"{'':19}{'side by side (default)':>34}{'one window after another':>34}")
    print(f"{'events/s':>10}{'events':>9}" + f"{'wall s':>9}{'ms/window':>11}{'/kd':>6}{'RTF':>8}" * 2 + f"{'x':>7}")
    windows = max(1, int(np.ceil(args.duration / 0.1)))
    for r in rates:
        row = f"{r:>10.0f}{len(streams[r]):>9}"
        for par in (True, False):
            wall = statistics.median(times[r, par])
            per = 1e3 * wall / windows
            row += f"{wall:>9.2f}{per:>11.1f}{per / kd_ms:>6.1f}{args.duration / wall:>8.2f}"
        paired = statistics.median(b / a for a, b in zip(times[r, True], times[r, False]))
        print(row + f"{paired:>7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
