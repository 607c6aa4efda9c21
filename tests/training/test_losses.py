"""Losses with an ignore label, class weights, focal loss; optimiser/schedule configs."""

import math

import pytest
import torch
import torch.nn.functional as F

from gmnn.training.losses import SegmentationLoss, build_loss, focal_loss
from gmnn.training.optim import WarmupCosine, build_optimizer, build_scheduler, check_optimizer_config


def test_cross_entropy_ignores_minus_one_by_hand():
    logits = torch.tensor([[2.0, 0.0], [0.0, 1.0], [5.0, -5.0]])
    target = torch.tensor([0, 1, -1])
    loss = build_loss({"name": "cross_entropy"}, 2)(logits, target)
    # mean of -log softmax over the two labelled rows only
    l0 = -math.log(math.exp(2) / (math.exp(2) + 1))
    l1 = -math.log(math.e / (math.e + 1))
    assert loss.item() == pytest.approx((l0 + l1) / 2, rel=1e-6)


def test_all_ignored_gives_zero_with_gradient():
    logits = torch.randn(4, 3, requires_grad=True)
    for name in ("cross_entropy", "focal"):
        loss = build_loss({"name": name}, 3)(logits, torch.full((4,), -1))
        assert loss.item() == 0.0
        loss.backward()  # still part of the graph
        assert logits.grad is not None and torch.all(logits.grad == 0)


def test_focal_gamma_zero_is_cross_entropy_and_gamma_down_weights_easy():
    torch.manual_seed(0)
    logits, target = torch.randn(50, 4), torch.randint(-1, 4, (50,))
    ce = F.cross_entropy(logits, target, ignore_index=-1)
    assert focal_loss(logits, target, gamma=0.0).item() == pytest.approx(ce.item(), rel=1e-5)
    assert focal_loss(logits, target, gamma=2.0).item() < ce.item()


def test_class_weights():
    logits = torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    target = torch.tensor([0, 1])
    w = [1.0, 3.0]
    loss = build_loss({"class_weights": w}, 2)(logits, target)
    assert loss.item() == pytest.approx(F.cross_entropy(logits, target, weight=torch.tensor(w)).item())
    auto = SegmentationLoss(2, class_weights="inverse_frequency")
    auto.train()
    auto(torch.zeros(4, 2), torch.tensor([0, 0, 0, 1]))  # frequencies 3/4, 1/4
    assert auto.weight[1] / auto.weight[0] == pytest.approx(math.sqrt(3))
    assert bool(auto.weights_frozen)


def test_inverse_frequency_weights_from_the_training_split():
    class Data:  # a data module's class histogram: 6, 2, 0 (absent) and 1 events
        def class_histogram(self, split):
            assert split == "train"
            return torch.tensor([6, 2, 0, 1])

    auto = SegmentationLoss(4, class_weights="inverse_frequency")
    assert auto.weights_from_data(Data()) and bool(auto.weights_frozen)
    w = auto.weight
    assert w[1] / w[0] == pytest.approx(math.sqrt(3)) and w[3] / w[0] == pytest.approx(math.sqrt(6))
    assert w[2] == pytest.approx(float(w.max())) and float(w[[0, 1, 3]].mean()) == pytest.approx(1.0)
    # the same as a batch holding those labels would give
    batch = SegmentationLoss(4, class_weights="inverse_frequency")
    batch.train()
    batch(torch.zeros(9, 4), torch.tensor([0] * 6 + [1] * 2 + [3]))
    assert torch.allclose(batch.weight, w)
    # frozen (a resumed run, or already estimated) or not estimated at all: left alone
    auto.weight.fill_(5.0)
    assert not auto.weights_from_data(Data()) and float(auto.weight[0]) == 5.0
    fixed = SegmentationLoss(4, class_weights=[1.0, 2.0, 3.0, 4.0])
    assert not fixed.weights_from_data(Data()) and fixed.weight.tolist() == [1.0, 2.0, 3.0, 4.0]
    fresh = SegmentationLoss(4, class_weights="inverse_frequency")
    assert not fresh.weights_from_data(object()) and not bool(fresh.weights_frozen)  # no histogram: first batch
    for bad in ([1, 2, 3, 4, 5], [1, -1], [0, 0]):
        with pytest.raises(ValueError, match="class counts"):
            fresh.set_weights_from_counts(bad)


@pytest.mark.parametrize(
    "cfg, match",
    [
        ({"name": "dice"}, "unknown loss"),
        ({"name": "cross_entropy", "class_weights": [1.0]}, "class_weights"),
        ({"name": "cross_entropy", "smoothing": 0.1}, "unknown option"),
        ({"name": "cross_entropy", "label_smoothing": 1.5}, "label_smoothing"),
    ],
)
def test_bad_loss_configs(cfg, match):
    with pytest.raises(ValueError, match=match):
        build_loss(cfg, 3)


def test_optimizer_configs():
    p = [torch.nn.Parameter(torch.zeros(2))]
    opt = build_optimizer(p, {"name": "sgd", "lr": 0.001, "momentum": 0.9, "weight_decay": 1e-4, "betas": None})
    assert isinstance(opt, torch.optim.SGD) and opt.defaults["momentum"] == 0.9
    with pytest.raises(ValueError, match="unknown optimizer 'lion'"):
        check_optimizer_config({"name": "lion", "lr": 1e-3})
    with pytest.raises(ValueError, match=r"\['betas'\] not accepted by 'sgd'"):
        check_optimizer_config({"name": "sgd", "lr": 1e-3, "betas": [0.9, 0.99]})
    with pytest.raises(ValueError, match="lr"):
        check_optimizer_config({"name": "adamw"})


def test_warmup_cosine_schedule():
    f = WarmupCosine(total_steps=100, warmup_steps=10, min_lr_ratio=0.1)
    assert f(0) == pytest.approx(1 / 11) and f(9) == pytest.approx(10 / 11)
    assert f(10) == pytest.approx(1.0)
    assert f(55) == pytest.approx(0.1 + 0.9 * 0.5)
    assert f(100) == pytest.approx(0.1)
    opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
    s = build_scheduler(opt, {"name": "warmup_cosine", "warmup": 0.1}, total_steps=100, max_epochs=5)
    assert s["interval"] == "step"
    with pytest.raises(ValueError, match="unknown scheduler"):
        build_scheduler(opt, {"name": "poly"}, 10, 1)
    with pytest.raises(ValueError, match="finite number of steps"):
        build_scheduler(opt, {"name": "onecycle"}, float("inf"), None)
