"""Every run gets a folder of its own; a run never writes into another's (issue 11.4)."""

import json

import pytest

from gmnn_training_stubs import stub_overrides
from gmnn.training.config import compose
from gmnn.commands.train import train
from gmnn.training.train import claim_output_dir


def test_runs_started_in_the_same_second_get_their_own_folders(tmp_path):
    """Hydra's run dir used to be outputs/<day>/<time>: two runs in one second shared it."""
    import subprocess
    import sys

    code = "from gmnn.training.config import compose; print(compose('train', [], return_hydra_config=True).hydra.run.dir)"
    dirs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
            for _ in range(2)]
    assert dirs[0].startswith("outputs/") and dirs[0] != dirs[1], dirs
    code = code.replace("run.dir", "sweep.dir")
    sweeps = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
              for _ in range(2)}
    assert len(sweeps) == 2 and all(s.startswith("multirun/") for s in sweeps), sweeps


def test_a_folder_is_taken_once(tmp_path):
    out = tmp_path / "run"
    cfg = compose("train", [f"output_dir={out}"])
    claim_output_dir(out, cfg)
    assert json.loads((out / "run.json").read_text())["resumed_from"] is None
    with pytest.raises(FileExistsError, match=r"already holds a run \(run\.json\).*ckpt_path=.*overwrite_run=true"):
        claim_output_dir(out, cfg)  # a second run racing for the same folder


def test_writing_into_an_existing_run_is_refused_unless_resuming_or_asked(tmp_path):
    out = tmp_path / "run"
    first = train(compose("train", stub_overrides(out, "evaluate=false", max_epochs=1)))
    ckpts = sorted(p.name for p in (out / "checkpoints").iterdir())
    stamp = (out / "checkpoints" / "last.ckpt").stat().st_mtime_ns
    with pytest.raises(FileExistsError, match=r"output_dir: .*run' already holds a run .*overwrite_run=true"):
        train(compose("train", stub_overrides(out, "evaluate=false", max_epochs=1)))
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ckpts
    assert (out / "checkpoints" / "last.ckpt").stat().st_mtime_ns == stamp  # untouched
    # resuming it is allowed ...
    resumed = train(compose("train", stub_overrides(out, "evaluate=false", f"ckpt_path={first['last_checkpoint']}",
                                                    max_epochs=2)))
    assert resumed["epoch"] == 2
    # ... and so is replacing it when asked: the old checkpoints go first, none mix with the new
    (out / "checkpoints" / "best-099.ckpt").write_bytes(b"old")
    train(compose("train", stub_overrides(out, "evaluate=false", "overwrite_run=true", max_epochs=1)))
    assert not (out / "checkpoints" / "best-099.ckpt").exists() and (out / "checkpoints" / "last.ckpt").is_file()
