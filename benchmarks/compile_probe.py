"""Does ``torch.compile`` pay for one GMNN block? Eager against compiled, eval and training.

    python benchmarks/compile_probe.py                    # a resolution-3 block of the default run
    python benchmarks/compile_probe.py --channels 32 --nodes 8000 --graphs 4

One MixerBlock (CCM, levels 16..64, the edges inter-set) at ``--channels`` over ``--graphs``
graphs of ``--nodes / --graphs`` uniform random points (a graph shorter than 64 is padded,
as the default run's coarse resolutions are). Prints the first-call compile time and the
median of eager and compiled calls: eval forward (no_grad) and a training forward +
backward, and the largest gradient difference. Fixed shapes: a real run's varying node
counts would recompile or need ``dynamic=True``. Not part of the package: a measurement
for docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch

from gmnn.models.neighbourhood import Neighbourhood  # noqa: E402
from gmnn.models.unet import MixerBlock  # noqa: E402


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def block_setup(channels: int, nodes: int, graphs: int, **mixer_args):
    """(pos, batch, block, x): one CCM MixerBlock (levels 16..64, the edges inter-set over all
    slots, ``mixer_args`` over that) and its input over ``graphs`` graphs of ``nodes / graphs``
    uniform random points (the remainder in the last graph); also used by switch_ab.py."""
    if nodes < graphs or graphs < 1:
        raise SystemExit(f"nodes {nodes} / graphs {graphs}: expected at least one node per graph")
    torch.manual_seed(0)
    pos = torch.rand(nodes, 3)
    batch = torch.arange(graphs).repeat_interleave(nodes // graphs)
    batch = torch.cat([batch, batch.new_full((nodes - batch.numel(),), graphs - 1)])
    block = MixerBlock(channels, "ccm", [16, 32, 48, 64], {"norm": "batch", "inter_k": None, **mixer_args})
    return pos, batch, block, torch.randn(nodes, channels, requires_grad=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--channels", type=int, default=256)
    ap.add_argument("--nodes", type=int, default=124, help="nodes in all (default: 4 graphs of 31)")
    ap.add_argument("--graphs", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args(argv)
    pos, batch, block, x = block_setup(args.channels, args.nodes, args.graphs)
    nbrs = Neighbourhood.query(pos, batch, 64)
    print(f"# compile_probe: torch {torch.__version__}, {torch.get_num_threads()} thread(s); block C = {args.channels}, "
          f"{args.graphs} graph(s), {args.nodes} nodes")
    for mode in ("eval", "train"):
        block.train(mode == "train")
        compiled = torch.compile(block)

        def run(m):
            if mode == "eval":
                with torch.no_grad():
                    m(x, nbrs)
            else:
                x.grad = None
                m(x, nbrs).sum().backward()

        t0 = time.perf_counter()
        run(compiled)
        first = time.perf_counter() - t0
        run(block)
        eager, comp = median_ms(lambda: run(block), args.repeats), median_ms(lambda: run(compiled), args.repeats)
        line = f"{mode:5s}: eager {eager:7.2f} ms, compiled {comp:7.2f} ms ({eager / comp:.2f}x), first call {first:5.1f} s"
        if mode == "train":
            run(block)
            ref = x.grad.clone()
            run(compiled)
            line += f", max |grad difference| {float((x.grad - ref).abs().max()):.1e}"
        print(line)


if __name__ == "__main__":
    main()
