"""A checkpoint's data folders (data.root, data.cache_dir) name the same folders wherever a
later command runs: training stores them absolute; one stored relative (written before) is read
against the folder its run recorded, else the current one, with a warning (gmnn/data/paths.py)."""

import logging
from pathlib import Path

from gmnn.data.paths import absolute_paths, relative_paths
from gmnn.training.checkpoint import checkpoint_info, read_checkpoint, stored_data_paths, training_folder

TINY = {"n_train": 2, "n_test": 1, "duration_s": 0.05}


def test_relative_folders_are_made_absolute_and_the_rest_kept(tmp_path):
    cfg = {"root": "data/syn", "cache_dir": None, "window_ms": 100, "source": "synthetic"}
    assert relative_paths(cfg) == {"root": "data/syn"}
    assert absolute_paths(cfg, tmp_path) == {**cfg, "root": str(tmp_path / "data/syn")}
    assert absolute_paths({"root": "/abs/esd", "cache_dir": "~/cache"}, tmp_path) == {"root": "/abs/esd",
                                                                                    "cache_dir": "~/cache"}


def test_training_stores_its_data_folders_absolute(tmp_path, monkeypatch):
    from gmnn_training_stubs import stub_overrides
    from gmnn.training.config import compose
    from gmnn.training.train import build_module

    monkeypatch.chdir(tmp_path)
    cfg = compose("train", stub_overrides(tmp_path / "run", "evaluate=false", "+data.root=data/rel"))
    assert cfg.data.root == "data/rel"
    assert build_module(cfg).hparams.data["root"] == str(tmp_path / "data" / "rel")


def _run_with_relative_root(project: Path) -> Path:
    """A run folder of a training in ``project`` whose checkpoint stores relative folders."""
    from gmnn_inference_stubs import tiny_checkpoint

    run = project / "outputs" / "r1"
    (run / "checkpoints").mkdir(parents=True)
    (run / ".hydra").mkdir()
    (run / ".hydra" / "hydra.yaml").write_text(f"hydra:\n  runtime:\n    cwd: {project}\n    output_dir: {run}\n")
    return tiny_checkpoint(run / "checkpoints" / "last.ckpt", num_classes=2, **{
        "_target_": "gmnn.data.datamodule.EventDataModule", "root": "data/syn", "cache_dir": "cache",
        "cache_workers": 0, "class_agnostic": True, "progress": False, "min_events": 10, "synthetic": TINY})


def test_a_checkpoint_evaluated_from_elsewhere_reads_the_data_of_its_training(tmp_path, monkeypatch):
    from gmnn.data.synthetic import SyntheticDatasetSpec, ensure_dataset
    from gmnn.evaluation.evaluate import build_datamodule

    project, elsewhere = tmp_path / "project", tmp_path / "elsewhere"
    ckpt = _run_with_relative_root(project)
    ensure_dataset(project / "data" / "syn", SyntheticDatasetSpec(**TINY), progress=False, num_workers=0)
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert training_folder(ckpt) == project
    dm = build_datamodule(checkpoint_info(read_checkpoint(ckpt), ckpt)["data_config"], stored_in=ckpt)
    assert dm.root == project / "data" / "syn" and dm.cache_dir == project / "cache"
    assert all(p.is_relative_to(project / "cache") for p in dm.cache_paths.values())
    assert list(elsewhere.iterdir()) == []  # before: a second dataset and cache generated here


def test_without_a_recorded_training_folder_the_current_one_is_used_and_said(tmp_path, monkeypatch, caplog):
    monkeypatch.chdir(tmp_path)
    cfg = {"root": "data/syn", "cache_dir": "/abs/cache", "window_ms": 100}
    with caplog.at_level(logging.WARNING, logger="gmnn.training.checkpoint"):
        out = stored_data_paths(cfg, tmp_path / "loose.ckpt")
    assert out == {**cfg, "root": str(tmp_path / "data/syn")}
    msg = caplog.records[-1].getMessage()
    assert "loose.ckpt" in msg and "root='data/syn'" in msg and str(tmp_path) in msg
    # the root the user gave (data_root=) is theirs: read against the current folder, as typed
    assert stored_data_paths({**cfg, "root": "mine"}, tmp_path / "x.ckpt", keep=("root",))["root"] == "mine"


def test_export_makes_folders_under_the_current_one_relative_again(tmp_path):
    from gmnn.data.paths import portable_paths

    cfg = {"root": str(tmp_path / "data" / "synthetic"), "cache_dir": "/elsewhere/cache", "window_ms": 100}
    assert portable_paths(cfg, tmp_path) == {**cfg, "root": "data/synthetic"}
