"""A CCM block's edge stage in one kernel (gmnn.ops.ccm_edges) against the operators it replaces."""

import pytest
import torch

from gmnn import ops
from gmnn.models import GMNN, CCMMixer
from gmnn.models.neighbourhood import Neighbourhood
from gmnn.ops import score_fold
from torch_geometric.data import Batch, Data

TINY = dict(widths=[8, 16, 16, 32, 32], head_hidden=8)


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()   # shared cores: one intra-op thread unless a test asks for two
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def batch_of(*sizes: int, seed: int = 0, dtype=torch.float32) -> Batch:
    return Batch.from_data_list([Data(pos=torch.rand(n, 3, generator=torch.Generator().manual_seed(seed + i),
                                                     dtype=torch.float64).to(dtype)) for i, n in enumerate(sizes)])


def _run(mixer, x, nbrs, impl, weight_seed=0):
    mixer.block_impl = impl
    mixer.zero_grad()
    x = x.detach().clone().requires_grad_()
    y = mixer(x, nbrs)
    weight = torch.cos(torch.arange(y.numel(), dtype=y.dtype) + weight_seed).view_as(y)
    (y * weight).sum().backward()
    return y.detach(), x.grad, {n: p.grad.clone() for n, p in mixer.named_parameters() if p.grad is not None}


def _assert_same(got, ref, tol):
    torch.testing.assert_close(got[0], ref[0], rtol=tol, atol=tol)
    torch.testing.assert_close(got[1], ref[1], rtol=tol, atol=tol)
    assert got[2].keys() == ref[2].keys()
    assert {"intra.score.pair.out.weight", "intra.score.g1.weight", "inter.score_term.weight",
            "inter.pos.0.weight"} <= got[2].keys()
    for name in ref[2]:
        torch.testing.assert_close(got[2][name], ref[2][name], rtol=tol, atol=tol, msg=name)


@pytest.mark.parametrize("value_pos", [False, True])
@pytest.mark.parametrize("inter_k", [None, 8])
@pytest.mark.parametrize("C,sizes", [(16, (120,)), (32, (70, 9, 40)), (64, (5, 30))])
def test_mixer_kernel_equals_the_operators_in_float64(C, sizes, inter_k, value_pos):
    """Outputs and every gradient (input, score, levels, inter-set, position) to 1e-9, padded
    batches (a 5- and a 9-node graph under k = 16) included, training mode."""
    torch.manual_seed(0)
    b = batch_of(*sizes, seed=7, dtype=torch.float64)
    nbrs = Neighbourhood.query(b.pos, b.batch, 16)
    assert nbrs.padded == (min(sizes) < 16)
    mixer = CCMMixer(C, [4, 8, 16], learnable_weights=True, inter_k=inter_k, value_pos=value_pos).double()
    x = torch.randn(sum(sizes), C, dtype=torch.float64)
    ref = _run(mixer, x, nbrs, "ops")
    got = _run(mixer, x, nbrs, "kernel")
    _assert_same(got, ref, 1e-9)
    assert ("intra.value_pos.weight" in got[2]) == value_pos and "intra.levels.weight" in got[2]
    mixer.eval()
    with torch.inference_mode():
        mixer.block_impl = "ops"
        want = mixer(x, nbrs)
        mixer.block_impl = "kernel"
        torch.testing.assert_close(mixer(x, nbrs), want, rtol=1e-9, atol=1e-9)


def test_mixer_kernel_float32_close_to_the_operators():
    torch.manual_seed(0)
    b = batch_of(70, 9, 40, seed=3)
    nbrs = Neighbourhood.query(b.pos, b.batch, 16)
    mixer = CCMMixer(32, [4, 8, 16], value_pos=True)
    x = torch.randn(119, 32)
    _assert_same(_run(mixer, x, nbrs, "kernel"), _run(mixer, x, nbrs, "ops"), 2e-4)


def test_mixer_kernel_without_padding_mask(monkeypatch):
    torch.manual_seed(0)
    b = batch_of(5, 30, seed=4, dtype=torch.float64)
    nbrs = Neighbourhood.query(b.pos, b.batch, 16)
    mixer = CCMMixer(16, [8, 16], mask_padding=False).double()
    x = torch.randn(35, 16, dtype=torch.float64)
    _assert_same(_run(mixer, x, nbrs, "kernel"), _run(mixer, x, nbrs, "ops"), 1e-9)


def test_kernel_gradcheck_on_a_small_padded_batch():
    torch.manual_seed(0)
    b = batch_of(3, 11, seed=8, dtype=torch.float64)
    nbrs = Neighbourhood.query(b.pos, b.batch, 4)
    assert nbrs.padded
    mixer = CCMMixer(8, [2, 4], share_planes=4, norm="none", learnable_weights=True, value_pos=True).double()
    mixer.block_impl = "kernel"
    x = torch.randn(14, 8, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: mixer(t, nbrs), (x,), eps=1e-6, atol=1e-7)


def test_kernel_threads_and_the_underflow_rows_leave_results_unchanged(monkeypatch):
    """Two threads (per-thread receiver states and gradient buffers, merged) and rows whose first
    level underflows (scores ~1000 apart: the level-by-level fold) give the one-thread numbers."""
    torch.manual_seed(0)
    b = batch_of(150, 150, seed=5, dtype=torch.float64)
    nbrs = Neighbourhood.query(b.pos, b.batch, 16)
    mixer = CCMMixer(16, [4, 16], value_pos=True).double()
    with torch.no_grad():
        mixer.intra.score.pair.out.weight.mul_(400.0)   # scores far apart: some rows underflow
    x = torch.randn(300, 16, dtype=torch.float64)
    ref = _run(mixer, x, nbrs, "ops")
    one = _run(mixer, x, nbrs, "kernel")
    monkeypatch.setattr(score_fold, "PARALLEL_PAIRS", 16)
    torch.set_num_threads(2)   # the fixture restores one thread
    assert len(score_fold._row_ranges(300, 16, 2)) == 2
    two = _run(mixer, x, nbrs, "kernel")
    _assert_same(one, ref, 1e-8)
    _assert_same(two, one, 1e-11)


def test_gmnn_forward_and_training_gradients_unchanged_by_the_kernel():
    torch.manual_seed(0)
    model = GMNN(num_classes=3, **TINY, mixer_args={"value_pos": True}).double()
    b = batch_of(60, 20, seed=9, dtype=torch.float64)
    out = {}
    for impl in ("ops", "kernel"):
        for m in model.modules():
            if isinstance(m, CCMMixer):
                m.block_impl = impl
        model.zero_grad()
        torch.manual_seed(1)
        y = model(b)
        y.logsumexp(1).sum().backward()
        out[impl] = (y.detach(), [p.grad.clone() for p in model.parameters() if p.grad is not None])
    torch.testing.assert_close(out["kernel"][0], out["ops"][0], rtol=1e-9, atol=1e-9)
    assert len(out["kernel"][1]) == len(out["ops"][1]) > 0
    for a, c in zip(out["kernel"][1], out["ops"][1]):
        torch.testing.assert_close(a, c, rtol=1e-9, atol=1e-9)


def test_bad_arguments_are_named():
    n, K, ns, H, d, C = 4, 3, 5, 2, 3, 4
    args = [torch.randn(ns, d), torch.randn(n, d), torch.randn(H, d), torch.randn(H), [1, 3], torch.ones(2),
            torch.randn(ns, C), torch.randn(ns, H, 2 * H), torch.randn(n * K, H), torch.randn(H), torch.randn(H),
            torch.randint(0, ns, (n, K))]
    assert ops.ccm_edges(*args)[0].shape == (n, C)
    bad = list(args)
    bad[8] = torch.randn(n * K - 1, H)
    with pytest.raises(ValueError, match="pos \\[n \\* kin, H\\]"):
        ops.ccm_edges(*bad)
    bad = list(args)
    bad[6] = bad[6].half()
    with pytest.raises(ValueError, match="CPU float32/float64"):
        ops.ccm_edges(*bad)
    mixer = CCMMixer(16, [4, 8])
    mixer.block_impl = "fast"
    with pytest.raises(ValueError, match="block_impl: expected one of"):
        mixer(torch.randn(20, 16), Neighbourhood.query(torch.rand(20, 3), torch.zeros(20, dtype=torch.long), 8))



def test_locality_order_is_a_permutation_by_graph_that_keeps_neighbours_close():
    g = torch.Generator().manual_seed(0)
    pos = torch.rand(400, 3, generator=g)
    batch = torch.arange(2).repeat_interleave(200)[torch.randperm(400, generator=g)]
    order = ops.locality_order(pos, batch)
    assert torch.equal(order.sort().values, torch.arange(400))
    assert (batch[order].diff() >= 0).all()                       # graph by graph
    step = (pos[order[1:]] - pos[order[:-1]]).norm(dim=1)
    assert step.median() < 0.5 * (pos[1:] - pos[:-1]).norm(dim=1).median()   # consecutive rows are near
    assert ops.locality_order(torch.zeros(0, 3)).numel() == 0


def test_kernel_row_order_leaves_results_unchanged():
    torch.manual_seed(0)
    b = batch_of(60, 25, seed=11, dtype=torch.float64)
    nbrs = Neighbourhood.query(b.pos, b.batch, 16)
    mixer = CCMMixer(16, [8, 16], value_pos=True).double()
    x = torch.randn(85, 16, dtype=torch.float64)
    ordered = _run(mixer, x, nbrs, "kernel")
    assert "locality_order" in nbrs.cache
    nbrs.cache["locality_order"] = torch.arange(85)
    _assert_same(_run(mixer, x, nbrs, "kernel"), ordered, 1e-12)
