"""Checkpoints are data (issue 11, point 1): a checkpoint of plain tensors and primitives
must not call anything but a registered gmnn model / data module class, nor import a
module on its own say-so. Every poisoned file here would have written to ``victim.txt``
or created ``pwned.txt`` on main; the tests prove neither file was touched."""

import os
import sys
import textwrap

import pytest
import torch

from gmnn_inference_stubs import TinySegNet, write_checkpoint
from gmnn.training.checkpoint import load_model


@pytest.fixture
def victim(tmp_path):
    path = tmp_path / "victim.txt"
    path.write_text("precious\n")
    os.utime(path, (1_000_000_000, 1_000_000_000))
    yield path
    # nothing touched: same bytes, same time stamp, and no file created beside it
    assert path.read_text() == "precious\n" and path.stat().st_mtime == 1_000_000_000
    assert not (tmp_path / "pwned.txt").exists()


def poisoned(tmp_path, model_config, name="poison.ckpt", **extra_meta):
    """A checkpoint of plain tensors and primitives, in the training layout."""
    ckpt = {
        "state_dict": {"model.w": torch.zeros(2)},
        "hyper_parameters": {"model": model_config, "num_classes": 2, "plugins": extra_meta.pop("plugins", [])},
        "gmnn": {"format": 1, "variant": "gmnn", "model_config": model_config, "num_classes": 2, **extra_meta},
    }
    path = tmp_path / name
    torch.save(ckpt, path)
    return path


def attacks(victim):
    v = str(victim)
    return {
        "open_with_args": ({"_target_": "builtins.open", "_args_": [v, "w"]}, r"'_args_'.*refused"),
        "open_with_kwargs": ({"_target_": "builtins.open", "file": v, "mode": "w"},
                             r"class 'builtins.open' is not a registered model"),
        "print_into_nested_open": ({"_target_": "builtins.print", "file": {"_target_": "builtins.open", "_args_": [v, "a"]}},
                                   r"nested _target_ is refused"),
        "registered_model_with_nested_open": (
            {"_target_": "gmnn.models.GMNN", "mixer_args": {"score": {"_target_": "builtins.open", "file": v, "mode": "w"}}},
            r"model config\.mixer_args\.score\._target_: a nested _target_ is refused"),
        "partial": ({"_target_": "gmnn.models.GMNN", "_partial_": True}, r"'_partial_'.*refused"),
        "os_system": ({"_target_": "os.system", "command": f"touch {victim.parent / 'pwned.txt'}"},
                      r"'os.system' is not a registered model"),
        "interpolation": ({"_target_": "gmnn.models.GMNN", "widths": "${oc.env:HOME}"}, r"interpolation"),
    }


@pytest.mark.parametrize("case", ["open_with_args", "open_with_kwargs", "print_into_nested_open",
                                  "registered_model_with_nested_open", "partial", "os_system", "interpolation"])
def test_poisoned_model_config_is_refused_and_touches_nothing(tmp_path, victim, case):
    from gmnn.inference import Segmenter
    from gmnn.inference.cli import run
    from gmnn.training.config import compose

    config, match = attacks(victim)[case]
    path = poisoned(tmp_path, config)
    with pytest.raises(ValueError, match=match):
        load_model(path)
    with pytest.raises(ValueError, match=match):
        Segmenter.from_checkpoint(path)
    rec = tmp_path / "rec.csv"
    rec.write_text("x,y,p,t\n1,2,1,0\n3,4,0,10\n")
    with pytest.raises(ValueError, match=match):  # what predict.py ckpt=... runs
        run(compose("predict", [f"ckpt={path}", f"input={rec}", "progress=false"]))
    from gmnn.evaluation.evaluate import evaluate

    with pytest.raises(ValueError, match=match):  # what evaluate.py ckpt=... runs
        evaluate(compose("eval", [f"ckpt={path}", f"out_dir={tmp_path / 'report'}"]))
    assert not (tmp_path / "rec.pred.h5").exists() and not (tmp_path / "report").exists()


@pytest.mark.slow
def test_poisoned_checkpoint_through_the_entry_points(tmp_path, victim):
    """``predict.py ckpt=...`` and ``evaluate.py ckpt=...`` as a user runs them."""
    import subprocess

    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = poisoned(tmp_path, {"_target_": "builtins.open", "_args_": [str(victim), "w"]})
    rec = tmp_path / "rec.csv"
    rec.write_text("x,y,p,t\n1,2,1,0\n3,4,0,10\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([repo, os.environ.get("PYTHONPATH", "")])}
    for script, args in (("predict.py", [f"input={rec}"]), ("evaluate.py", [f"out_dir={tmp_path / 'report'}"])):
        r = subprocess.run([sys.executable, os.path.join(repo, script), f"ckpt={path}", *args], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode != 0 and "'_args_'" in r.stderr and "refused" in r.stderr, (script, r.stderr[-2000:])
    assert not (tmp_path / "report").exists() and not (tmp_path / "rec.pred.h5").exists()


def test_poisoned_data_config_is_refused_by_evaluate(tmp_path, victim):
    """evaluate.py without data= rebuilds the data from the checkpoint: same rules."""
    from gmnn.evaluation.evaluate import evaluate_checkpoints

    model = TinySegNet(num_classes=2)
    for i, data in enumerate([{"_target_": "builtins.open", "_args_": [str(victim), "w"]},
                              {"_target_": "builtins.open", "file": str(victim), "mode": "w"},
                              {"_target_": "gmnn.data.datamodule.EventDataModule",
                               "augment": {"_target_": "builtins.open", "file": str(victim), "mode": "w"}}]):
        path = write_checkpoint(tmp_path / f"c{i}.ckpt", model, "gmnn_inference_stubs.TinySegNet", {"num_classes": 2}, 2)
        ck = torch.load(path, weights_only=True)
        ck["gmnn"]["data_config"] = ck["hyper_parameters"]["data"] = data
        torch.save(ck, path)
        load_model(path)  # the model itself is fine
        with pytest.raises(ValueError, match=r"(not a registered data module|'_args_'.*refused|nested _target_)"):
            evaluate_checkpoints([path], out_dir=tmp_path / "report")
    assert not (tmp_path / "report").exists()


def test_target_in_a_module_not_yet_imported_is_not_imported(tmp_path, victim, monkeypatch):
    (tmp_path / "evil_target_mod.py").write_text(f"open({str(tmp_path / 'pwned.txt')!r}, 'w').write('x')\nclass Net: pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    path = poisoned(tmp_path, {"_target_": "evil_target_mod.Net"})
    with pytest.raises(ValueError, match="'evil_target_mod.Net' is not a registered model"):
        load_model(path)
    assert "evil_target_mod" not in sys.modules


PLUGIN = textwrap.dedent("""
    # a plugin that registers a model class and, being code, could do anything on import
    open({pwned!r}, "w").write("imported")
    from torch import nn
    from gmnn.registry import MODELS

    class PluginNet(nn.Module):
        def __init__(self, num_classes=2):
            super().__init__()
            self.w = nn.Parameter(nn.init.zeros_(nn.Parameter(__import__("torch").empty(2))))

    MODELS.register({name!r}, PluginNet)
""")


@pytest.mark.parametrize("where", ["run_plugins", "model_config_plugins"])
def test_checkpoint_plugins_are_imported_only_when_named(tmp_path, monkeypatch, where):
    name = f"gmnn_test_plugin_{where}"
    pwned = tmp_path / "pwned.txt"
    (tmp_path / f"{name}.py").write_text(PLUGIN.format(pwned=str(pwned), name=name))
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg = {"_target_": f"{name}.PluginNet", "num_classes": 2}
    if where == "model_config_plugins":
        cfg["plugins"] = [name]
        path = poisoned(tmp_path, {**cfg, "plugins": [name]})
    else:
        path = poisoned(tmp_path, cfg, plugins=[name])
    with pytest.raises(ValueError, match=rf"needs the plugin module\(s\) '{name}'.*plugins=\[{name}\]"):
        load_model(path)
    assert not pwned.exists() and name not in sys.modules
    if where == "model_config_plugins":
        return  # PluginNet takes no 'plugins' argument; the refusal above is the point
    try:
        model, _ = load_model(path, plugins=[name])  # the user names it: imported, registered, built
        assert type(model).__name__ == "PluginNet" and pwned.read_text() == "imported"
    finally:
        sys.modules.pop(name, None)
        from gmnn.registry import MODELS

        MODELS.unregister(name)


@pytest.mark.parametrize("target", ["gmnn.models.SegmentationNet", "gmnn.models.GMNN"])
def test_registered_models_still_load(tmp_path, target):
    """Today's target and the variant class a checkpoint named before the variants became
    configs (gmnn.models.GMNN: its stored arguments, without ``name``) rebuild the same net."""
    from gmnn.models import GMNN, SegmentationNet

    small = dict(num_classes=2, widths=[8, 8, 8, 8, 8], enc_blocks=[0, 1, 1, 1, 1], levels=[4, 8], weights=[0.5, 0.5])
    model = GMNN(**small)
    stored = model.get_config()
    if target == "gmnn.models.GMNN":  # what the class wrote: flat arguments, no name, plugins; no instance head then
        model = GMNN(**small, instance_head=None)
        stored = small | {"plugins": []}
    path = write_checkpoint(tmp_path / "g.ckpt", model, target, stored, 2)
    back, info = load_model(path, expected_variant="gmnn")
    assert type(back) is SegmentationNet and info["variant"] == "gmnn" and back.config["name"] == "gmnn"
    for k, v in model.state_dict().items():
        assert torch.equal(back.state_dict()[k], v)


def test_a_run_of_a_variant_class_checkpoint_resumes_with_todays_config(tmp_path):
    from omegaconf import OmegaConf

    from gmnn.models import GMNN
    from gmnn.training.train import check_resume_checkpoint

    small = dict(num_classes=2, widths=[8, 8, 8, 8, 8], levels=[4, 8], weights=[0.5, 0.5])
    model = GMNN(**small, instance_head=None)  # the variant classes predate the instance heads
    path = write_checkpoint(tmp_path / "old.ckpt", model, "gmnn.models.GMNN", small, 2)
    today = OmegaConf.create({"model": {"_target_": "gmnn.models.SegmentationNet", "name": "gmnn"}})
    check_resume_checkpoint(str(path), "gmnn", today)  # the same SegmentationNet: accepted
    with pytest.raises(ValueError, match="holds a 'gmnn' model, but a 'gtnn' model"):
        check_resume_checkpoint(str(path), "gtnn", today)
    with pytest.raises(ValueError, match="holds a model of class 'gmnn.models.SegmentationNet', but the config builds "
                                         "'gmnn.models.EVSegNet'"):
        check_resume_checkpoint(str(path), "gmnn", OmegaConf.create({"model": {"_target_": "gmnn.models.EVSegNet"}}))


def test_the_packaged_checkpoint_is_todays_default_gmnn():
    from gmnn.models import GMNN, SegmentationNet
    from gmnn.pretrained import pretrained_path
    from gmnn.training.checkpoint import checkpoint_info, read_checkpoint

    path = pretrained_path()
    assert checkpoint_info(read_checkpoint(path), path)["model_config"]["_target_"] == "gmnn.models.SegmentationNet"
    model, info = load_model(path)  # its flat config, converted to nodes (gmnn.models.convert)
    assert type(model) is SegmentationNet and info["variant"] == "gmnn" and model.config["name"] == "gmnn"
    table = GMNN.DEFAULTS["backbone"]
    for key in ("enc_blocks", "dec_blocks", "weights"):
        assert model.config["backbone"][key] == table[key], key
    assert model.config["backbone"]["mixer"]["value_pos"] is True and model.config["backbone"]["down"]["value_pos"] is True
    today = GMNN(num_classes=2, instance_head=None)  # the packaged file predates the instance head
    assert {k: v.shape for k, v in model.state_dict().items()} == {k: v.shape for k, v in today.state_dict().items()}
    assert model.backbone.enc[1][0].mixer.intra.value_pos is not None


def test_a_checkpoint_from_before_value_pos_loads_without_it(tmp_path):
    """Stored configs of runs before the position embedding of the values name no value_pos:
    they rebuild as they were trained (off), weights and all, not with today's default."""
    from gmnn.models import GMNN
    from gmnn.models.convert import FLAT_BASE, FLAT_VARIANTS

    old = {"inter": "edges", "inter_k": None, "score": "ccm"}
    small = dict(num_classes=2, widths=[8, 8, 8, 8, 8], levels=[4, 8], weights=[0.5, 0.5], mixer_args=old, down_args={})
    # today's overrides merge into the variant's nodes: value_pos off is said explicitly here
    model = GMNN(**small | {"mixer_args": {**old, "value_pos": False}, "down_args": {"value_pos": False}},
                 instance_head=None)
    assert model.backbone.enc[1][0].mixer.intra.value_pos is None
    for target in ("gmnn.models.SegmentationNet", "gmnn.models.GMNN"):
        # the flat layout as each wrote it: SegmentationNet every argument, the variant class its own
        stored = {**FLAT_BASE, **FLAT_VARIANTS["gmnn"], **small} if target.endswith("SegmentationNet") else \
            small | {"plugins": []}
        back, _ = load_model(write_checkpoint(tmp_path / "old.ckpt", model, target, stored, 2))
        assert back.backbone.enc[1][0].mixer.intra.value_pos is None and back.backbone.down[0].agg.value_pos is None
        for k, v in model.state_dict().items():
            assert torch.equal(back.state_dict()[k], v)
