"""Config errors are caught before anything is built (issues 11.5, 31): one line naming the
key (and the nearest valid one), the value and what is expected; exit status 2; no run
folder left behind. The typed sections are gmnn/config/'s dataclasses; the model's nodes
are checked against the parts' signatures (gmnn.models.check_model_config)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from gmnn.commands import check_command_line
from gmnn.config import ConfigError, check
from gmnn.models import check_model_config
from gmnn.training.config import compose
from gmnn.training.train import validate_config

REPO = Path(__file__).resolve().parents[2]

BAD = [
    ("data.n_max=abc", r"^data\.n_max: expected an integer >= 1, got 'abc'$"),
    ("data.window_ms=-5", r"^data\.window_ms: expected a number > 0, got -5\.0$"),
    ("data.val_fraction=1.5", r"^data\.val_fraction: expected a number >= 0 and < 1, got 1\.5$"),
    ("data.subsample=newest", r"^data\.subsample: expected one of 'recent', 'uniform', got 'newest'$"),
    ("data.augment.flip_x_p=2", r"^data\.augment\.flip_x_p: expected a number >= 0 and <= 1, got 2\.0$"),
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
    ("overwrite_run=sure", r"^overwrite_run: expected true or false, got 'sure'$"),
    ("callbacks.best.mode=best", r"^callbacks\.best\.mode: expected one of 'min', 'max', got 'best'$"),
    ("seed=abc", r"^seed: expected an integer or null, got 'abc'$"),
    ("++data.nmax=5", r"^data\.nmax: unknown key; did you mean data\.n_max\?$"),
    ("++trainer.max_epochz=1", r"^trainer\.max_epochz: unknown key; did you mean trainer\.max_epochs\?$"),
    ("trainer.max_epochz=1", r"^trainer\.max_epochz: unknown key; did you mean trainer\.max_epochs\?$"),
    ("data.synthetic.n_trian=3", r"^data\.synthetic\.n_trian: unknown key; did you mean data\.synthetic\.n_train\?$"),
    ("model=unknown_net", r"^model: no config 'unknown_net'; known: ess, evsegnet, gmnn, gtnn, pointmixer, segmentation_net$"),
]


@pytest.mark.parametrize("override, match", BAD, ids=[b[0] for b in BAD])
def test_bad_values_are_named_before_anything_is_built(override, match, tmp_path):
    with pytest.raises(ConfigError, match=match):
        check_command_line("train", ["train.py", override, f"output_dir={tmp_path / 'run'}"])
    assert not (tmp_path / "run").exists()


def test_the_task_function_checks_a_composed_config_too(tmp_path):
    """fit(compose(...)) (the Python API) goes through validate_config: the same lines."""
    with pytest.raises(ConfigError, match=r"^data\.nmax: unknown key; did you mean data\.n_max\?$"):
        validate_config(compose("train", ["++data.nmax=5", f"output_dir={tmp_path / 'run'}"]))
    with pytest.raises(ConfigError, match=r"^model\.backbone\.down: ratio: expected a number in \(0, 1\], got 0$"):
        validate_config(compose("train", ["++model.ratio=0", f"output_dir={tmp_path / 'run'}"]))
    assert not (tmp_path / "run").exists()


CONFIGS = [
    ("train", []), ("train", ["model=pointmixer"]), ("train", ["model=gtnn"]), ("train", ["model=evsegnet"]),
    ("train", ["model=ess"]), ("train", ["data=esd", "data.root=/x"]), ("train", ["data=synthetic"]),
    ("train", ["trainer=ddp"]), ("train", ["trainer=fast"]), ("train", ["logger=[csv,tensorboard,mlflow]"]),
    ("train", ["experiment=paper"]), ("train", ["callbacks=early_stopping"]),
    ("eval", ["ckpt=x.ckpt"]), ("eval", ["ckpt=x.ckpt", "data=esd", "data.root=/x"]),
    ("predict", ["ckpt=x.ckpt", "input=r.h5"]),
]


@pytest.mark.parametrize("name, overrides", CONFIGS)
def test_every_default_of_conf_fits(name, overrides):
    cfg = compose(name, overrides + (["output_dir=x"] if name == "train" else []))
    # the model section is checked node by node against its parts' signatures (gmnn.models.check_model_config)
    check(cfg, name)
    if name == "train":
        check_model_config(cfg.model)


def test_predict_and_eval_values_are_checked_too(tmp_path):
    from gmnn.evaluation.evaluate import evaluate
    from gmnn.inference.cli import run

    with pytest.raises(ConfigError, match=r"^chunk_size: expected an integer >= 0, got 'big'$"):
        check_command_line("predict", ["predict.py", "ckpt=x.ckpt", "input=r.h5", "chunk_size=big"])
    with pytest.raises(ConfigError, match=r"^chunk_size: expected an integer >= 0, got 'big'$"):
        run({"ckpt": "x.ckpt", "input": "r.h5", "chunk_size": "big"})  # a plain dict: the same check
    with pytest.raises(ConfigError, match=r"^formt: unknown key; did you mean format\?$"):
        run({"ckpt": "x.ckpt", "input": "r.h5", "formt": "csv"})
    with pytest.raises(ConfigError, match=r"^report\.timing\.repeats: expected an integer >= 1, got 0$"):
        evaluate(compose("eval", ["ckpt=x.ckpt", "report.timing.repeats=0"]))
    with pytest.raises(ConfigError, match=r"^out_dri: unknown key; did you mean out_dir\?$"):
        check_command_line("eval", ["evaluate.py", "ckpt=x.ckpt", "++out_dri=x"])


def _script(script, args, cwd):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, str(REPO / script), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


MISSPELT = [
    ("train.py", ["++data.nmax=5"], "train.py: error: data.nmax: unknown key; did you mean data.n_max?"),
    ("train.py", ["++trainer.max_epochz=1"], "train.py: error: trainer.max_epochz: unknown key; did you mean trainer.max_epochs?"),
    ("train.py", ["model=unknown_net"],
     "train.py: error: model: no config 'unknown_net'; known: ess, evsegnet, gmnn, gtnn, pointmixer, segmentation_net"),
    ("predict.py", ["ckpt=x.ckpt", "input=r.h5", "++formt=csv"], "predict.py: error: formt: unknown key; did you mean format?"),
    ("evaluate.py", ["ckpt=x.ckpt", "++reprot.max_batches=1"], "evaluate.py: error: reprot: unknown key; did you mean report?"),
]


@pytest.mark.parametrize("script, args, line", MISSPELT, ids=[" ".join(m[1]) for m in MISSPELT])
def test_a_misspelt_key_is_one_line_exit_2_and_no_run_folder(script, args, line, tmp_path):
    r = _script(script, args, tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().splitlines() == [line]  # one line, no traceback, no Hydra text
    assert list(tmp_path.iterdir()) == []  # no outputs/<day>/<time>/ (nor anything else) made


def test_train_py_prints_one_line_exits_2_and_leaves_no_folder(tmp_path):
    r = _script("train.py", ["data.n_max=abc"], tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().splitlines()[-1] == "train.py: error: data.n_max: expected an integer >= 1, got 'abc'"
    assert "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []  # no outputs/<day>/<time>/ left behind
    # a misspelt model key (issue 31): trained to the end with the default before; now one line, exit 2
    r = _script("train.py", ["++model.backbone.mixer.inter_kk=16"], tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().splitlines()[-1].startswith(
        "train.py: error: model.backbone.mixer.inter_kk: unknown key of mixer 'ccm'; did you mean 'inter_k'?")
    assert "Traceback" not in r.stderr and list(tmp_path.iterdir()) == []
    # a run folder that is taken is a user's mistake too: named, one line, the run untouched
    run = tmp_path / "old_run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.ckpt").write_bytes(b"keep")
    r = _script("train.py", [f"output_dir={run}"], tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "already holds a run" in r.stderr and "overwrite_run=true" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old_run"] and (run / "checkpoints" / "last.ckpt").read_bytes() == b"keep"
