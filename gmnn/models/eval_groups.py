"""Eval-mode batches in groups of whole graphs, run side by side on CPU.

In eval mode each graph's output does not depend on the others (kNN, sampling and
softmaxes stay within a graph, norms use running statistics), so a batch can run in
pieces of whole graphs and give the same outputs:

* **Above** :data:`CHUNK_NODES` **nodes**, in groups of about that size: a working set
  of ~10 k nodes stays in cache, where one pass over 60 k nodes ran 1.45x slower per
  graph than the graphs one by one.
* **With W > 1 torch threads** (:data:`PARALLEL`), the groups run in W worker threads of
  one torch thread each, and a batch of several graphs is cut into at least W groups
  (each of at least :data:`MIN_GROUP_NODES` nodes). torch's own parallelism splits every
  operator over the threads and waits for all of them at its end, thousands of times
  per forward; a thread that the OS or the hypervisor has descheduled stalls each of
  those waits, while workers of their own graphs never wait for each other
  (docs/benchmarks.md, the 2-core VM: 1.2-3x the throughput of one pass on two threads
  in hours when its vCPUs were scheduled apart, up to ~15 % less on a small batch when
  they were not). Outputs are those of the graphs run one by one, up to the rounding that
  the thread count changes. A single graph or a GPU batch runs in one pass; under autocast
  the groups run one after another.
"""

from __future__ import annotations

import math
from concurrent.futures import wait
from typing import Callable, List, Tuple

import torch

from gmnn.threads import thread_pool

CHUNK_NODES = 12000
PARALLEL = True
# Below ~1000 nodes a forward is Python-bound, and two workers share one interpreter lock.
MIN_GROUP_NODES = 1024

Range = Tuple[int, int]


def graph_groups(batch: torch.Tensor, max_nodes: int) -> List[Range]:
    """[(start, end)] node ranges of consecutive whole graphs, each about max_nodes or one graph."""
    groups, start, size = [], 0, 0
    for c in torch.bincount(batch).tolist():
        if size and size + c > max_nodes:
            groups.append((start, start + size))
            start, size = start + size, 0
        size += c
    if size:
        groups.append((start, start + size))
    return groups


def workers() -> int:
    """Worker threads for the groups: torch's thread count, or 1 when :data:`PARALLEL` is off."""
    return max(1, torch.get_num_threads()) if PARALLEL else 1


def plan(batch: torch.Tensor) -> List[Range]:
    """The groups of an eval batch on CPU (``batch``: sorted graph indices; one range: one pass)."""
    n = batch.shape[0]
    graphs = int(batch[-1]) - int(batch[0]) + 1 if n else 0
    parts = min(workers(), graphs, n // MIN_GROUP_NODES)
    max_nodes = CHUNK_NODES if parts < 2 else min(CHUNK_NODES, math.ceil(n / parts))
    return [(0, n)] if n <= max_nodes else graph_groups(batch, max_nodes)


def run_groups(fn: Callable[[int, int], torch.Tensor], groups: List[Range]) -> List[torch.Tensor]:
    """``fn(start, end)`` of every group, in order: side by side in :func:`workers` threads
    of one torch thread each (the caller's grad and inference modes), else one by one."""
    if workers() < 2 or len(groups) < 2 or torch.is_autocast_enabled("cpu"):  # autocast is thread-local too
        return [fn(a, b) for a, b in groups]
    grad, inference = torch.is_grad_enabled(), torch.is_inference_mode_enabled()

    def job(a: int, b: int) -> torch.Tensor:
        torch.set_num_threads(1)  # this worker's OpenMP and BLAS threads (thread-local)
        with torch.inference_mode(inference), torch.set_grad_enabled(grad):
            return fn(a, b)

    threads = torch.get_num_threads()
    try:
        futures = [thread_pool("eval", workers()).submit(job, a, b) for a, b in groups]
        wait(futures)
        return [f.result() for f in futures]
    finally:
        torch.set_num_threads(threads)  # set_num_threads also stores a process-wide default


__all__ = ["CHUNK_NODES", "PARALLEL", "MIN_GROUP_NODES", "graph_groups", "plan", "run_groups", "workers"]
