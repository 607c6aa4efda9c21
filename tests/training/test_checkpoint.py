"""Checkpoints: primitive hyper-parameters (weights_only loading), model rebuild without
config files, exact resume, and clear errors for wrong or broken checkpoints."""


import pytest
import torch

from gmnn_training_stubs import stub_overrides
from gmnn.training.checkpoint import load_model, read_checkpoint
from gmnn.training.config import compose
from gmnn.commands.train import train

STOP = "+callbacks.stop={_target_:gmnn_training_stubs.StopAfterEpochs,epochs:1}"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt_run")
    return train(compose("train", stub_overrides(out, "evaluate=false", max_epochs=1)))


def _primitive(v):
    if isinstance(v, dict):
        return all(isinstance(k, str) and _primitive(x) for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return all(_primitive(x) for x in v)
    return v is None or isinstance(v, (bool, int, float, str))


def test_weights_only_load_and_primitive_hparams(run):
    ck = torch.load(run["last_checkpoint"], map_location="cpu", weights_only=True)
    hp = ck["hyper_parameters"]
    assert _primitive(hp), hp
    assert hp["model"]["_target_"] == "gmnn_training_stubs.TinyPointNet"
    assert hp["optimizer"]["name"] == "adamw"
    assert ck["gmnn"]["variant"] == "tinypointnet" and ck["gmnn"]["num_classes"] == 3
    assert "gmnn_rng" in ck and "optimizer_states" in ck and "lr_schedulers" in ck


def test_load_model_rebuilds_without_configs(run, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no conf/ reachable from here
    monkeypatch.setenv("GMNN_CONFIG_DIR", str(tmp_path / "nowhere"))
    model, info = load_model(run["last_checkpoint"])
    assert type(model).__name__ == "TinyPointNet" and not model.training
    assert info["variant"] == "tinypointnet" and info["epoch"] == 0
    assert info["num_parameters"] == sum(p.numel() for p in model.parameters())
    sd = read_checkpoint(run["last_checkpoint"])["state_dict"]
    for k, v in model.state_dict().items():
        assert torch.equal(v, sd["model." + k])


def test_wrong_variant_and_broken_files(run, tmp_path):
    with pytest.raises(ValueError, match="holds a 'tinypointnet' model, but a 'gmnn' model was asked for"):
        load_model(run["last_checkpoint"], expected_variant="gmnn")
    bad = tmp_path / "corrupt.ckpt"
    data = open(run["last_checkpoint"], "rb").read()
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable PyTorch checkpoint"):
        load_model(bad)
    garbage = tmp_path / "garbage.ckpt"
    garbage.write_bytes(b"this is not a checkpoint")
    with pytest.raises(ValueError, match="not a readable PyTorch checkpoint"):
        load_model(garbage)
    other = tmp_path / "other.ckpt"
    torch.save({"state_dict": {}, "epoch": 3}, other)
    with pytest.raises(ValueError, match="not a gmnn checkpoint"):
        load_model(other)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_model(tmp_path / "missing.ckpt")


def test_resume_from_other_variant_fails_before_training(run, tmp_path):
    out = tmp_path / "other"
    cfg = compose("train", stub_overrides(out, "evaluate=false", f"ckpt_path={run['last_checkpoint']}",
                                          model="gmnn_training_stubs.OtherNet"))
    with pytest.raises(ValueError, match="holds a 'tinypointnet' model, but a 'othernet' model"):
        train(cfg)
    assert not (out / "checkpoints").exists()


def test_resume_is_exact(tmp_path):
    # uninterrupted: 3 epochs; interrupted after epoch 1 and resumed with the same config
    full = train(compose("train", stub_overrides(tmp_path / "full", "evaluate=false", max_epochs=3)))
    half = train(compose("train", stub_overrides(tmp_path / "half", "evaluate=false", STOP, max_epochs=3)))
    assert half["global_step"] == 4
    res = train(compose("train", stub_overrides(tmp_path / "res", "evaluate=false", f"ckpt_path={half['last_checkpoint']}", max_epochs=3)))
    a, b = read_checkpoint(full["last_checkpoint"]), read_checkpoint(res["last_checkpoint"])
    assert (a["epoch"], a["global_step"]) == (b["epoch"], b["global_step"]) == (2, 12)
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k
    sa, sb = a["optimizer_states"][0]["state"], b["optimizer_states"][0]["state"]
    for i in sa:
        assert torch.equal(sa[i]["exp_avg"], sb[i]["exp_avg"])
    assert a["lr_schedulers"][0]["last_epoch"] == b["lr_schedulers"][0]["last_epoch"] == 12
