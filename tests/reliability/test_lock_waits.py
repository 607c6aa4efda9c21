"""No process waits forever on the synthetic dataset's lock when the process holding it is the
one that waits for it (a worker of the generation, re-running an unguarded script): it fails at
once with one line naming the lock file and the holder; the holder's pool then fails too,
instead of starting a worker after each that died."""

import logging
import multiprocessing
import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

from gmnn.data.synthetic import SyntheticDatasetSpec, ensure_dataset
from gmnn.data.synthetic.dataset import LOCK_FILE, LockError, _locked

TINY = SyntheticDatasetSpec(n_train=2, n_test=1, duration_s=0.05)
REPO = Path(__file__).resolve().parents[2]


def _generate(root: str) -> str:
    """In a worker: what an unguarded script re-run there would do."""
    return str(ensure_dataset(root, TINY, progress=False, num_workers=0))


def test_a_worker_of_the_lock_holder_refuses_to_wait_for_it(tmp_path):
    root = tmp_path / "syn"
    root.mkdir()
    with _locked(root):
        assert f'"pid": {os.getpid()}' in (root / LOCK_FILE).read_text()  # the holder names itself
        # spawn: the rule is the same for forkserver's workers, and spawn's start cheaply here
        with multiprocessing.get_context("spawn").Pool(1) as pool:
            pending = pool.apply_async(_generate, (str(root),))
            with pytest.raises(LockError) as err:
                pending.get(timeout=120)  # before: the worker waited for this process forever
    msg = str(err.value)
    assert msg.startswith(f"{root / LOCK_FILE}: held by process {os.getpid()} (") and "\n" not in msg
    assert "waiting would never end" in msg
    assert (root / LOCK_FILE).read_text() == ""  # released: it names nobody


def test_a_plain_subprocess_still_waits_for_the_holder_then_generates(tmp_path):
    root = tmp_path / "syn"
    root.mkdir()
    code = ("import logging, sys\nlogging.basicConfig(level=logging.INFO)\n"
            "from gmnn.data.synthetic import SyntheticDatasetSpec, ensure_dataset\n"
            "print(ensure_dataset(sys.argv[1], SyntheticDatasetSpec(n_train=2, n_test=1, duration_s=0.05), "
            "progress=False, num_workers=0))\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    with _locked(root):
        child = subprocess.Popen([sys.executable, "-c", code, str(root)], env=env, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        threading.Event().wait(1.0)  # ample for it to reach the lock on an idle machine; later is fine too
        assert child.poll() is None  # it waits (or is still starting): not refused
    out, err = child.communicate(timeout=120)
    assert child.returncode == 0, err[-2000:]
    assert out.strip() == str(root) and (root / "synthetic_spec.json").is_file()


SCRIPT = textwrap.dedent("""
    # no `if __name__ == "__main__":` guard: each worker of the pool imports this script again
    from gmnn.data.synthetic import SyntheticDatasetSpec, ensure_dataset

    ensure_dataset("data/syn", SyntheticDatasetSpec(n_train=2, n_test=1, duration_s=0.05), progress=False,
                   num_workers=2)
    print("generated")
""")


@pytest.mark.slow  # 75-140 s: forkserver workers importing torch; the fast test above covers the refusal
@pytest.mark.timeout(400)
def test_an_unguarded_script_generating_with_workers_fails_instead_of_hanging(tmp_path):
    # the case of evaluating a checkpoint from another folder: its relative root named a folder
    # without the data, so the script generated it, holding the lock while its workers started
    script = tmp_path / "unguarded.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    try:
        r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                           timeout=360)
    except subprocess.TimeoutExpired:
        pytest.fail("the unguarded script hung: its workers waited on the lock their parent holds")
    assert r.returncode == 1 and "generated" not in r.stdout
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("gmnn.processes.WorkerDied: synthetic dataset data/syn: a worker process stopped")
    assert "holds data/syn/.synthetic.lock" in last and 'if __name__ == "__main__":' in last
    assert "LockError: data/syn/.synthetic.lock: held by process" in r.stderr  # the workers' own line
    root = tmp_path / "data" / "syn"
    assert (root / LOCK_FILE).read_text() == "" and not list(root.glob(".tmp-*"))


def test_the_wait_names_the_holder(tmp_path, caplog):
    # a process that waits says for whom (here: this process itself, from a thread)
    root = tmp_path / "syn"
    root.mkdir()
    got = threading.Event()

    def waiter():
        with _locked(root):
            got.set()

    with caplog.at_level(logging.INFO, logger="gmnn.data"):
        with _locked(root):
            t = threading.Thread(target=waiter)
            t.start()
            for _ in range(100):
                if any("waiting for" in r.getMessage() for r in caplog.records):
                    break
                threading.Event().wait(0.05)
            assert not got.is_set()
        t.join(timeout=30)
    assert got.is_set()
    msg = next(r.getMessage() for r in caplog.records if "waiting for" in r.getMessage())
    assert str(root / LOCK_FILE) in msg and f"process {os.getpid()}" in msg
