"""Each variant builds from its YAML, trains a step, rebuilds from its primitive config."""

import json

import hydra
import pytest
import torch
from omegaconf import OmegaConf

from gmnn.models import GMNN, GTNN, VARIANT_NODES, VARIANTS, PointMixerNet, SegmentationNet, count_parameters
from gmnn.models import nodes
from gmnn.models.registries import ALL as MODEL_REGISTRIES
from gmnn.models.summary import format_breakdown, parameter_breakdown

from models_testutil import TINY, batch_of, graph, model_yaml as _yaml, randomise_norms

CLASSES = {"gmnn": GMNN, "pointmixer": PointMixerNet, "gtnn": GTNN}


@pytest.mark.parametrize("name", ["gmnn", "pointmixer", "gtnn"])
def test_yaml_instantiates_and_trains(name):
    # at least 2 heads per width (a one-head inter-set residual is a per-node constant that
    # LayerNorm removes) and graphs that keep 2 nodes at the coarsest resolution (a softmax
    # over one node passes no gradient to its scores)
    model = hydra.utils.instantiate(_yaml(name, **{**TINY, "widths": [16, 16, 32, 32, 32]}))
    assert type(model) is SegmentationNet and VARIANTS[name] is CLASSES[name] and model.config["name"] == name
    assert model.num_classes == 16 and model.in_channels == 0  # the YAML's defaults without a data group
    b = batch_of(420, 330, seed=3)
    out, raw = model.forward_outputs(b)  # raw: the instance head's output (gmnn's config has one)
    assert out.shape == (750, 16) and torch.isfinite(out).all()
    loss = torch.nn.functional.cross_entropy(out, torch.randint(0, 16, (750,)))
    (loss if raw is None else loss + raw.square().mean()).backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert missing == []
    assert sum(float(p.grad.abs().sum()) > 0 for p in model.parameters()) >= 0.9 * len(list(model.parameters()))


def test_yaml_reads_the_data_group():
    root = OmegaConf.create({"data": {"num_classes": 7, "in_channels": 1}, "model": _yaml("gmnn", **TINY)})
    model = hydra.utils.instantiate(root.model)
    assert model.num_classes == 7 and model.in_channels == 1
    out = model(graph(100, x_dim=1))
    assert out.shape == (100, 7)


@pytest.mark.parametrize("cls", [GMNN, PointMixerNet, GTNN])
def test_rebuild_from_primitive_config(cls):
    model = cls(num_classes=5, **TINY)
    randomise_norms(model)
    cfg = model.get_config()
    assert json.loads(json.dumps(cfg)) == cfg  # primitives only
    again = cls(**cfg)
    again.load_state_dict(model.state_dict(), strict=True)
    b = batch_of(150, seed=1)
    torch.testing.assert_close(model.predict(b), again.predict(b))
    assert model.training  # predict() restores the mode


def test_hydra_containers_become_primitives():
    model = hydra.utils.instantiate(_yaml("gmnn", **TINY))
    backbone = model.config["backbone"]
    assert type(backbone["widths"]) is list and type(backbone["mixer"]) is dict and type(model.config["head"]) is dict


def test_default_gmnn_size_is_near_the_papers():
    model = GMNN()
    total = count_parameters(model)
    assert abs(total - 3.9e6) <= 0.15 * 3.9e6, total
    rows = parameter_breakdown(model)
    assert sum(c for _, c in rows) == total
    assert "total" in format_breakdown(model) and rows[0][0] == "stem" and [r[0] for r in rows[-2:]] == ["head", "instance_head"]


def test_node_features_and_input_errors():
    model = GMNN(in_channels=2, **TINY)
    assert model(graph(80, x_dim=2)).shape == (80, 16)
    with pytest.raises(ValueError, match="x"):
        model(graph(80))
    with pytest.raises(ValueError, match="x: expected shape"):
        model(graph(80, x_dim=3))
    plain = GMNN(**TINY)
    with pytest.raises(ValueError, match="pos"):
        plain({"batch": torch.zeros(3, dtype=torch.long)})
    with pytest.raises(ValueError, match="pos"):
        plain({"pos": torch.rand(5, 2)})
    with pytest.raises(ValueError, match="pos"):
        plain({"pos": torch.rand(0, 3)})
    with pytest.raises(ValueError, match="batch"):
        plain({"pos": torch.rand(5, 3), "batch": torch.tensor([1, 0, 0, 0, 0])})


@pytest.mark.parametrize("kwargs,match", [
    (dict(widths=[8]), "widths"), (dict(enc_blocks=[1, 1]), "enc_blocks"), (dict(num_classes=0), "num_classes"),
    (dict(mixer="nope"), "unknown mixer 'nope'"), (dict(norm="group"), "norm"), (dict(norm=["batch"]), "norm"), (dict(bogus=1), r"^model\.bogus: unknown key of SegmentationNet"),
    (dict(widths=[12, 16, 16, 32, 32]), "share_planes"), (dict(plugins=["no_such_module_xyz"]), "plugin"),
    (dict(mid="pool"), "mid"), (dict(stage_levels=[[16], [16]]), "stage_levels"),
])
def test_bad_configuration_raises(kwargs, match):
    with pytest.raises((ValueError, KeyError, ImportError), match=match):
        GMNN(**{**TINY, **kwargs})


def test_segmentation_net_is_the_common_base():
    assert all(type(c(**TINY)) is SegmentationNet for c in CLASSES.values())


def _defaults_written_twice(node, registry, where):
    """Keys of a variant's node whose value is its part's signature default (written twice)."""
    name = node["name"] if isinstance(node, dict) else node
    entry = registry.get(name)
    import inspect

    params = inspect.signature(entry).parameters
    out = []
    for key, value in (node.items() if isinstance(node, dict) else []):
        if key != "name" and key in params and params[key].default == value:
            out.append(f"{where}.{key}")
        child = {"mixer": "mixer", "down": "transition_down", "up": "transition_up"}.get(key)
        if child and registry.kind == "backbone":
            out += _defaults_written_twice(value, MODEL_REGISTRIES[child], f"{where}.{key}")
    return out


def test_a_variant_is_its_node_table():
    """Each value is written once: a variant's table (gmnn.models.variants) sets only what differs
    from its parts' signature defaults; its YAML names the builder and holds no part value."""
    from omegaconf import OmegaConf

    from models_testutil import CONF

    for name, table in VARIANT_NODES.items():
        assert _defaults_written_twice(table.get("backbone", "unet"), MODEL_REGISTRIES["backbone"], "backbone") == []
        yaml = OmegaConf.to_container(OmegaConf.load(CONF / "model" / f"{name}.yaml"))
        # object_head reads the top-level point_object_head (the recipe's), never a value of its own
        assert yaml.pop("object_head") == "${oc.select:point_object_head,null}"
        assert set(yaml) - {"_target_", "num_classes", "in_channels", "name", "backbone", "head", "instance_head"} == set()
        if name != "segmentation_net":
            assert yaml["_target_"] == f"gmnn.models.{CLASSES[name].__name__}" and set(yaml) == {
                "_target_", "num_classes", "in_channels"}
    assert type(SegmentationNet(num_classes=3)) is SegmentationNet  # the generic one: its signature's defaults


def test_overrides_merge_node_by_node():
    """A node without a name (or with the same) updates the variant's; one naming another part replaces it."""
    cfg = GMNN.config(backbone={"mixer": {"inter_k": 16}, "widths": [8, 16, 16, 32, 32]})
    assert cfg["backbone"]["mixer"] == {"name": "ccm", "value_pos": True, "inter_k": 16}
    assert cfg["backbone"]["enc_blocks"] == [0, 1, 2, 4, 1] and cfg["backbone"]["widths"] == [8, 16, 16, 32, 32]
    cfg = GMNN.config(backbone={"mixer": {"name": "pointmixer"}})
    assert cfg["backbone"]["mixer"] == {"name": "pointmixer"}
    assert GMNN.config(mixer_args={"inter_k": 16})["backbone"]["mixer"]["inter_k"] == 16  # the flat layout, converted
    assert nodes.merge("linear", {"hidden": 8}) == {"name": "linear", "hidden": 8}
