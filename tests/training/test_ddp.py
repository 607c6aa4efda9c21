"""Two CPU processes (gloo, ddp_spawn): identical weights on both ranks, and the
validation metrics synced across ranks equal a single-process evaluation.

The run happens in a child process of its own session, with its own thread settings
(OMP_NUM_THREADS=1 whatever the caller exported) and ``ddp_spawn`` (no fork after torch
ran); on a timeout the whole process group is killed, so nothing is left waiting."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from gmnn_training_stubs import TinyDataModule, stub_overrides
from gmnn.metrics import SegmentationMetrics
from gmnn.training.checkpoint import load_model

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]

CHILD = r"""
import json, sys
from gmnn.training.config import compose
from gmnn.commands.train import train

if __name__ == "__main__":  # ddp_spawn re-imports the main module
    result = train(compose("train", json.loads(sys.argv[1])))
    print("RESULT " + json.dumps({k: result[k] for k in ("global_step", "last_checkpoint", "metrics")}))
"""


def run_in_own_group(args, timeout: float, env_over=None, cwd=None):
    """``subprocess.run`` in a new session; on a timeout the whole group is killed."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(REPO), os.environ.get("PYTHONPATH", "")]),
           **(env_over or {})}
    proc = subprocess.Popen(args, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"timed out after {timeout} s (process group killed); stderr: {err[-3000:]}")
    return proc.returncode, out, err


@pytest.mark.timeout(400)
def test_ddp_two_cpu_processes_consistent(tmp_path):
    if not torch.distributed.is_available():
        pytest.skip("torch.distributed is not available")
    overrides = stub_overrides(
        tmp_path / "run",
        "evaluate=false",
        "trainer=ddp",
        "trainer.accelerator=cpu",
        "trainer.devices=2",
        "trainer.strategy=ddp_spawn",
        "trainer.sync_batchnorm=false",
        "trainer.max_epochs=2",
        # the progress bar runs on rank 0 only: logging must not make it wait for rank 1
        "trainer.enable_progress_bar=true",
        "trainer.enable_model_summary=false",
        f"+callbacks.weights={{_target_:gmnn_training_stubs.SaveWeightsPerRank,folder:{tmp_path / 'ranks'}}}",
    )
    script = tmp_path / "ddp_child.py"
    script.write_text(CHILD)
    rc, out, err = run_in_own_group([sys.executable, str(script), json.dumps(overrides)], timeout=360,
                                    env_over={"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}, cwd=tmp_path)
    assert rc == 0, err[-3000:]
    result = json.loads(next(l for l in out.splitlines() if l.startswith("RESULT "))[len("RESULT "):])
    w0 = torch.load(tmp_path / "ranks" / "rank0.pt", weights_only=True)
    w1 = torch.load(tmp_path / "ranks" / "rank1.pt", weights_only=True)
    assert w0.keys() == w1.keys()
    for k in w0:
        assert torch.equal(w0[k], w1[k]), f"{k} differs between the ranks"
    # 16 training windows, batch 4, two ranks: 2 steps per epoch each
    assert result["global_step"] == 4

    # the validation metric was computed on two halves of the val set and summed
    # across the processes; one process over the whole set gives the same number
    model, _ = load_model(result["last_checkpoint"])
    for k, v in model.state_dict().items():
        assert torch.equal(v, w0[k])
    dm = TinyDataModule(num_classes=3)
    dm.setup()
    m = SegmentationMetrics(3)
    with torch.no_grad():
        for batch in dm.val_dataloader():
            m.update(model(batch).argmax(1), batch.y, batch.batch)
    single = m.compute()
    assert result["metrics"]["val/miou"] == pytest.approx(single["miou"], abs=1e-6)
    assert result["metrics"]["val/acc"] == pytest.approx(single["acc"], abs=1e-6)
    assert result["metrics"]["val/oa"] == pytest.approx(single["oa"], abs=1e-6)


TINY = [
    "data.synthetic.n_train=2", "data.synthetic.n_test=1", "data.synthetic.duration_s=0.2", "data.n_max=256",
    "data.batch_size=1", "data.progress=false", "data.cache_workers=0", "++model.widths=[8,16,16,16,16]",
    "trainer.limit_train_batches=2", "trainer.limit_val_batches=1", "report.max_batches=1",
    "report.timing.enabled=false", "report.plots.enabled=false",
]


def _run_cli(args, tmp_path, timeout=300, flags=()):
    cmd = [sys.executable, str(REPO / "train.py"), *flags, f"data.root={tmp_path / 'data'}", f"data.cache_dir={tmp_path / 'cache'}", *TINY, *args]
    rc, out, err = run_in_own_group(cmd, timeout, env_over={"PYTHONFAULTHANDLER": "1"}, cwd=tmp_path)
    assert rc == 0, err[-3000:]
    return out


@pytest.mark.slow
def test_cli_ddp_two_cpu_processes(tmp_path):
    """`python train.py trainer=ddp` on two CPU processes: Lightning relaunches the script."""
    _run_cli(["trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2", "trainer.sync_batchnorm=false",
              "trainer.max_epochs=2", f"hydra.run.dir={tmp_path / 'run'}"], tmp_path)
    assert (tmp_path / "run" / "checkpoints" / "last.ckpt").is_file()
    assert (tmp_path / "run" / "report" / "report.md").is_file()


@pytest.mark.slow
def test_cli_multirun_one_folder_per_variant(tmp_path):
    _run_cli(["model=gmnn,gtnn", "trainer=fast", f"hydra.sweep.dir={tmp_path / 'sweep'}"], tmp_path, flags=["-m"])
    for sub in ("0_gmnn", "1_gtnn"):
        assert (tmp_path / "sweep" / sub / "checkpoints" / "last.ckpt").is_file()
        assert (tmp_path / "sweep" / sub / "report" / "report.md").is_file()
