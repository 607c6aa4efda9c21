"""gmnn.threads: named pools and work split over the caller and a pool."""

import os
import threading
import time

import pytest

from gmnn.threads import run_ranges, thread_pool


def test_pools_are_kept_per_name_and_size():
    a = thread_pool("test-a", 2)
    assert thread_pool("test-a", 2) is a
    assert thread_pool("test-b", 2) is not a
    assert thread_pool("test-a", 3) is not a


def test_run_ranges_runs_the_first_range_on_the_caller_and_the_rest_at_once():
    seen, lock = {}, threading.Lock()
    together = threading.Barrier(3, timeout=10)          # broken unless all three run at once

    def fn(a, b):
        together.wait()
        with lock:
            seen[(a, b)] = threading.current_thread()

    run_ranges(fn, [(0, 4), (4, 8), (8, 9)])
    assert seen[(0, 4)] is threading.current_thread()
    assert all(seen[r].name.startswith("gmnn-kernels") for r in [(4, 8), (8, 9)])


def test_run_ranges_waits_for_every_range_before_raising():
    done = []

    def fn(a, b):
        if a == 0:
            raise ValueError("range 0 failed")
        time.sleep(0.05)
        done.append(a)

    with pytest.raises(ValueError, match="range 0 failed"):
        run_ranges(fn, [(0, 1), (1, 2), (2, 3)])
    assert sorted(done) == [1, 2]                         # nothing still writing after the error

    def late(a, b):
        if a == 1:
            raise RuntimeError(f"range {a} failed in pid {os.getpid()}")

    with pytest.raises(RuntimeError, match="range 1 failed"):
        run_ranges(late, [(0, 1), (1, 2)])
