"""Config errors are caught before anything is built (issue 11.5): one line naming the
key, the value and what is expected; exit status 2; no run folder left behind."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from gmnn.models import check_model_config
from gmnn.schema import ConfigError, check_config, uncovered
from gmnn.training.config import compose
from gmnn.training.train import validate_config

REPO = Path(__file__).resolve().parents[2]

BAD = [
    ("data.n_max=abc", r"^data\.n_max: expected an integer >= 1, got 'abc'$"),
    ("data.window_ms=-5", r"^data\.window_ms: expected a number > 0, got -5$"),
    ("data.val_fraction=1.5", r"^data\.val_fraction: expected a number >= 0 and < 1, got 1\.5$"),
    ("data.subsample=newest", r"^data\.subsample: expected one of 'recent', 'uniform', got 'newest'$"),
    ("data.augment.flip_x_p=2", r"^data\.augment\.flip_x_p: expected a number >= 0 and <= 1, got 2$"),
    ("data.batch_size=0", r"^data\.batch_size: expected an integer >= 1, got 0$"),
    # the model's nodes: gmnn.models.check_model_config (issue 31)
    ("++model.backbone.widths=[32,-64]", r"^model\.backbone: widths: expected 2 integers >= 1, got \[32, -64\]$"),
    ("++model.ratio=0", r"^model\.backbone\.down: ratio: expected a number in \(0, 1\], got 0$"),
    ("++model.backbone.mixer.inter_kk=16",
     r"^model\.backbone\.mixer\.inter_kk: unknown key of mixer 'ccm'; did you mean 'inter_k'\? \(its keys: .*inter_k.*\)$"),
    ("++model.mixer_args.inter_kk=16", r"^model\.backbone\.mixer\.inter_kk: unknown key of mixer 'ccm'; did you mean 'inter_k'\?"),
    ("++model.backbone.mixer.name=no_such_mixer", r"^model\.backbone\.mixer\.name: unknown mixer 'no_such_mixer'; registered"),
    ("++model.head.hiden=8", r"^model\.head\.hiden: unknown key of head 'linear'; did you mean 'hidden'\?"),
    ("model.loss.name=dice", r"^model\.loss\.name: unknown loss 'dice'; registered loss names: cross_entropy, focal$"),
    ("+model.loss.gama=2", r"^model\.loss\.gama: unknown key of loss 'cross_entropy' \(its keys: label_smoothing\)$"),
    ("model.instance_loss.weight=-1", r"^model\.instance_loss\.weight: expected a number >= 0, got -1$"),
    ("+loss.name=focal", r"^loss: the losses are nodes of the model now: write model\.loss\.<key>=\.\.\."),
    ("trainer.max_epochs=ten", r"^trainer\.max_epochs: expected an integer >= -1 or null, got 'ten'$"),
    ("optimizer.lr=-0.1", r"^optimizer\.lr: expected a finite number > 0, got -0\.1$"),
    ("evaluate=maybe", r"^evaluate: expected true or false, got 'maybe'$"),
    ("overwrite_run=1", r"^overwrite_run: expected true or false, got 1$"),
    ("callbacks.best.mode=best", r"^callbacks\.best\.mode: expected one of 'min', 'max', got 'best'$"),
]


@pytest.mark.parametrize("override, match", BAD, ids=[b[0] for b in BAD])
def test_bad_values_are_named_before_anything_is_built(override, match, tmp_path):
    with pytest.raises(ConfigError, match=match):
        validate_config(compose("train", [override, f"output_dir={tmp_path / 'run'}"]))
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("name, overrides", [
    ("train", []), ("train", ["model=pointmixer"]), ("train", ["model=gtnn"]), ("train", ["model=evsegnet"]),
    ("train", ["model=ess"]), ("train", ["data=esd", "data.root=/x"]), ("train", ["trainer=ddp"]),
    ("train", ["trainer=fast"]), ("train", ["logger=[csv,tensorboard,mlflow]"]), ("train", ["experiment=paper"]),
    ("eval", ["ckpt=x.ckpt"]), ("predict", ["ckpt=x.ckpt", "input=r.h5"]),
])
def test_every_key_of_conf_has_a_schema_entry_and_its_default_fits(name, overrides):
    cfg = compose(name, overrides + (["output_dir=x"] if name == "train" else []))
    # the model section is checked node by node against its parts' signatures (gmnn.models.check_model_config)
    assert [k for k in uncovered(cfg, name) if not k.startswith("model")] == [], "add these keys to gmnn/schema.py"
    check_config(cfg, name)
    if name == "train":
        check_model_config(cfg.model)


def test_predict_and_eval_values_are_checked_too(tmp_path):
    from gmnn.evaluation.evaluate import evaluate
    from gmnn.inference.cli import run

    with pytest.raises(ConfigError, match=r"^chunk_size: expected an integer >= 0, got 'big'$"):
        run(compose("predict", ["ckpt=x.ckpt", "input=r.h5", "chunk_size=big"]))
    with pytest.raises(ConfigError, match=r"^report\.timing\.repeats: expected an integer >= 1, got 0$"):
        evaluate(compose("eval", ["ckpt=x.ckpt", "report.timing.repeats=0"]))


def _train_py(args, cwd):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, str(REPO / "train.py"), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_train_py_prints_one_line_exits_2_and_leaves_no_folder(tmp_path):
    r = _train_py(["data.n_max=abc"], tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().splitlines()[-1] == "train.py: error: data.n_max: expected an integer >= 1, got 'abc'"
    assert "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []  # no outputs/<day>/<time>/ left behind
    # a misspelt model key (issue 31): trained to the end with the default before; now one line, exit 2
    r = _train_py(["++model.backbone.mixer.inter_kk=16"], tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().splitlines()[-1].startswith(
        "train.py: error: model.backbone.mixer.inter_kk: unknown key of mixer 'ccm'; did you mean 'inter_k'?")
    assert "Traceback" not in r.stderr and list(tmp_path.iterdir()) == []
    # a run folder that is taken is a user's mistake too: named, one line, the run untouched
    run = tmp_path / "old_run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.ckpt").write_bytes(b"keep")
    r = _train_py([f"output_dir={run}"], tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "already holds a run" in r.stderr and "overwrite_run=true" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old_run"] and (run / "checkpoints" / "last.ckpt").read_bytes() == b"keep"
