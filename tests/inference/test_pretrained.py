"""The model shipped in the package: small, fp16, read by the normal safe loader under
the name ``pretrained``, and it tells objects from background on a synthetic recording
it never saw better than chance."""

import numpy as np
import pytest
import torch

from gmnn.data.formats import write_events_h5
from gmnn.data.io import read_events
from gmnn.data.synthetic import UNKNOWN_TYPES, generate_sequence
from gmnn.inference import Segmenter
from gmnn.inference.cli import run
from gmnn.pretrained import PRETRAINED_FILE, pretrained_path, resolve_checkpoint
from gmnn.training.checkpoint import load_model
from gmnn.training.config import compose
from gmnn.training.export import MAX_BYTES


@pytest.fixture(scope="module")
def recording():
    """0.4 s of a synthetic sequence with object types never seen in training (seed not in
    the training set's plan), labelled object (1) vs background (0)."""
    stream = generate_sequence(987_654, n_objects=4, object_types=UNKNOWN_TYPES, duration_s=0.4, speed=0.3)
    truth = (stream.events["label"] > 0).astype(np.int64)
    return stream, truth


def iou_per_class(pred, truth):
    return [((pred == c) & (truth == c)).sum() / max(((pred == c) | (truth == c)).sum(), 1) for c in (0, 1)]


def kappa(pred, truth):
    """Cohen's kappa: agreement beyond what the two label frequencies give by chance."""
    po = (pred == truth).mean()
    pe = sum((pred == c).mean() * (truth == c).mean() for c in (0, 1))
    return (po - pe) / (1 - pe)


def test_packaged_file_is_small_fp16_and_loads_with_the_safe_loader():
    path = pretrained_path()
    assert path.name == PRETRAINED_FILE and path.is_file(), "make it with python -m gmnn export"
    assert path.stat().st_size <= MAX_BYTES
    ckpt = torch.load(path, weights_only=True)
    floats = {v.dtype for v in ckpt["state_dict"].values() if v.is_floating_point()}
    assert floats == {torch.float16}
    assert set(ckpt) >= {"state_dict", "gmnn", "hyper_parameters"} and "optimizer_states" not in ckpt
    model, info = load_model(resolve_checkpoint("pretrained"), expected_variant="gmnn")
    assert info["num_classes"] == 2 and info["data_config"]["class_agnostic"] is True
    assert info["num_parameters"] == sum(p.numel() for p in model.parameters())
    assert not model.training


def test_pretrained_separates_objects_from_background(recording):
    stream, truth = recording
    seg = Segmenter.from_checkpoint("pretrained")
    assert seg.info["path"] == str(pretrained_path())
    pred = seg.predict(stream).astype(np.int64)
    assert pred.shape == truth.shape
    iou = iou_per_class(pred, truth)
    all_background = iou_per_class(np.zeros_like(truth), truth)
    shuffled = iou_per_class(np.random.default_rng(0).permutation(pred), truth)  # same label counts, no alignment
    assert np.mean(iou) > np.mean(all_background) + 0.1, (iou, all_background)
    assert np.mean(iou) > np.mean(shuffled) + 0.1, (iou, shuffled)
    assert kappa(pred, truth) > 0.2


def test_predict_py_ckpt_pretrained(recording, tmp_path):
    stream, truth = recording
    src = write_events_h5(tmp_path / "rec.h5", stream)
    [r] = run(compose("predict", ["ckpt=pretrained", f"input={src}", f"output={tmp_path / 'out.npz'}", "progress=false"]))
    out = np.load(r["output"])
    assert len(out["pred"]) == len(read_events(src).events) == len(truth)
    assert set(np.unique(out["pred"]).tolist()) <= {0, 1}
    assert kappa(out["pred"].astype(np.int64), truth) > 0.2  # the h5 keeps the events' order


def test_a_file_named_pretrained_is_a_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_checkpoint("pretrained") == pretrained_path()
    (tmp_path / "pretrained").write_bytes(b"x")
    assert str(resolve_checkpoint("pretrained")) == "pretrained"  # an existing path is never shadowed
    assert str(resolve_checkpoint("outputs/last.ckpt")) == "outputs/last.ckpt"


def test_evaluate_py_ckpt_pretrained_reports_outside_the_package():
    from pathlib import Path

    from gmnn.evaluation.evaluate import default_out_dir, resolve_checkpoints

    assert resolve_checkpoints("pretrained") == [pretrained_path()]
    assert default_out_dir([pretrained_path()]) == Path("outputs/pretrained/report")


def test_evaluate_rebuilds_the_stored_data_module_in_a_fresh_process(tmp_path):
    """`evaluate.py ckpt=pretrained` rebuilds the checkpoint's own data config: the built-in
    data module must be registered even when nothing imported gmnn.data.datamodule before
    (a fresh interpreter, as on the command line); a missing root then is the error."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from gmnn.evaluation.evaluate import build_datamodule\n"
        "from gmnn.pretrained import pretrained_path\n"
        "from gmnn.training.checkpoint import checkpoint_info, read_checkpoint\n"
        "p = pretrained_path()\n"
        "cfg = dict(checkpoint_info(read_checkpoint(p), p)['data_config'], source='esd')\n"
        "try:\n"
        "    build_datamodule(cfg, data_root=sys.argv[1], stored_in=p)\n"
        "except Exception as e:\n"
        "    print(type(e).__name__, e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "absent")], capture_output=True, text=True,
                         timeout=120)
    assert "not a registered data module" not in out.stdout + out.stderr
    assert "FileNotFoundError data.root" in out.stdout, out.stdout + out.stderr
