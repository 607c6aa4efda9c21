"""Predicting recordings: chunk-boundary correctness, output formats, folders, bad input,
interrupted runs, the Hydra entry point (in-process and as ``python predict.py``)."""

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from gmnn_inference_stubs import stream, tiny_checkpoint
from gmnn.data.formats import write_events_csv, write_events_h5
from gmnn.data.io import read_events
from gmnn.inference import Segmenter
from gmnn.inference.recording import predict_file, predict_path
from gmnn.training.config import compose

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("predict")
    ck = tiny_checkpoint(d / "tiny.ckpt", num_classes=4, n_max=2048, window_ms=100)
    # ~200 k events over 2 s: 10 k per 100 ms window, so n_max = 2048 bites
    rec = write_events_h5(d / "rec.h5", stream(200_000, 2_000_000, seed=11))
    return d, ck, rec


def _read(path):
    with h5py.File(path) as f:
        return {k: f[f"predictions/{k}"][()] for k in f["predictions"]}, {k: f[f"events/{k}"][()] for k in f["events"]}


def test_chunk_boundaries_do_not_change_labels(setup, tmp_path):
    d, ck, rec = setup
    seg = Segmenter.from_checkpoint(ck, stride_ms=50)
    outs = {}
    for chunk in (1000, 10_000, None):
        out = tmp_path / f"c{chunk}.h5"
        r = predict_file(seg, rec, out, chunk_size=chunk, progress=False, echo=None)
        assert r["chunked"] == (chunk is not None) and r["events"] == 200_000 and r["windows"] == 39
        assert r["realtime_factor"] > 0 and r["events_per_s"] > 0
        outs[chunk] = _read(out)
    whole_pred, whole_ev = outs[None]
    assert 0 < r["fallback_events"] < 200_000 and r["fallback_events"] == int((whole_pred["kept"] == 0).sum())
    for chunk in (1000, 10_000):
        pred, ev = outs[chunk]
        for k in whole_pred:
            np.testing.assert_array_equal(pred[k], whole_pred[k], err_msg=f"chunk {chunk}: {k}")
    # every input event, in order, next to its prediction (the whole-file run is the in-memory
    # path: one push of all events, as Segmenter.predict does)
    src = read_events(rec)
    for k in ("x", "y", "t", "p", "label"):
        np.testing.assert_array_equal(whole_ev[k], src.events[k])


def test_formats_agree(setup, tmp_path):
    d, ck, rec = setup
    seg = Segmenter.from_checkpoint(ck)
    small = write_events_h5(tmp_path / "small.h5", stream(6000, 400_000, seed=12))
    r_h5 = predict_file(seg, small, tmp_path / "o.h5", progress=False, echo=None, probs=True)
    r_csv = predict_file(seg, small, tmp_path / "o.csv", progress=False, echo=None, probs=True)
    predict_file(seg, small, tmp_path / "o.data", fmt="npz", progress=False, echo=None)
    ref, _ = _read(r_h5["output"])
    tab = np.genfromtxt(r_csv["output"], delimiter=",", names=True)
    z = np.load(tmp_path / "o.data")
    for k in ("pred", "window", "window_start_us", "kept"):
        np.testing.assert_array_equal(tab[k], ref[k])
        np.testing.assert_array_equal(z[k], ref[k])
    np.testing.assert_allclose(tab["prob_2"], ref["probs"][:, 2], rtol=1e-5)
    assert "probs" not in z.files


def test_csv_input_read_whole_and_default_output(setup, tmp_path):
    _, ck, _ = setup
    src = write_events_csv(tmp_path / "rec.csv", stream(3000, 300_000, seed=13))
    r = predict_file(Segmenter.from_checkpoint(ck), src, progress=False, echo=None)
    assert r["output"] == str(tmp_path / "rec.pred.h5") and not r["chunked"]
    pred, ev = _read(r["output"])
    assert pred["pred"].shape == (3000,) and ev["x"].shape == (3000,)


def test_folder_of_recordings(setup, tmp_path):
    _, ck, _ = setup
    folder = tmp_path / "recs"
    folder.mkdir()
    write_events_h5(folder / "a.h5", stream(2000, 200_000, seed=14))
    write_events_csv(folder / "b.csv", stream(1000, 200_000, seed=15))
    (folder / "notes.md").write_text("not a recording")
    seg = Segmenter.from_checkpoint(ck)
    res = predict_path(seg, folder, fmt="npz", progress=False, echo=None)
    out = tmp_path / "recs_pred"
    assert sorted(p.name for p in out.iterdir()) == ["a.pred.npz", "b.pred.npz"]
    assert [r["events"] for r in res] == [2000, 1000]
    with pytest.raises(FileExistsError, match="exist; pass overwrite=true"):
        predict_path(seg, folder, fmt="npz", progress=False, echo=None)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="holds no recordings; known formats: .mat, .h5"):
        predict_path(seg, empty, progress=False, echo=None)


def test_bad_input(setup, tmp_path):
    d, ck, rec = setup
    seg = Segmenter.from_checkpoint(ck)
    odd = tmp_path / "rec.xyz"
    odd.write_text("1 2 3")
    with pytest.raises(ValueError, match=r"unknown event file type '.xyz'; known: .mat, .h5, .hdf5, .npy"):
        predict_file(seg, odd, tmp_path / "o.h5", progress=False, echo=None)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        predict_file(seg, tmp_path / "missing.h5", progress=False, echo=None)
    big = write_events_h5(tmp_path / "vga.h5", stream(4000, 300_000, sensor_size=(640, 480), seed=16))
    with pytest.raises(ValueError, match="640x480 but the model was trained on 346x260"):
        predict_file(seg, big, tmp_path / "vga.pred.h5", progress=False, echo=None)
    assert not (tmp_path / "vga.pred.h5").exists()
    r = predict_file(Segmenter.from_checkpoint(ck, rescale=True), big, progress=False, echo=None)
    with h5py.File(r["output"]) as f:
        assert tuple(f.attrs["sensor_size"]) == (640, 480) and f["predictions/pred"].shape == (4000,)
    # an existing output is refused before any work, and kept
    out = tmp_path / "exists.h5"
    out.write_bytes(b"old")
    with pytest.raises(FileExistsError, match="exists; pass overwrite=true"):
        predict_file(seg, rec, out, progress=False, echo=None)
    assert out.read_bytes() == b"old"
    with pytest.raises(ValueError, match="is the input file"):
        predict_file(seg, rec, rec, overwrite=True, progress=False, echo=None)


def test_interrupted_run_leaves_no_output(setup, tmp_path, monkeypatch):
    d, ck, rec = setup
    seg = Segmenter.from_checkpoint(ck)
    calls = {"n": 0}
    real = Segmenter.infer_windows

    def flaky(self, jobs, size):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt  # Ctrl-C in the middle of the recording
        return real(self, jobs, size)

    monkeypatch.setattr(Segmenter, "infer_windows", flaky)
    out = tmp_path / "sub" / "rec.pred.h5"
    with pytest.raises(KeyboardInterrupt):
        predict_file(seg, rec, out, chunk_size=5000, progress=False, echo=None)
    assert calls["n"] == 3
    assert list(out.parent.iterdir()) == []  # neither the output nor its temp file
    # an old output survives an interrupted overwrite
    out.write_bytes(b"previous result")
    calls["n"] = 0
    with pytest.raises(KeyboardInterrupt):
        predict_file(seg, rec, out, chunk_size=5000, overwrite=True, progress=False, echo=None)
    assert out.read_bytes() == b"previous result" and len(list(out.parent.iterdir())) == 1


def test_hydra_config_in_process_with_plots(setup, tmp_path, capsys):
    from gmnn.inference.cli import run

    d, ck, _ = setup
    src = write_events_h5(tmp_path / "r.h5", stream(20_000, 500_000, seed=17))
    cfg = compose("predict", [f"ckpt={ck}", f"input={src}", f"output={tmp_path / 'p.csv'}", "stride_ms=50",
                              "plots=true", "progress=false", "plot_max_points=5000", "plot_frames=5"])
    [r] = run(cfg)
    assert r["format"] == "csv" and Path(r["output"]).is_file()
    names = sorted(Path(p).name for p in r["plots"])
    assert names == ["stream.gif", "stream_instances.gif", "window_00004.png", "window_00004_3d.html"]
    assert all(Path(p).parent == tmp_path / "p_plots" for p in r["plots"])
    assert "real-time factor" in capsys.readouterr().out
    with pytest.raises(ValueError, match="rule: expected one of"):
        run(compose("predict", [f"ckpt={ck}", f"input={src}", "rule=vote"]))
    with pytest.raises(ValueError, match="input: required"):
        run(compose("predict", [f"ckpt={ck}"]))
    with pytest.raises(ValueError, match="overwrite: expected true or false"):
        run({"ckpt": str(ck), "input": str(src), "overwrite": "maybe"})  # composing refuses it already (gmnn.config)
    with pytest.raises(ValueError, match="threads: expected a positive number"):
        run(compose("predict", [f"ckpt={ck}", f"input={src}", "threads=0"]))
    before = torch.get_num_threads()
    try:
        [r1] = run(compose("predict", [f"ckpt={ck}", f"input={src}", "threads=1", "progress=false"]))
        assert torch.get_num_threads() == 1 and r1["output"] == str(tmp_path / "r.pred.h5")
    finally:
        torch.set_num_threads(before)


def _entry(args, cwd):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, str(REPO / "predict.py"), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_predict_py_reports_bad_arguments_without_traceback(setup, tmp_path):
    d, ck, rec = setup
    (tmp_path / "taken.h5").write_bytes(b"x")
    r = _entry([f"ckpt={ck}", f"input={rec}", f"output={tmp_path / 'taken.h5'}"], tmp_path)
    assert r.returncode == 2 and "predict.py: error: output: " in r.stderr and "overwrite=true" in r.stderr
    assert "Traceback" not in r.stderr
    r = _entry([f"ckpt={ck}", "input=/no/such/file.h5"], tmp_path)
    assert r.returncode == 2 and "does not exist" in r.stderr
    assert not (tmp_path / "outputs").exists() and not (tmp_path / ".hydra").exists()  # no Hydra run folders
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken.h5"]


@pytest.mark.slow
def test_predict_py_entry_point(setup, tmp_path):
    d, ck, _ = setup
    src = write_events_h5(tmp_path / "r.h5", stream(5000, 300_000, seed=18))
    ok = _entry([f"ckpt={ck}", f"input={src}", "format=npz", "progress=false", "plugins=[gmnn_inference_stubs]"], tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert "real-time factor" in ok.stdout and (tmp_path / "r.pred.npz").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5", "r.pred.npz"]  # no Hydra run folders or logs
