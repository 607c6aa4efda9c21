"""The object-level loss (gmnn.training.object_losses): one cross-entropy term per ground-truth object."""

import pytest
import torch
import torch.nn.functional as F
from torch_geometric.data import Batch, Data

from gmnn.training.object_losses import ObjectLoss, build_object_loss, mean_logits, object_index
from gmnn.training.module import SegmentationModule

TINY = dict(widths=[8, 16, 16, 32, 32], head_hidden=8, num_classes=4)


def test_object_index_pairs_graph_and_id_and_takes_the_majority_class():
    target = torch.tensor([0, 2, 2, 3, 1, 1, -1, 3])
    instance = torch.tensor([0, 1, 1, 1, 1, 2, 2, 0])  # id 1 spans both graphs: two objects
    batch = torch.tensor([0, 0, 0, 0, 1, 1, 1, 1])
    has, idx, cls = object_index(target, instance, batch)
    assert has.tolist() == [False, True, True, True, True, True, False, False]  # background, void, crowd out
    assert cls.tolist() == [2, 1, 1]  # graph 0 id 1: 2 of 3 events say class 2
    assert idx.tolist() == [0, 0, 0, 1, 2]


def test_mean_logits_is_cross_entropy_of_each_objects_mean():
    torch.manual_seed(0)
    logits = torch.randn(6, 4, requires_grad=True)
    target = torch.tensor([1, 1, 3, 3, 3, 0])
    instance = torch.tensor([1, 1, 2, 2, 2, 0])
    batch = torch.zeros(6, dtype=torch.long)
    got = mean_logits(logits, target, instance, batch)
    want = F.cross_entropy(torch.stack([logits[:2].mean(0), logits[2:5].mean(0)]), torch.tensor([1, 3]))
    assert torch.allclose(got, want)
    got.backward()
    assert logits.grad[5].abs().sum() == 0  # background events take no part
    assert torch.allclose(logits.grad[0], logits.grad[1])  # one object, one push


def test_no_object_gives_zero_with_a_graph():
    logits = torch.randn(3, 4, requires_grad=True)
    loss = mean_logits(logits, torch.zeros(3, dtype=torch.long), torch.zeros(3, dtype=torch.long), torch.zeros(3, dtype=torch.long))
    assert float(loss.detach()) == 0.0 and loss.requires_grad


def test_build_off_by_default_and_checks_options():
    assert build_object_loss(None) is None and build_object_loss({"weight": 0.0, "name": "mean_logits"}) is None
    assert isinstance(build_object_loss({"weight": 0.5, "name": None}), ObjectLoss)
    with pytest.raises(ValueError, match="object_loss.weight"):
        build_object_loss({"weight": -1.0})
    with pytest.raises(Exception, match="object_loss"):
        build_object_loss({"weight": 1.0, "name": "mean_logits", "gamma": 2.0})
    with pytest.raises(Exception, match="object_loss"):
        build_object_loss({"weight": 1.0, "name": "no_such_loss"})


def _batch():
    torch.manual_seed(0)
    gs = []
    for _ in range(2):
        pos = torch.rand(120, 3)
        inst = (pos[:, 0] > 0.5).long() * (1 + (pos[:, 1] > 0.5).long())
        gs.append(Data(pos=pos, y=inst * 1 + (inst == 2).long(), instance=inst, pix=(pos[:, :2] * 300).long()))
    return Batch.from_data_list(gs)


def test_step_adds_weighted_object_loss():
    from gmnn.models import variant_config

    cfg = {"_target_": "gmnn.models.SegmentationNet", **variant_config("gmnn"), **TINY, "instance_head": None}
    losses = {}
    for weight in (0.0, 2.0):
        torch.manual_seed(0)
        module = SegmentationModule(cfg, 4, object_loss={"weight": weight, "name": "mean_logits"})
        assert (module.object_criterion is None) == (weight == 0.0)
        module.eval()
        b = _batch()
        with torch.no_grad():
            losses[weight] = float(module._step(b, "val", module.val_metrics))
            logits = module.model(b)
        semantic = float(module.criterion(logits, b.y))
    term = float(mean_logits(logits, b.y, b.instance, b.batch))
    assert losses[0.0] == pytest.approx(semantic, rel=1e-5)
    assert losses[2.0] == pytest.approx(semantic + 2.0 * term, rel=1e-5)
