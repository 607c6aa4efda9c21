"""Named thread pools, one per purpose and process.

The compiled kernels (kNN, edge mixing, gather-sum backward) split a call over
``torch.get_num_threads()`` threads, the caller's and those of the ``"kernels"`` pool
(:func:`run_ranges`); eval-mode batches run their groups of graphs in the ``"eval"`` pool
(:mod:`gmnn.models.eval_groups`). A forked child gets pools of its own: threads do not
survive ``fork``.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor, wait
from typing import Callable, Dict, Sequence, Tuple

_pools: Dict[str, Tuple[ThreadPoolExecutor, int, int]] = {}  # name -> (pool, workers, pid)
_lock = threading.Lock()


def thread_pool(name: str, workers: int) -> ThreadPoolExecutor:
    """The pool ``name`` with ``workers`` threads (a new one when the size or the process changed)."""
    with _lock:
        pool, size, pid = _pools.get(name, (None, 0, 0))
        if pool is None or size != workers or pid != os.getpid():
            pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"gmnn-{name}")
            _pools[name] = (pool, workers, os.getpid())
        return pool


def run_ranges(fn: Callable[[int, int], None], ranges: Sequence[Tuple[int, int]], name: str = "kernels") -> None:
    """``fn(start, end)`` for every range: the first on the calling thread, the others in the
    pool ``name`` at the same time (the caller works instead of waiting: one thread hand-off
    fewer, and one thread fewer competing with torch's for the cores)."""
    jobs = [thread_pool(name, len(ranges) - 1).submit(fn, a, b) for a, b in ranges[1:]]
    try:
        fn(*ranges[0])
    finally:
        wait(jobs)
    for job in jobs:
        job.result()


__all__ = ["thread_pool", "run_ranges"]
