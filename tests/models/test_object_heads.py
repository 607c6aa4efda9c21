"""The object head (issue 28, gmnn.models.object_heads): groups, normalisation, the fusion of
its class into the per-event logits, its loss, its config and that it learns shapes."""

import math

import pytest
import torch
from torch_geometric.data import Batch, Data

from gmnn.config.errors import ConfigError
from gmnn.models import build_variant
from gmnn.models.object_heads import PointNetObjectHead, group_index
from gmnn.training.object_losses import object_head_loss

from models_testutil import TINY


def test_group_index_pairs_graph_and_id():
    ids = torch.tensor([0, 1, 1, 2, 1, 1, 0])
    batch = torch.tensor([0, 0, 0, 0, 1, 1, 1])
    has, idx, k = group_index(ids, batch)
    assert has.tolist() == [False, True, True, True, True, True, False]
    assert k == 3 and idx.tolist() == [0, 0, 1, 2, 2]  # id 1 of graph 1 is another group than graph 0's
    has, idx, k = group_index(ids, batch, torch.tensor([True] * 4 + [False] * 3))
    assert k == 2 and has.sum() == 3


def _cloud(n=200, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 3, generator=g) * torch.tensor([0.1, 0.1, 1.0])


def test_normalise_removes_place_and_size_and_scales_time():
    head = PointNetObjectHead(5).eval()
    pts = _cloud()[None]
    mask = torch.ones(1, 200, dtype=torch.bool)
    moved = pts * torch.tensor([2.0, 2.0, 0.5]) + torch.tensor([0.4, 0.3, 0.1])  # further right, nearer, shorter
    a, b = head.normalise(pts, mask), head.normalise(moved, mask)
    assert torch.allclose(a, b, atol=1e-5)
    assert torch.allclose(a[0, :, :2].pow(2).sum(1).mean(), torch.tensor(1.0), atol=1e-4)  # RMS radius 1
    assert a[0, :, 2].min() == pytest.approx(-0.5) and a[0, :, 2].max() == pytest.approx(0.5)
    # padding takes no part in the statistics and stays zero
    padded = torch.cat([pts, torch.full((1, 50, 3), 9.0)], 1)
    pm = torch.cat([mask, torch.zeros(1, 50, dtype=torch.bool)], 1)
    c = head.normalise(padded, pm)
    assert torch.allclose(c[:, :200], a, atol=1e-5) and c[:, 200:].abs().sum() == 0


def test_aspect_corrects_x():
    head = PointNetObjectHead(5, aspect=2.0).eval()
    pts = torch.tensor([[[0.0, 0.0, 0.0], [0.1, 0.0, 1.0], [0.0, 0.2, 0.5]]])  # 0.1 W = 0.2 H at W / H = 2
    out = head.normalise(pts, torch.ones(1, 3, dtype=torch.bool))[0]
    assert torch.allclose((out[1] - out[0])[:2].norm(), (out[2] - out[0])[:2].norm())


def test_gather_samples_in_training_and_reads_evenly_in_eval():
    head = PointNetObjectHead(5, points=16, max_points=40)
    pos = torch.rand(130, 3)
    ids = torch.cat([torch.ones(100), torch.full((30,), 2)]).long()
    has, idx, k = group_index(ids, torch.zeros(130, dtype=torch.long))
    pts, mask = head.train().gather(pos, has, idx, k)
    assert pts.shape == (2, 16, 3) and bool(mask.all())
    pts, mask = head.eval().gather(pos, has, idx, k)
    assert pts.shape == (2, 40, 3) and mask.sum(1).tolist() == [40, 30]


def test_fuse_gives_each_group_one_class_and_keeps_the_rest():
    torch.manual_seed(0)
    head = PointNetObjectHead(6).eval()
    n = 90
    pos, logits = torch.rand(n, 3), torch.randn(n, 6)
    ids = torch.cat([torch.zeros(30), torch.ones(30), torch.full((30,), 2)]).long()
    batch = torch.zeros(n, dtype=torch.long)
    out = head.fuse(logits, pos, ids, batch)
    logp = torch.log_softmax(logits, 1)
    assert torch.allclose(out[:30], logp[:30])  # in no group: the per-event head's
    assert torch.allclose(out[30:, 0], logp[30:, 0])  # background: the per-event head's
    assert torch.allclose(out.logsumexp(1), torch.zeros(n), atol=1e-5)  # still probabilities
    for grp in (slice(30, 60), slice(60, 90)):
        assert out[grp, 1:].argmax(1).unique().numel() == 1  # one object class per group
    # a lone event of no group: the fusion changes nothing
    assert torch.equal(head.fuse(logits, pos, torch.zeros(n, dtype=torch.long), batch), logits)


def _windows(seed=0, n_obj=6):
    """Windows of disks (class 1) and bars (class 2) on a background, with instance ids."""
    g = torch.Generator().manual_seed(seed)
    graphs = []
    for w in range(2):
        pos, y, inst = [torch.rand(100, 3, generator=g)], [torch.zeros(100, dtype=torch.long)], [torch.zeros(100, dtype=torch.long)]
        for i in range(n_obj):
            c = 1 + (i + w + seed) % 2
            m = 80
            u = torch.rand(m, generator=g)
            if c == 1:  # a ring
                a = u * 2 * math.pi
                xy = torch.stack([a.cos(), a.sin()], 1) * 0.03
            else:  # a bar
                xy = torch.stack([(u - 0.5) * 0.12, torch.rand(m, generator=g) * 0.01], 1)
            centre = torch.rand(2, generator=g) * 0.8 + 0.1
            pos.append(torch.cat([xy + centre, torch.rand(m, 1, generator=g)], 1))
            y.append(torch.full((m,), c))
            inst.append(torch.full((m,), i + 1))
        graphs.append(Data(pos=torch.cat(pos).float(), y=torch.cat(y), instance=torch.cat(inst)))
    return Batch.from_data_list(graphs)


def test_object_head_learns_rings_from_bars():
    torch.manual_seed(0)
    head = PointNetObjectHead(3, width=16, pooled=16, hidden=16, points=32)
    opt = torch.optim.Adam(head.parameters(), lr=1e-2)
    head.train()
    for step in range(60):
        loss = object_head_loss(head, _windows(step))
        opt.zero_grad()
        loss.backward()
        opt.step()
    test = _windows(999)
    has, idx, k = group_index(test.instance, test.batch, test.y > 0)
    head.eval()
    with torch.no_grad():
        pred = head.classify(test.pos, has, idx, k).argmax(1) + 1
    truth = torch.zeros(k, dtype=torch.long).index_put_((idx,), test.y[has])
    assert float((pred == truth).float().mean()) >= 0.9


def test_object_head_loss_skips_small_objects_and_is_zero_without_objects():
    head = PointNetObjectHead(3, min_events=81)  # every object of _windows has 80 events
    loss = object_head_loss(head, _windows())
    assert float(loss.detach()) == 0.0 and loss.requires_grad
    with pytest.raises(ValueError, match="instance"):
        object_head_loss(head, Data(pos=torch.rand(5, 3), y=torch.zeros(5, dtype=torch.long)))


def test_model_node_train_and_eval():
    model = build_variant("gmnn", **TINY, num_classes=3, object_head={"name": "pointnet", "width": 8})
    assert model.get_config()["object_head"] == {"name": "pointnet", "width": 8}
    batch = _windows()
    model.train()
    plain_logits = model(batch)
    assert plain_logits.shape == (batch.num_nodes, 3)
    rebuilt = type(model)(**model.get_config())
    rebuilt.load_state_dict(model.state_dict())  # after the training pass: its running norms too
    model.eval()
    with torch.no_grad():
        fused = model(batch)
        assert torch.allclose(fused.logsumexp(1), torch.zeros(batch.num_nodes), atol=1e-4)
        assert torch.allclose(rebuilt.eval()(batch), fused, atol=1e-5)
        labels, ids = model.segment(batch)
    assert labels.shape == ids.shape == (batch.num_nodes,)
    with pytest.raises(ConfigError, match="object_head.wdth"):
        build_variant("gmnn", **TINY, num_classes=3, object_head={"name": "pointnet", "wdth": 8})
    with pytest.raises(ConfigError, match="object_head"):
        build_variant("gmnn", **TINY, num_classes=3, object_head={"name": "pointnet", "weight": -1})


def test_loss_on_predicted_groups_takes_their_majority_and_skips_background_ones():
    from gmnn.training.object_losses import group_classes

    target = torch.tensor([2, 2, 1, 0, 0, 0, -1, -1, -1])
    ids = torch.tensor([1, 1, 1, 2, 2, 1, 3, 3, 3])
    has, idx, cls = group_classes(ids, target, torch.zeros(9, dtype=torch.long), target >= 0)
    assert cls.tolist() == [2, 0] and has.sum() == 6  # group 1: 2, 2, 1, 0 -> 2; group 2 background; 3 void
    torch.manual_seed(0)
    head = PointNetObjectHead(3, min_events=20).train()
    batch = _windows()
    no_instances = Batch.from_data_list([Data(pos=g.pos, y=g.y, instance=torch.zeros_like(g.y)) for g in batch.to_data_list()])
    assert float(object_head_loss(head, no_instances).detach()) == 0.0
    background = torch.where(batch.y == 0, torch.ones_like(batch.y), torch.zeros_like(batch.y))
    assert float(object_head_loss(head, no_instances, background).detach()) == 0.0  # a group of background: none
    assert float(object_head_loss(head, no_instances, batch.instance).detach()) > 0  # the true objects, predicted


def test_one_object_in_a_training_batch():
    head = PointNetObjectHead(3).train()
    one = Data(pos=torch.rand(50, 3), y=torch.ones(50, dtype=torch.long), instance=torch.ones(50, dtype=torch.long))
    loss = object_head_loss(head, Batch.from_data_list([one]))
    loss.backward()
    assert torch.isfinite(loss) and float(loss.detach()) > 0
