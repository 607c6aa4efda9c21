"""Worker processes started after torch may have run.

``fork`` copies a process whose OpenMP / torch thread pools are running; the child
inherits their locks but not their threads and can wait forever on the first parallel
region (seen with ``OMP_NUM_THREADS=2``: two children idle in a futex). So the pools of
the synthetic generator and the window cache, and the data module's loader workers, start
their workers with ``forkserver`` (a clean server process forks the workers; ``spawn``
where there is no forkserver). Like ``spawn``, this needs the worker function to be
importable (module level) and a script that starts pools to guard its entry with
``if __name__ == "__main__":``.

The server imports :data:`PRELOAD` once, before it forks any worker (it runs no torch
operation, so no thread pool is copied): each worker then starts with torch, torch-geometric
and gmnn's data modules loaded instead of importing them itself. On the loaded 2-core
machine a loader's 2 workers took 22-34 s to their first batch without it, 8-16 s for the
first loader with it and 0.25-0.44 s for every later one (docs/benchmarks.md, "Data and inference").

:func:`imap` runs gmnn's pools on a ``concurrent.futures`` executor, not a
``multiprocessing.Pool``: a Pool replaces a worker that dies while it starts (an unguarded
script re-run in it that fails, for one) with another that dies the same way, forever, and
its caller waits forever; the executor raises :class:`WorkerDied` instead.
"""

from __future__ import annotations

import multiprocessing as mp
from typing import Callable, Iterable, Iterator

START_METHOD = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"

# what every gmnn worker unpickles from (all of gmnn's pools serve gmnn.data), named, not
# imported: this leaf module imports no layer; "__main__" is multiprocessing's own default
PRELOAD = ("__main__", "gmnn.data.datamodule")


def pool_context():
    """The multiprocessing context for gmnn's worker pools (never ``fork``)."""
    ctx = mp.get_context(START_METHOD)
    if START_METHOD == "forkserver":
        ctx.set_forkserver_preload(list(PRELOAD))   # read when the server starts, by the first pool
    return ctx


class WorkerDied(RuntimeError):
    """A worker process of :func:`imap` stopped before it returned its task's result."""


def imap(fn: Callable, items: Iterable, workers: int, ordered: bool = True, what: str = "worker pool") -> Iterator:
    """``fn(item)`` for each of ``items`` in up to ``workers`` processes of :func:`pool_context`,
    yielded in the order of ``items`` (``ordered``) or as they finish. An exception ``fn``
    raises comes back as itself; a worker that dies (killed, or failing while it starts)
    raises :class:`WorkerDied` naming ``what``, and the other tasks are cancelled."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    items = list(items)
    pool = ProcessPoolExecutor(max_workers=max(1, min(int(workers), len(items))), mp_context=pool_context())
    try:
        futures = [pool.submit(fn, item) for item in items]
        try:
            if ordered:
                for f in futures:
                    yield f.result()
            else:
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in done:
                        yield f.result()
        except BrokenProcessPool as exc:
            raise WorkerDied(f"{what}: a worker process stopped before it finished its task ({exc}); "
                             "its own error, printed above, says why") from None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


__all__ = ["pool_context", "imap", "WorkerDied", "START_METHOD", "PRELOAD"]
