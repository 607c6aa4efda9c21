"""The fused edge inter-set kernel (gmnn.ops.edge_mix) against the tensor path it replaces."""

import pytest
import torch

from gmnn.models import CCMMixer, GMNN
from gmnn.models.neighbourhood import Neighbourhood
from gmnn.ops import edge_mix, inverse_map

from models_testutil import TINY, batch_of


@pytest.fixture(autouse=True)
def _operators_path(monkeypatch):
    # these tests compare the operator paths of the edges inter-set (edge_impl): keep the
    # one-pass block kernel (CCMMixer.block_impl, tests/ops/test_ccm_edges.py) out of them
    monkeypatch.setattr(CCMMixer, "block_impl", "ops")


def _loop_reference(W, P, pos, bs, bv, idx, num_source):
    """r [Ns, H] with plain per-pair tensors: scores, values, the group softmax and sum."""
    H, E = W.shape
    j = idx.reshape(-1)
    lin = torch.einsum("he,eho->eo", W, P.index_select(0, j.clamp_max(num_source - 1)))
    a = torch.relu(pos + lin[:, :H] + bs)
    b = torch.relu(lin[:, H:] + bv)
    r = torch.zeros(num_source, H, dtype=W.dtype)
    for g in range(num_source):
        sel = j == g
        if sel.any():
            r[g] = (torch.softmax(a[sel], 0) * b[sel]).sum(0)
    return r


def _inputs(n, k, ns, H, seed, dtype=torch.float64, sink=False):
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(0, ns - ns // 4, (n, k), generator=g)   # the last quarter: empty groups
    if sink:  # some pairs go to a sink receiver (index ns), as padded slots do
        idx[torch.rand(n, k, generator=g) < 0.2] = ns
    W = torch.rand(H, n * k, generator=g, dtype=dtype)
    P = torch.randn(ns, H, 2 * H, generator=g, dtype=dtype)
    pos = torch.randn(n * k, H, generator=g, dtype=dtype)
    bs = torch.randn(H, generator=g, dtype=dtype) * 0.3
    bv = torch.randn(H, generator=g, dtype=dtype) * 0.3
    inv = inverse_map(idx, ns + 1 if sink else ns)
    return W, P, pos, bs, bv, idx, inv


@pytest.mark.parametrize("sink", [False, True])
def test_kernel_equals_the_per_pair_reference(sink):
    W, P, pos, bs, bv, idx, inv = _inputs(40, 6, 30, 3, seed=1, sink=sink)   # some receivers get no pair
    assert (inv.counts[:30] == 0).any()
    got = edge_mix.edge_softmax_sum(W, P, pos, bs, bv, inv.target, inv.k)
    torch.testing.assert_close(got, _loop_reference(W, P, pos, bs, bv, idx, 30), rtol=1e-12, atol=1e-12)
    assert (got[inv.counts[:30] == 0] == 0).all()


@pytest.mark.parametrize("sink", [False, True])
def test_kernel_gradients(sink):
    W, P, pos, bs, bv, idx, inv = _inputs(12, 4, 10, 2, seed=2, sink=sink)
    args = [t.requires_grad_() for t in (W, P, pos, bs, bv)]
    assert torch.autograd.gradcheck(lambda *a: edge_mix.edge_softmax_sum(*a, inv.target, inv.k), args,
                                    eps=1e-6, atol=1e-8)


def test_kernel_threads_split_receivers_without_changing_results(monkeypatch):
    W, P, pos, bs, bv, idx, inv = _inputs(300, 8, 200, 4, seed=3)
    args = [t.clone().requires_grad_() for t in (W, P, pos, bs, bv)]
    out1 = edge_mix.edge_softmax_sum(*args, inv.target, inv.k)
    g1 = torch.autograd.grad((out1 * out1).sum(), args)
    monkeypatch.setattr(edge_mix, "PARALLEL_PAIRS", 16)
    torch.set_num_threads(2)    # the conftest fixture restores one thread
    assert len(edge_mix._ranges(300 * 8, 8, 2)) == 2
    out2 = edge_mix.edge_softmax_sum(*args, inv.target, inv.k)
    g2 = torch.autograd.grad((out2 * out2).sum(), args)
    torch.testing.assert_close(out2, out1, rtol=1e-14, atol=1e-14)   # the threads' merge: rounding only
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("heads", edge_mix.SPECIALISED_HEADS)
def test_kernels_compiled_for_a_head_count_equal_the_generic_ones(heads, monkeypatch):
    W, P, pos, bs, bv, idx, inv = _inputs(60, 8, 40, heads, seed=5, sink=True)
    runs = []
    for specialised in (True, False):
        if not specialised:
            monkeypatch.setattr(edge_mix, "SPECIALISED_HEADS", ())
        assert (edge_mix._kernels(heads) is edge_mix._KERNELS[heads if specialised else 0])
        args = [t.clone().requires_grad_() for t in (W, P, pos, bs, bv)]
        out = edge_mix.edge_softmax_sum(*args, inv.target, inv.k)
        runs.append((out, *torch.autograd.grad((out * out).sum(), args)))
    for a, b in zip(*runs):
        torch.testing.assert_close(a, b, rtol=1e-13, atol=1e-13)
    torch.testing.assert_close(runs[0][0], _loop_reference(W, P, pos, bs, bv, idx, 40), rtol=1e-12, atol=1e-12)


def test_kernel_rejects_bad_shapes_and_devices():
    W, P, pos, bs, bv, idx, inv = _inputs(5, 3, 4, 2, seed=4)
    with pytest.raises(ValueError, match="recv \\[E\\]"):
        edge_mix.edge_softmax_sum(W, P, pos, bs, bv, inv.target[:-1], inv.k)
    with pytest.raises(ValueError, match="P \\[Ns, H, 2H\\]"):
        edge_mix.edge_softmax_sum(W, P[:, :, :2], pos, bs, bv, inv.target, inv.k)
    with pytest.raises(ValueError, match="CPU float32/float64"):
        edge_mix.edge_softmax_sum(W.half(), P, pos, bs, bv, inv.target, inv.k)


def _run(mixer, x, nbrs, impl):
    mixer.edge_impl = impl
    mixer.zero_grad()
    x = x.detach().clone().requires_grad_()
    y = mixer(x, nbrs)
    weight = torch.cos(torch.arange(y.numel(), dtype=y.dtype)).view_as(y)
    (y * weight).sum().backward()
    return y.detach(), x.grad, {n: p.grad.clone() for n, p in mixer.named_parameters() if p.grad is not None}


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-9), (torch.float32, 1e-5)])
@pytest.mark.parametrize("C,sizes", [(16, (120,)), (32, (70, 9, 40)), (64, (5, 30))])   # H*H below, at, above C
def test_ccm_mixer_kernel_equals_the_tensor_path(dtype, tol, C, sizes):
    torch.manual_seed(0)
    b = batch_of(*sizes, seed=7, dtype=dtype)
    nbrs = Neighbourhood.query(b.pos, b.batch, 16)
    assert nbrs.padded == (min(sizes) < 16)
    mixer = CCMMixer(C, [4, 8, 16], learnable_weights=True).to(dtype)
    x = torch.randn(sum(sizes), C, dtype=dtype)
    ref = _run(mixer, x, nbrs, "torch")
    got = _run(mixer, x, nbrs, "kernel")
    torch.testing.assert_close(got[0], ref[0], rtol=tol, atol=tol)
    torch.testing.assert_close(got[1], ref[1], rtol=tol, atol=tol)
    assert got[2].keys() == ref[2].keys() and "inter.score_term.weight" in got[2]
    for name in ref[2]:
        torch.testing.assert_close(got[2][name], ref[2][name], rtol=tol, atol=tol * 10, msg=name)
    mixer.eval()
    with torch.inference_mode():
        mixer.edge_impl = "torch"
        want = mixer(x, nbrs)
        mixer.edge_impl = "kernel"
        torch.testing.assert_close(mixer(x, nbrs), want, rtol=tol, atol=tol)


def test_ccm_mixer_kernel_gradcheck_on_a_small_padded_batch():
    torch.manual_seed(0)
    b = batch_of(3, 11, seed=8, dtype=torch.float64)
    nbrs = Neighbourhood.query(b.pos, b.batch, 4)
    assert nbrs.padded
    mixer = CCMMixer(8, [2, 4], share_planes=4, norm="none").double()
    mixer.edge_impl = "kernel"
    x = torch.randn(14, 8, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: mixer(t, nbrs), (x,), eps=1e-6, atol=1e-7)


def test_gmnn_forward_and_training_gradients_unchanged_by_the_kernel():
    torch.manual_seed(0)
    model = GMNN(num_classes=3, **TINY).double()
    b = batch_of(60, 20, seed=9, dtype=torch.float64)
    out = {}
    for impl in ("torch", "kernel"):
        for m in model.modules():
            if isinstance(m, CCMMixer):
                m.edge_impl = impl
        model.zero_grad()
        torch.manual_seed(1)
        y = model(b)
        y.logsumexp(1).sum().backward()
        out[impl] = (y.detach(), [p.grad.clone() for p in model.parameters() if p.grad is not None])
    torch.testing.assert_close(out["kernel"][0], out["torch"][0], rtol=1e-9, atol=1e-9)
    assert len(out["kernel"][1]) == len(out["torch"][1]) > 0
    for a, c in zip(out["kernel"][1], out["torch"][1]):
        torch.testing.assert_close(a, c, rtol=1e-8, atol=1e-9)
