"""Warm start (init_from): matching tensors are copied, the rest keeps its initialisation."""

import pytest
import torch

from gmnn.models import GMNN
from gmnn.training.config import compose
from gmnn.training.train import validate_config
from gmnn.training.warm_start import warm_start

SMALL = dict(widths=[8, 16, 16, 16, 16], enc_blocks=[0, 1, 1, 1, 1], dec_blocks=[1, 1, 1, 1, 0])


def _save(model, path):
    torch.save({"state_dict": {f"model.{k}": v for k, v in model.state_dict().items()}}, path)
    return str(path)


def test_warm_start_copies_all_but_the_mismatched_head(tmp_path):
    torch.manual_seed(0)
    src = GMNN(num_classes=2, **SMALL)
    torch.manual_seed(1)
    dst = GMNN(num_classes=16, **SMALL)
    fresh = {k: v.clone() for k, v in dst.state_dict().items()}
    out = warm_start(dst, _save(src, tmp_path / "a.ckpt"))
    assert out["skipped"] and all(fresh[k].shape != src.state_dict()[k].shape for k in out["skipped"])
    assert len(out["loaded"]) + len(out["skipped"]) == len(fresh)
    for k in out["loaded"]:
        assert torch.equal(dst.state_dict()[k], src.state_dict()[k]), k
    for k in out["skipped"]:
        assert torch.equal(dst.state_dict()[k], fresh[k]), k
    # something real was copied: a loaded weight differs from dst's own initialisation
    assert any(not torch.equal(fresh[k], src.state_dict()[k]) for k in out["loaded"] if fresh[k].is_floating_point())


def test_warm_start_refuses_another_architecture_and_weightless_files(tmp_path):
    other = GMNN(num_classes=2, widths=[8, 8, 8, 8, 8], enc_blocks=[0, 2, 2, 2, 2], dec_blocks=[2, 2, 2, 2, 0])
    with pytest.raises(ValueError, match="matches only"):
        warm_start(GMNN(num_classes=2, **SMALL), _save(other, tmp_path / "o.ckpt"))
    torch.save({"epoch": 3}, tmp_path / "w.ckpt")
    with pytest.raises(ValueError, match="no 'state_dict'"):
        warm_start(GMNN(num_classes=2, **SMALL), str(tmp_path / "w.ckpt"))


def test_missing_init_from_is_a_config_error_before_anything_is_built(tmp_path):
    cfg = compose("train", [f"output_dir={tmp_path / 'run'}", f"init_from={tmp_path / 'nope.ckpt'}"])
    with pytest.raises(FileNotFoundError, match="init_from.*nope.ckpt"):
        validate_config(cfg)
    assert not (tmp_path / "run").exists()


def test_pretrained_name_warm_starts_its_own_variant_only():
    from gmnn.training.warm_start import warm_start_for

    # the packaged model is the object-vs-background GMNN: a 16-class GMNN takes all but the head's output layer
    # (and the instance head, which the head-free packaged model does not have: it starts fresh)
    out = warm_start_for(GMNN(num_classes=16), "pretrained", "gmnn")
    assert [k for k in out["skipped"] if not k.startswith("instance_head.")] == ["head.out.weight", "head.out.bias"]
    assert "instance_head.out.weight" in out["skipped"]
    assert warm_start_for(torch.nn.Linear(2, 2), "pretrained", "pointmixer") is None
    assert warm_start_for(GMNN(num_classes=16, **SMALL), "pretrained", "gmnn") is None  # another size


def test_the_16_class_recipe_warm_starts_and_the_default_does_not():
    assert compose("train", ["data=synthetic"]).init_from == "pretrained"
    assert compose("train", []).init_from is None


def test_the_16_class_recipe_brings_the_object_head_to_point_models_only():
    from omegaconf import OmegaConf

    def model(over):
        return OmegaConf.to_container(compose("train", over).model, resolve=True)

    assert model(["data=synthetic"])["object_head"] == {"name": "pointnet"}
    assert model(["data=synthetic", "model=pointmixer"])["object_head"] == {"name": "pointnet"}
    assert model(["data=synthetic", "point_object_head=null"])["object_head"] is None
    assert model([])["object_head"] is None  # object vs background: none
    assert "object_head" not in model(["data=synthetic", "model=evsegnet"])  # frame models have none
    from gmnn.training.warm_start import warm_start_for

    # a GMNN with an object head still takes the packaged weights; the object head starts fresh
    out = warm_start_for(GMNN(num_classes=16, object_head={"name": "pointnet"}), "pretrained", "gmnn")
    assert out is not None and any(k.startswith("object_head.") for k in out["skipped"])
    assert not any(k.startswith("object_head.") for k in out["loaded"])
