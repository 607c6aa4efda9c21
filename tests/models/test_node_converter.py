"""The converter of the flat layout (gmnn.models.convert): models stored before the node layout,
the packaged one included, rebuild and give the SAME outputs (bit for bit); a stored config
with an unknown nested key is refused with one line naming it."""

from pathlib import Path

import pytest
import torch

from gmnn.models import SegmentationNet, upgrade_stored
from gmnn.pretrained import pretrained_path
from gmnn.registry import MODELS
from gmnn.config.errors import ConfigError
from gmnn.training.checkpoint import build_stored, load_model, read_checkpoint

# written by tests/fixtures/make_legacy_models.py on commit 5f631a7 (the last flat commit)
FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "legacy_models.pt"
CASES = torch.load(FIXTURE, weights_only=True)


@pytest.fixture(autouse=True)
def operator_path(monkeypatch):
    """The fixtures were written by the operator path: bit-equality holds on that path (the block
    kernel equals it to rounding, float64 to 1e-9: tests/ops/test_ccm_edges.py)."""
    from gmnn.models.mixers import CCMMixer

    monkeypatch.setattr(CCMMixer, "block_impl", "ops")


@pytest.mark.parametrize("case", [k for k in CASES if k != "packaged"])
def test_old_models_rebuild_with_the_same_outputs(case):
    old = CASES[case]
    model = build_stored(old["model_config"], MODELS, "model", case)
    model.load_state_dict(old["state_dict"], strict=True)
    model.eval()
    with torch.no_grad():
        logits, raw = model.forward_outputs(old["input"])
    assert torch.equal(logits, old["logits"])
    assert (raw is None) == (old["raw"] is None) and (raw is None or torch.equal(raw, old["raw"]))
    # the converted config is the node layout, and rebuilds the same model from its primitives
    cfg = model.get_config()
    if isinstance(model, SegmentationNet):
        assert "backbone" in cfg and "widths" not in cfg and "mixer_args" not in cfg
    again = type(model)(**cfg)
    again.load_state_dict(model.state_dict(), strict=True)
    with torch.no_grad():
        assert torch.equal(again.eval()(old["input"]), logits)


def test_the_packaged_model_loads_with_the_same_outputs():
    ckpt = read_checkpoint(pretrained_path())
    assert "mixer_args" in ckpt["gmnn"]["model_config"]  # still the flat layout on disk: converted on load
    model, info = load_model(pretrained_path())
    with torch.no_grad():
        assert torch.equal(model(CASES["packaged"]["input"]), CASES["packaged"]["logits"])
    assert info["variant"] == "gmnn" and model.config["backbone"]["mixer"]["value_pos"] is True


def test_the_conversion_of_the_packaged_config():
    flat = read_checkpoint(pretrained_path())["gmnn"]["model_config"]
    cfg = upgrade_stored(flat)
    assert cfg["_target_"] == "gmnn.models.SegmentationNet" and cfg["name"] == "gmnn"
    bb = cfg["backbone"]
    assert bb["name"] == "unet" and bb["widths"] == flat["widths"] and bb["levels"] == flat["levels"]
    assert bb["mixer"] == {"name": "ccm", **flat["mixer_args"]}
    assert bb["down"] == {"name": "mix", "ratio": 0.25, "sampler": "fps", "sampler_backend": "auto", "value_pos": True}
    assert bb["up"] == {"name": "reuse"}
    assert cfg["head"] == {"name": "linear", "hidden": None, "dropout": 0.0}
    assert upgrade_stored(cfg) == cfg  # the node layout passes unchanged


def _with_config(tmp_path, edit):
    ckpt = read_checkpoint(pretrained_path())
    edit(ckpt["gmnn"]["model_config"])
    path = tmp_path / "edited.ckpt"
    torch.save(ckpt, path)
    return path


@pytest.mark.parametrize("edit, match", [
    (lambda c: c["mixer_args"].update(inter_kk=16),
     r"^checkpoint '.*edited\.ckpt': model\.backbone\.mixer\.inter_kk: unknown key of mixer 'ccm'; did you mean 'inter_k'\?"),
    (lambda c: c.update(head_dropout=2.0), r"^checkpoint '.*': model\.head: dropout: expected a probability in \[0, 1\)"),
])
def test_a_stored_config_with_an_unknown_or_bad_key_is_refused_in_one_line(tmp_path, edit, match):
    path = _with_config(tmp_path, edit)
    with pytest.raises(ConfigError, match=match) as err:
        load_model(path)
    assert "\n" not in str(err.value)


def test_a_stored_node_config_is_checked_the_same_way(tmp_path):
    model, _ = load_model(pretrained_path())
    from gmnn.models import stored_config

    cfg = stored_config(model)
    cfg["backbone"]["mixer"]["inter_kk"] = 16
    ckpt = read_checkpoint(pretrained_path())
    ckpt["gmnn"]["model_config"] = cfg
    torch.save(ckpt, tmp_path / "nodes.ckpt")
    with pytest.raises(ConfigError, match=r"model\.backbone\.mixer\.inter_kk: unknown key.*did you mean 'inter_k'"):
        load_model(tmp_path / "nodes.ckpt")
