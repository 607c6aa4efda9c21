"""The inter-set's share of a CCM block's time: the block with GMNN's ``edges`` inter-set
against the same block without one (``inter: none``), calls alternating, per resolution.

    python benchmarks/interset_share.py                       # models_bench's training batch (4 x 5000)
    python benchmarks/interset_share.py --sizes 256,124,4     # one size: C,NODES,GRAPHS

One MixerBlock (CCM, levels 16..64, value_pos, inter_k null: GMNN's defaults) per size, both
blocks with the same seed (the intra-set parameters equal); eval forward (no_grad) and training
forward + backward. Prints each median, the paired median of none / edges and the share
1 - none / edges: the part of the block that the inter-set costs (issue 30's budget: <= 20 %).
The edges block runs twice, as the operators (``CCMMixer.block_impl = "ops"``) and as the one-pass
kernel (``"kernel"``, :func:`gmnn.ops.ccm_edges`), all three calls round-robin, the order rotating;
``kernel x`` is the paired median of ops / kernel (the kernel's speed-up of the edges block).
Not part of the package: a measurement for docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import statistics
import time

import torch

from compile_probe import block_setup  # noqa: E402
from gmnn.models.neighbourhood import Neighbourhood  # noqa: E402

# models_bench's training batch (4 x 5000 events) at each resolution: width, nodes, graphs
SIZES = "32,20000,4;64,5000,4;128,1252,4;256,316,4;512,80,4"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default=SIZES, help="C,NODES,GRAPHS;... (default: models_bench's training batch)")
    ap.add_argument("--repeats", type=int, default=6)
    args = ap.parse_args(argv)
    print(f"# interset_share: {torch.get_num_threads()} thread(s), {args.repeats} round-robin calls per row; "
          "share = 1 - (block without inter-set) / (block with it), paired median; load avg "
          f"{os.getloadavg()[0]:.1f}")
    print(f"{'C':>4} {'nodes':>6} {'mode':>5} {'ops ms':>8} {'kernel ms':>9} {'none ms':>8} {'kernel x':>8} "
          f"{'share ops':>9} {'share kernel':>12}")
    for spec in args.sizes.split(";"):
        c, n, g = (int(v) for v in spec.split(","))
        pos, batch, with_inter, x = block_setup(c, n, g, value_pos=True)
        without = block_setup(c, n, g, value_pos=True, inter="none")[2]
        nbrs = Neighbourhood.query(pos, batch, 64)
        for mode in ("eval", "train"):
            def run(block, impl, mode=mode):
                block.mixer.block_impl = impl
                block.train(mode == "train")
                if mode == "eval":
                    with torch.no_grad():
                        block(x, nbrs)
                    return
                x.grad = None
                block(x, nbrs).sum().backward()

            calls = [lambda: run(with_inter, "ops"), lambda: run(with_inter, "kernel"), lambda: run(without, "ops")]
            for f in calls:   # warm-up: the map's caches, numba's first calls
                f()
            t = [[], [], []]
            for r in range(args.repeats):
                for q in range(3):
                    v = (q + r) % 3
                    t0 = time.perf_counter()
                    calls[v]()
                    t[v].append(time.perf_counter() - t0)
            med = [1e3 * statistics.median(ts) for ts in t]
            speed = statistics.median(a / b for a, b in zip(t[0], t[1]))
            share = [1 - statistics.median(b / a for a, b in zip(t[i], t[2])) for i in (0, 1)]
            print(f"{c:>4} {n:>6} {mode:>5} {med[0]:>8.1f} {med[1]:>9.1f} {med[2]:>8.1f} {speed:>8.2f} "
                  f"{share[0]:>9.0%} {share[1]:>12.0%}")

if __name__ == "__main__":
    main()
