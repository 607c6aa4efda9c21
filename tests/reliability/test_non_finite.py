"""A run that diverges stops with a clear error, saves nothing non-finite, and a
checkpoint with non-finite weights is refused where it is loaded (issue 32.5)."""

import pytest
import torch

from gmnn_inference_stubs import TinySegNet, write_checkpoint
from gmnn_training_stubs import stub_overrides
from gmnn.commands.train import train
from gmnn.config.errors import ConfigError
from gmnn.training.config import compose
from gmnn.training.module import NonFiniteLossError
from gmnn.training.train import validate_config


def test_an_infinite_learning_rate_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"^optimizer\.lr: expected a finite number > 0, got inf$"):
        validate_config(compose("train", ["optimizer.lr=inf", f"output_dir={tmp_path / 'run'}"]))


def test_a_nan_loss_stops_training_before_it_reaches_a_checkpoint(tmp_path):
    """lr=1e9 trained on NaN to the end, exit 0, checkpoints saved."""
    out = tmp_path / "run"
    with pytest.raises(NonFiniteLossError, match=r"train/loss is nan at step \d+ \(epoch 0, batch \d+\).*optimizer\.lr=1e\+09"):
        train(compose("train", stub_overrides(out, "evaluate=false", "~logger", "optimizer.lr=1e9", max_epochs=2)))
    assert not list(out.glob("checkpoints/*.ckpt"))


def test_a_checkpoint_with_non_finite_weights_is_refused(tmp_path):
    from gmnn.inference import Segmenter
    from gmnn.training.checkpoint import load_model

    model = TinySegNet(num_classes=3)
    with torch.no_grad():
        model.head.weight[0, 0] = float("nan")
    ck = write_checkpoint(tmp_path / "nan.ckpt", model, "gmnn_inference_stubs.TinySegNet", {"num_classes": 3}, 3)
    msg = r"nan\.ckpt': weight 'head\.weight' holds NaN or inf"
    with pytest.raises(ValueError, match=msg):
        load_model(ck)
    with pytest.raises(ValueError, match=msg):
        Segmenter.from_checkpoint(ck)


def test_resuming_from_non_finite_weights_is_refused(tmp_path):
    out = tmp_path / "run"
    first = train(compose("train", stub_overrides(out, "evaluate=false", "~logger", max_epochs=1)))
    ck = torch.load(first["last_checkpoint"], weights_only=True)
    ck["state_dict"]["model.head.bias"][0] = float("inf")
    torch.save(ck, tmp_path / "bad.ckpt")
    with pytest.raises(ValueError, match=r"ckpt_path: .*bad\.ckpt': weight 'head\.bias' holds NaN or inf"):
        validate_config(compose("train", stub_overrides(tmp_path / "run2", f"ckpt_path={tmp_path / 'bad.ckpt'}")))
