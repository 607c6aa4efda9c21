"""CCM: the fused implementation against the per-level reference, and its special cases."""

import pytest
import torch

from gmnn.models import CCMMixer, CCMReferenceMixer
from gmnn.models.mixers import InverseMixing
from gmnn.models.neighbourhood import Neighbourhood
from gmnn.models.registries import MIXERS
from gmnn.ops import csr_weighted_sum, weighted_gather

from models_testutil import batch_of


def _setup(sizes, k, C=16, seed=0, dtype=torch.float64):
    b = batch_of(*sizes, seed=seed, dtype=dtype)
    x = torch.randn(b.pos.shape[0], C, generator=torch.Generator().manual_seed(seed + 7), dtype=dtype)
    return x, Neighbourhood.query(b.pos, b.batch, k)


def _pair(levels, weights=None, C=16, **kw):
    torch.manual_seed(0)
    fused = CCMMixer(C, levels, weights, **kw).double()
    ref = CCMReferenceMixer(C, levels, weights, **kw).double()
    ref.load_state_dict(fused.state_dict())
    return fused, ref


@pytest.mark.parametrize("levels", [[16, 32, 48, 64], [3, 3, 9, 12], [8, 16, 24, 32], [40, 80, 160, 240]])
@pytest.mark.parametrize("grad", [True, False])
@pytest.mark.parametrize("inter", ["edges", "summary"])
def test_fused_equals_reference(levels, grad, inter):
    fused, ref = _pair(levels, inter=inter)
    x, nbrs = _setup([260, 190], max(levels))
    with torch.set_grad_enabled(grad):
        a, b = fused(x, nbrs), ref(x, nbrs)
    assert a.shape == x.shape
    torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize("inter", [dict(inter="edges"), dict(inter="summary", inter_k=32)])
def test_fused_equals_reference_with_learnable_weights_and_grads(inter):
    fused, ref = _pair([16, 32], [0.3, 0.7], learnable_weights=True, **inter)
    x, nbrs = _setup([150], 32)
    x1, x2 = x.clone().requires_grad_(), x.clone().requires_grad_()
    fused(x1, nbrs).sin().sum().backward()
    ref(x2, nbrs).sin().sum().backward()
    torch.testing.assert_close(x1.grad, x2.grad, rtol=1e-9, atol=1e-11)
    for (n, p), (_, q) in zip(fused.named_parameters(), ref.named_parameters()):
        assert p.grad is not None, n
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-9, atol=1e-11, msg=n)


def test_one_level_reduces_to_the_single_level_mixer():
    torch.manual_seed(0)
    ccm = CCMMixer(16, [16], [1.0]).double()
    single = CCMMixer(16, [16], impl="single").double()
    single.load_state_dict(ccm.state_dict())
    x, nbrs = _setup([300], 16)
    torch.testing.assert_close(ccm(x, nbrs), single(x, nbrs), rtol=1e-10, atol=1e-12)
    # a level weight w scales the intra-set part by w
    half = CCMMixer(16, [16], [0.5], inter=False).double()
    full = CCMMixer(16, [16], [1.0], inter=False).double()
    full.load_state_dict(half.state_dict())
    torch.testing.assert_close(2 * half(x, nbrs), full(x, nbrs))


def test_small_graph_uses_each_node_once():
    # 5 nodes, levels (16, 32): both softmaxes run over the 5 real nodes (padded slots masked),
    # so it equals one level k = 5 carrying both weights (eval mode: in training the
    # per-edge BatchNorm of the inter-set's position embedding also sees the padded edges)
    torch.manual_seed(0)
    two = CCMMixer(8, [16, 32], [0.25, 0.75]).double().eval()
    one = CCMMixer(8, [5], [1.0]).double().eval()
    one.load_state_dict(two.state_dict())
    x, nb32 = _setup([5], 32, C=8)
    nb5 = Neighbourhood.query(nb32.pos, nb32.batch, 5)
    assert nb32.padded and not nb5.padded
    torch.testing.assert_close(two(x, nb32), one(x, nb5), rtol=1e-10, atol=1e-12)


def test_csr_and_gather_aggregations_agree():
    g = torch.Generator().manual_seed(3)
    for heads, C in [(2, 16), (32, 64)]:  # per-head products and the block product
        values = torch.randn(50, C, generator=g, dtype=torch.float64)
        idx = torch.randint(0, 50, (40, 12), generator=g)
        w = torch.rand(heads, 40, 12, generator=g, dtype=torch.float64)
        ref = torch.einsum("hnk,nkhc->nhc", w, values[idx].view(40, 12, heads, -1)).reshape(40, C)
        torch.testing.assert_close(weighted_gather(values, idx, w), ref)
        torch.testing.assert_close(csr_weighted_sum(values, idx, w), ref)


def test_inverse_mixing_csr_and_scatter_agree():
    torch.manual_seed(0)
    mix = InverseMixing(16, 2).double()
    x, nbrs = _setup([120, 3], 16)          # the 3-node graph has padded slots
    msg = torch.randn_like(x)
    with torch.no_grad():
        a = mix(x, msg, nbrs, 16, how="csr")
        b = mix(x, msg, nbrs, 16, how="scatter")
    torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_inverse_mixing_kernel_equals_scatter_with_gradients():
    """With gradients the CPU path (weighted_scatter, no [Nq, k, C] rows) gives the tensor
    form's output and gradients (messages, owners, every parameter), padded slots included."""
    torch.manual_seed(0)
    mix = InverseMixing(16, 2).double()
    x0, nbrs = _setup([120, 3], 16)
    msg0 = torch.randn_like(x0)
    res = {}
    for how in ("kernel", "scatter"):
        mix.zero_grad()
        x, msg = x0.clone().requires_grad_(True), msg0.clone().requires_grad_(True)
        out = mix(x, msg, nbrs, 16, how=how)
        (out * torch.arange(out.numel(), dtype=out.dtype).view_as(out).sin()).sum().backward()
        res[how] = [out.detach(), x.grad, msg.grad] + [p.grad.clone() for p in mix.parameters()]
    assert len(res["kernel"]) == len(res["scatter"]) > 3
    for a, b in zip(res["kernel"], res["scatter"]):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="how: expected one of"):
        mix(x0, msg0, nbrs, 16, how="dense")


def test_gmnn_training_gradients_unchanged_by_the_scatter_kernel(monkeypatch):
    """A whole TINY GMNN step (transitions up and the summary inter-set through InverseMixing):
    the kernel and the tensor form agree to float64 rounding."""
    from gmnn import ops
    from gmnn.models import GMNN

    from models_testutil import TINY

    calls, real = [], ops.weighted_scatter
    monkeypatch.setattr(ops, "weighted_scatter", lambda *a: calls.append(1) or real(*a))
    grads = {}
    for how, impl in (("kernel", "auto"), ("scatter", "torch")):
        monkeypatch.setattr(InverseMixing, "scatter_impl", impl)
        torch.manual_seed(0)
        model = GMNN(num_classes=3, **TINY).double()
        b = batch_of(60, 20, seed=9, dtype=torch.float64)
        calls.clear()
        model(b).logsumexp(1).sum().backward()
        assert (len(calls) > 0) == (how == "kernel")    # the transitions up took the kernel, or not
        grads[how] = [p.grad.clone() for p in model.parameters() if p.grad is not None]
    assert len(grads["kernel"]) == len(grads["scatter"]) > 0
    for a, c in zip(grads["kernel"], grads["scatter"]):
        torch.testing.assert_close(a, c, rtol=1e-9, atol=1e-10)


def test_inter_set_reaches_nodes_through_the_sets_that_hold_them():
    # with inter-set mixing a node's output depends on a node that holds it in its set
    # even when that node is not among its own neighbours
    torch.manual_seed(0)
    mixer = CCMMixer(8, [2], inter="summary", inter_k=2).double()
    pos = torch.tensor([[0.0, 0, 0], [0.1, 0, 0], [0.35, 0, 0]], dtype=torch.float64)
    nbrs = Neighbourhood.query(pos, torch.zeros(3, dtype=torch.long), 2)
    assert nbrs.idx.tolist() == [[0, 1], [1, 0], [2, 1]]  # node 2's set holds 1; 1's does not hold 2
    x = torch.randn(3, 8, dtype=torch.float64, requires_grad=True)
    mixer(x, nbrs)[1].sum().backward()
    assert x.grad[2].abs().sum() > 0
    no_inter = CCMMixer(8, [2], inter=False).double()
    x.grad = None
    no_inter(x, nbrs)[1].sum().backward()
    assert x.grad[2].abs().sum() == 0


def test_registered_names_and_bad_arguments():
    assert {"ccm", "ccm_reference", "pointmixer"} <= set(MIXERS.names())
    with pytest.raises(ValueError, match="inter_k"):
        CCMMixer(16, [16, 32], inter="summary", inter_k=48)
    with pytest.raises(ValueError, match="inter_k: 48 exceeds the largest level 32"):
        CCMMixer(16, [16, 32], inter_k=48)   # inter: edges
    with pytest.raises(KeyError, match="unknown inter_set 'nope'"):
        CCMMixer(16, [16], inter="nope")
    with pytest.raises(ValueError, match="share_planes"):
        CCMMixer(12, [16])
    with pytest.raises(ValueError, match="single-level"):
        CCMMixer(16, [16, 32], impl="single")


def test_inverse_mixing_csr_survives_underflowing_groups():
    x, nbrs = _setup([60], 4)
    k, h = 4, 2
    inv = nbrs.inverse(k)
    t = torch.randn(h, 60 * k, dtype=torch.float32)
    owners_of_0 = (nbrs.idx == 0).reshape(-1)
    t[:, owners_of_0] -= 300.0       # node 0's whole group lies far below every other score
    msg = torch.randn(60, 8)
    got = InverseMixing._csr(t, msg, nbrs, inv, k)[:60]
    a = inv.softmax(t.t().reshape(60, k, h).contiguous())
    ref = inv.scatter_sum(a.unsqueeze(-1) * msg.view(60, 1, h, -1))[:60]
    assert torch.isfinite(got).all()
    torch.testing.assert_close(got, ref, rtol=1e-4, atol=1e-5)


def _naive_position_values(mixer, x_src, x_dst, nbrs):
    """sum_j W_ij (g3(x_j) + D_v (pos_scale (e_i - e_j))) edge by edge: the oracle of value_pos."""
    intra = mixer.intra if isinstance(mixer, CCMMixer) else mixer
    w = intra.weights(x_src, x_dst, nbrs)                                       # [H, Nq, k]
    H, n, k = w.shape
    idx = nbrs.level(k)
    rel = nbrs.pos.unsqueeze(1) - nbrs.source_pos[idx]                          # [Nq, k, 3]
    vals = intra.value(x_src)[idx] + intra.value_pos(rel * intra.pos_scale)     # [Nq, k, C]
    return (w.permute(1, 2, 0).repeat_interleave(x_src.shape[1] // H, dim=2) * vals).sum(1)


@pytest.mark.parametrize("grad", [True, False])
def test_value_pos_intra_set_equals_the_per_edge_sum(grad):
    from gmnn.models.mixers import IntraSet

    torch.manual_seed(0)
    x, nbrs = _setup([220, 140], 48)
    intra = IntraSet(16, [16, 32, 48], value_pos=True).double()
    with torch.set_grad_enabled(grad):
        torch.testing.assert_close(intra(x, x, nbrs), _naive_position_values(intra, x, x, nbrs),
                                   rtol=1e-9, atol=1e-11)
    # a transition down: queries are a subset of the sources, so e_i - e_j crosses two node sets
    keep = torch.arange(0, x.shape[0], 4)
    down = nbrs.rows(keep, 48)
    torch.testing.assert_close(intra(x, x[keep], down), _naive_position_values(intra, x, x[keep], down),
                               rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize("inter", ["edges", "summary", "none"])
def test_value_pos_fused_equals_reference_with_grads(inter):
    fused, ref = _pair([16, 32, 48, 64], inter=inter, value_pos=True)
    assert fused.intra.value_pos is not None
    x, nbrs = _setup([260, 190], 64)
    x1, x2 = x.clone().requires_grad_(), x.clone().requires_grad_()
    a, b = fused(x1, nbrs), ref(x2, nbrs)
    torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-11)
    a.sin().sum().backward()
    b.sin().sum().backward()
    torch.testing.assert_close(x1.grad, x2.grad, rtol=1e-9, atol=1e-11)
    torch.testing.assert_close(fused.intra.value_pos.weight.grad, ref.intra.value_pos.weight.grad,
                               rtol=1e-9, atol=1e-11)
    # the position term is what value_pos adds: without it the same weights give another output
    plain = CCMMixer(16, [16, 32, 48, 64], inter=inter).double()
    plain.load_state_dict({n: t for n, t in fused.state_dict().items() if "value_pos" not in n})
    assert (plain(x, nbrs) - a.detach()).abs().max() > 1e-3


def test_value_pos_off_by_default_and_checked():
    assert CCMMixer(16, [16, 32, 48, 64]).intra.value_pos is None
    with pytest.raises(ValueError, match="value_pos"):
        CCMMixer(16, [16, 32, 48, 64], value_pos="yes")
