"""Instance heads, their grouping and losses (issue 29): shapes, zero loss at the optimum,
grouping that separates and merges, every point variant with a head, old configs unchanged."""

import numpy as np
import pytest
import torch
from torch_geometric.data import Batch, Data

from gmnn.instances import group_points, pixel_components
from gmnn.models import build_variant
from gmnn.models.registries import INSTANCE_HEADS
from gmnn.training.instance_losses import discriminative, offset_l1

from models_testutil import TINY

HEADS = [{"name": "offsets"}, {"name": "embedding", "dim": 3}]


def blobs(centres, n=30, spread=0.002, seed=0):
    rng = np.random.default_rng(seed)
    return np.concatenate([np.asarray(c) + spread * rng.standard_normal((n, 2)) for c in centres])


def test_grouping_separates_two_blobs_and_merges_one():
    pts = blobs([(0.2, 0.2), (0.7, 0.6)])
    ids = group_points(pts, np.zeros(len(pts)), radius=0.02)
    assert len(set(ids[:30])) == 1 and len(set(ids[30:])) == 1 and ids[0] != ids[30]
    one = group_points(blobs([(0.5, 0.5)]), np.zeros(30), radius=0.02)
    assert set(one.tolist()) == {1}


def test_grouping_windows_apart_and_small_groups_joined():
    pts = blobs([(0.2, 0.2), (0.2, 0.2)])  # the same place in two windows
    batch = np.repeat([0, 1], 30)
    ids = group_points(pts, batch, radius=0.02)
    assert set(ids[:30]) == {1} and set(ids[30:]) == {1}  # ids per window, each window one group
    stray = np.concatenate([blobs([(0.2, 0.2)]), [[0.5, 0.5]]])
    ids = group_points(stray, np.zeros(31), radius=0.02, min_size=5)
    assert set(ids.tolist()) == {1}  # the lone point joins the only big group
    assert set(group_points(stray, np.zeros(31), radius=0.02).tolist()) == {1, 2}


def test_grouping_in_more_dimensions_and_bad_radius():
    rng = np.random.default_rng(1)
    pts = np.concatenate([rng.normal(0, 0.1, (40, 4)), rng.normal(3, 0.1, (40, 4))])
    ids = group_points(pts, np.zeros(80), radius=1.0)
    assert len(set(ids[:40])) == 1 and len(set(ids[40:])) == 1 and ids[0] != ids[40]
    with pytest.raises(ValueError, match="radius"):
        group_points(pts, np.zeros(80), radius=0.0)


def test_pixel_components():
    pix = np.array([[10, 10], [12, 10], [100, 100], [200, 200]])
    obj = np.array([True, True, True, False])
    ids = pixel_components(pix, obj, np.zeros(4), radius=2)
    assert ids[0] == ids[1] != ids[2] and ids[3] == 0 and ids[0] > 0


def _instances_batch():
    pos = torch.rand(60, 3)
    inst = torch.tensor([0] * 20 + [1] * 20 + [2] * 20)
    batch = torch.tensor([0] * 30 + [1] * 30)
    return pos, inst, batch


def test_offset_loss_zero_for_perfect_offsets():
    pos, inst, batch = _instances_batch()
    target = torch.zeros(60, 2)
    for b in (0, 1):
        for i in (1, 2):
            m = (batch == b) & (inst == i)
            target[m] = pos[m, :2].mean(0) - pos[m, :2]
    assert float(offset_l1(target, pos, inst, batch)) == pytest.approx(0.0, abs=1e-6)
    assert float(offset_l1(target + 0.1, pos, inst, batch)) == pytest.approx(0.2, rel=1e-4)  # |0.1| + |0.1|
    assert float(offset_l1(target, pos, torch.zeros(60, dtype=torch.long), batch)) == 0.0


def test_discriminative_loss_zero_when_clusters_tight_and_apart():
    pos, inst, batch = _instances_batch()
    emb = torch.zeros(60, 3)
    emb[inst == 1] = torch.tensor([0.0, 0.0, 0.0])
    emb[inst == 2] = torch.tensor([4.0, 0.0, 0.0])
    loss = discriminative(emb, pos, inst, batch, delta_v=0.5, delta_d=1.5, gamma=0.0)
    assert float(loss) == pytest.approx(0.0, abs=1e-6)
    close = emb.clone()
    close[inst == 2] = torch.tensor([1.0, 0.0, 0.0])  # means 1 apart, margin 2 * 1.5: pushed
    assert float(discriminative(close, pos, inst, batch, delta_v=0.5, delta_d=1.5, gamma=0.0)) > 0.5


@pytest.mark.parametrize("variant", ["gmnn", "pointmixer", "gtnn"])
@pytest.mark.parametrize("head", HEADS, ids=lambda h: h["name"])
def test_every_point_variant_carries_a_head(variant, head):
    torch.manual_seed(0)
    m = build_variant(variant, num_classes=2, instance_head=head, **TINY)
    g = [Data(pos=torch.rand(n, 3), pix=torch.randint(0, 300, (n, 2))) for n in (150, 120)]
    b = Batch.from_data_list(g)
    logits, raw = m.forward_outputs(b)
    out_dim = 2 if head["name"] == "offsets" else head["dim"]
    assert logits.shape == (270, 2) and raw.shape == (270, out_dim)
    m.eval()
    assert torch.allclose(m(b), m.forward_outputs(b)[0])  # forward = the logits of forward_outputs
    labels, ids = m.segment(b)
    assert labels.shape == ids.shape == (270,) and bool((ids[labels == 0] == 0).all())
    rebuilt = type(m)(**m.get_config())
    assert isinstance(rebuilt.instance_head, INSTANCE_HEADS.get(head["name"]))


def test_head_free_model_unchanged():
    m = build_variant("gmnn", num_classes=2, instance_head=None, **TINY)
    assert m.instance_head is None and not any(k.startswith("instance_head") for k in m.state_dict())
    cfg = m.get_config()
    cfg.pop("instance_head")  # a config written before issue 29
    old = type(m)(**cfg)
    old.load_state_dict(m.state_dict())
    b = Batch.from_data_list([Data(pos=torch.rand(100, 3), pix=torch.randint(0, 300, (100, 2)))])
    assert torch.equal(old.predict(b), m.predict(b))
    logits, raw = m.forward_outputs(b)
    assert raw is None


def test_gmnn_config_carries_the_offsets_head():
    m = build_variant("gmnn", num_classes=2, **TINY)
    assert type(m.instance_head).__name__ == "OffsetHead" and m.instance_head.radius == 0.0175 and m.instance_head.min_size == 60
    assert build_variant("pointmixer", num_classes=2, **TINY).instance_head is None


def test_unknown_head_and_bad_argument_are_clear():
    with pytest.raises(Exception, match="instance_head"):
        build_variant("gmnn", num_classes=2, instance_head={"name": "nope"}, **TINY)
    with pytest.raises(ValueError, match="radius"):
        build_variant("gmnn", num_classes=2, instance_head={"name": "offsets", "radius": -1}, **TINY)
