"""benchmarks/class_vote.py: the vote gives every object event of a group its group's class."""

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import class_vote  # noqa: E402


def test_vote_takes_each_groups_summed_object_class_and_keeps_background():
    # 6 events, 3 classes; graph 0: group 1 = events 0-2, graph 1: group 1 = events 3-4 (same id, other graph)
    prob = torch.tensor([[0.1, 0.6, 0.3], [0.1, 0.2, 0.7], [0.0, 0.1, 0.9],
                         [0.2, 0.7, 0.1], [0.5, 0.3, 0.2], [0.9, 0.05, 0.05]])
    pred = prob.argmax(1)  # [1, 2, 2, 1, 0, 0]
    groups = torch.tensor([1, 1, 1, 1, 1, 0])
    batch = torch.tensor([0, 0, 0, 1, 1, 1])
    out = class_vote.vote(prob, pred, groups, batch)
    assert out.tolist() == [2, 2, 2, 1, 0, 0]  # event 0 joins its group's class 2; background stays
    assert pred.tolist() == [1, 2, 2, 1, 0, 0]  # the input is not changed
