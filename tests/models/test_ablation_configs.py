"""The ablation experiments: one multirun file per table, each job changing only what its row names."""

import pytest
import torch
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from gmnn.models import SegmentationNet, nodes
from gmnn.models.variants import resolve
from gmnn.training.config import compose

from models_testutil import CONF, TINY, batch_of

DEFAULT_LEVELS, DEFAULT_WEIGHTS = [16, 32, 48, 64], [0.1, 0.2, 0.3, 0.4]
TABLE_V = [[3, 3, 9, 12], [8, 16, 24, 32], [16, 32, 48, 64], [25, 50, 75, 100], [40, 80, 160, 240]]
TABLE_IV = [[16 * i for i in range(1, n + 1)] for n in range(1, 8)]


def jobs(experiment):
    """The override list of each job of ``python train.py -m experiment=<experiment>``, from the
    file's hydra.sweeper.params, expanded by Hydra's own basic sweeper."""
    text = (CONF / "experiment" / f"{experiment}.yaml").read_text()
    assert text.startswith("# @package _global_")
    params = OmegaConf.load(CONF / "experiment" / f"{experiment}.yaml").hydra.sweeper.params
    parsed = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()])
    (batch,) = BasicSweeper.split_arguments(parsed, None)
    return [[f"experiment={experiment}", *job] for job in batch]


def model_cfg(overrides=()):
    """The model's arguments as the training builds them: the variant's nodes with the job's overrides."""
    return resolve(compose("train", list(overrides)).model)[1]


def built(cfg):
    return SegmentationNet(**nodes.merge(cfg, {"backbone": {"widths": TINY["widths"]}, "head": {"hidden": TINY["head_hidden"]}}))


def others(cfg, *backbone_keys):
    """``cfg`` without the backbone's ``backbone_keys`` (what an ablation row may change)."""
    return {**cfg, "backbone": {k: v for k, v in cfg["backbone"].items() if k not in backbone_keys}}


def _transition_levels(model):
    bb = model.backbone
    down = [(d.agg.levels.levels, d.agg.levels.weight.tolist()) for d in bb.down]
    up = [u.mix.log_prior.exp().tolist() for u in bb.up]
    return down, up


def test_table_v_rows_change_only_the_ccm_levels():
    default = model_cfg()
    rows = [model_cfg(job) for job in jobs("ablation_ksets")]
    assert [r["backbone"]["levels"] for r in rows] == TABLE_V
    ref = built(default)
    for row in rows:
        assert row["backbone"]["weights"] == pytest.approx(DEFAULT_WEIGHTS)   # 0.1..0.4 in every row
        # every other key is the default's (the down / up nodes spell the default levels out)
        assert others(row, "levels", "down", "up") == others(default, "levels", "down", "up")
        assert {k: v for k, v in row["backbone"]["down"].items() if k not in ("levels", "weights")} == \
            default["backbone"]["down"]
        model = built(row)
        blocks = [b.mixer for s in (*model.backbone.enc, *model.backbone.dec) for b in s]
        assert all(m.intra.levels.levels == row["backbone"]["levels"] for m in blocks)
        assert all(m.intra.levels.weight.tolist() == pytest.approx(DEFAULT_WEIGHTS) for m in blocks)
        assert _transition_levels(model) == _transition_levels(ref)              # down levels, up prior
    # the default's own row is the default model, parameter for parameter
    same = built(rows[2])
    torch.manual_seed(0)
    a = built(default).eval()
    same.load_state_dict(a.state_dict())
    b = batch_of(200, seed=1)
    with torch.no_grad():
        torch.testing.assert_close(same.eval()(b), a(b))


def test_table_iv_rows_are_16n_levels_up_to_112():
    rows = [model_cfg(job) for job in jobs("ablation_levels")]
    assert [r["backbone"]["levels"] for r in rows] == TABLE_IV
    assert TABLE_IV[-1][-1] == 112 and TABLE_IV[0] == [16]                     # row 1: the "~ PointMixer" level
    ref = _transition_levels(built(model_cfg()))
    for row in rows:
        assert row["backbone"]["weights"] is None                                # proportional to k
        model = built(row)
        w = model.backbone.dec[0][0].mixer.intra.levels.weight
        lv = row["backbone"]["levels"]
        torch.testing.assert_close(w, torch.tensor(lv, dtype=w.dtype) / sum(lv))
        assert _transition_levels(model) == ref
    four = built(rows[3]).backbone.dec[0][0].mixer.intra.levels.weight
    assert four.tolist() == pytest.approx(DEFAULT_WEIGHTS)


def test_inter_set_ablation_selects_each_operator():
    rows = [model_cfg(job) for job in jobs("ablation_interset")]
    assert [r["backbone"]["mixer"]["inter"] for r in rows] == ["edges", "summary", "none"]
    names = [type(built(r).backbone.dec[0][0].mixer.inter).__name__ for r in rows]
    assert names == ["EdgeInterSet", "InterSet", "NoneType"]


def test_value_position_ablation_switches_mixers_and_transitions_together():
    default = model_cfg()
    rows = [model_cfg(job) for job in jobs("ablation_values")]
    assert [r["backbone"]["mixer"]["value_pos"] for r in rows] == [True, False]
    assert rows[0] == default                                                    # the default is its first row
    for row in rows:
        assert others(row, "mixer", "down") == others(default, "mixer", "down")
        bb = built(row).backbone
        blocks = [b.mixer.intra for s in (*bb.enc, *bb.dec) for b in s]
        on = row["backbone"]["mixer"]["value_pos"]
        assert all((m.value_pos is not None) == on for m in blocks + [d.agg for d in bb.down])


@pytest.mark.parametrize("experiment", ["ablation_ksets", "ablation_levels", "ablation_interset", "ablation_values"])
def test_every_ablation_job_builds_and_runs(experiment):
    b = batch_of(250, seed=2)
    for job in jobs(experiment):
        model = built(model_cfg(job))
        with torch.no_grad():
            assert torch.isfinite(model.eval()(b)).all()
