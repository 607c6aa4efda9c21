"""Eval batches in groups of whole graphs, side by side on threads (gmnn.models.eval_groups)."""

import threading

import pytest
import torch
from torch_geometric.data import Batch, Data

from gmnn.models import GMNN, eval_groups

from models_testutil import TINY


def _batch(*counts):
    return torch.repeat_interleave(torch.arange(len(counts)), torch.tensor(counts))


@pytest.fixture
def two_threads():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(before)


def test_plan_cuts_a_batch_of_several_graphs_for_the_workers(monkeypatch):
    monkeypatch.setattr(eval_groups, "workers", lambda: 2)
    assert eval_groups.plan(_batch(2000, 2000, 2000, 2000)) == [(0, 4000), (4000, 8000)]
    assert eval_groups.plan(_batch(5000)) == [(0, 5000)]                        # one graph: one pass
    assert eval_groups.plan(_batch(600, 600)) == [(0, 1200)]                    # below MIN_GROUP_NODES each
    assert eval_groups.plan(_batch(10000, 10000, 10000)) == [(0, 10000), (10000, 20000), (20000, 30000)]
    assert eval_groups.plan(_batch(3000, 1000, 2000)) == [(0, 3000), (3000, 6000)]
    monkeypatch.setattr(eval_groups, "workers", lambda: 1)                      # one worker: cache-sized groups only
    assert eval_groups.plan(_batch(2000, 2000, 2000, 2000)) == [(0, 8000)]
    assert eval_groups.plan(_batch(7000, 7000)) == [(0, 7000), (7000, 14000)]   # above CHUNK_NODES


def test_workers_follow_torch_threads_and_the_switch(two_threads, monkeypatch):
    assert eval_groups.workers() == 2
    monkeypatch.setattr(eval_groups, "PARALLEL", False)
    assert eval_groups.workers() == 1


def test_run_groups_runs_side_by_side_on_one_thread_each_and_restores_the_count(two_threads):
    seen = []

    def fn(a, b):
        seen.append((threading.current_thread().name, torch.get_num_threads(), torch.is_inference_mode_enabled()))
        return torch.arange(a, b)

    with torch.inference_mode():
        out = eval_groups.run_groups(fn, [(0, 3), (3, 5), (5, 9)])
    assert torch.equal(torch.cat(out), torch.arange(9))                           # in the groups' order
    assert {name.startswith("gmnn-eval") for name, _, _ in seen} == {True}
    assert {threads for _, threads, _ in seen} == {1} and all(inf for _, _, inf in seen)
    assert torch.get_num_threads() == 2

    def fails(a, b):
        if a == 3:
            raise ValueError("group 3:5 is bad")
        return torch.arange(a, b)

    with pytest.raises(ValueError, match="group 3:5 is bad"):
        eval_groups.run_groups(fails, [(0, 3), (3, 5)])
    assert torch.get_num_threads() == 2


def _graphs(dtype):
    g = torch.Generator().manual_seed(3)
    return [Data(pos=torch.rand(n, 3, generator=g, dtype=dtype)) for n in (300, 180, 250, 120)]


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-9), (torch.float32, 1e-5)])
def test_gmnn_in_parallel_groups_equals_the_graphs_one_by_one(two_threads, monkeypatch, dtype, tol):
    monkeypatch.setattr(eval_groups, "MIN_GROUP_NODES", 100)   # small graphs, so that the test is fast
    torch.manual_seed(0)
    model = GMNN(num_classes=5, **TINY).to(dtype).eval()
    graphs = _graphs(dtype)
    data = Batch.from_data_list(graphs)
    assert len(eval_groups.plan(data.batch)) >= 2
    with torch.no_grad():
        grouped = model(data)
        alone = torch.cat([model(Batch.from_data_list([g])) for g in graphs])
    assert not grouped.requires_grad                                           # the caller's no_grad held
    torch.testing.assert_close(grouped, alone, rtol=tol, atol=tol)


def test_gradients_through_parallel_groups_match_one_pass(two_threads, monkeypatch):
    torch.manual_seed(0)
    model = GMNN(num_classes=5, **TINY).double().eval()
    data = Batch.from_data_list(_graphs(torch.float64))
    grads = []
    for min_nodes in (10 ** 9, 100):                                           # one pass, then two groups
        monkeypatch.setattr(eval_groups, "MIN_GROUP_NODES", min_nodes)
        model.zero_grad()
        model(data).square().sum().backward()
        grads.append([p.grad.clone() for p in model.parameters() if p.grad is not None])
    assert grads[0] and len(grads[0]) == len(grads[1])
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-12)
