"""``inter: edges`` with ``inter_k``: only the first inter_k slots' terms go through the inter-set."""

import pytest
import torch

from gmnn.models import CCMMixer
from gmnn.models.neighbourhood import Neighbourhood


@pytest.fixture(autouse=True)
def _operators_path(monkeypatch):
    # these tests compare the operator paths of the edges inter-set (edge_impl): keep the
    # one-pass block kernel (CCMMixer.block_impl, tests/ops/test_ccm_edges.py) out of them
    monkeypatch.setattr(CCMMixer, "block_impl", "ops")


def _graph(n=60, seed=0):
    g = torch.Generator().manual_seed(seed)
    pos = torch.rand(n, 3, generator=g, dtype=torch.float64)
    return pos, torch.zeros(n, dtype=torch.long)


def _by_hand(mixer, x, nbrs, ke):
    """u over every slot, plus PointMixer's inter-set over the first ke slots, per receiver in a loop."""
    intra, op = mixer.intra, mixer.inter
    k = intra.k_max
    w = intra.weights(x, x, nbrs)                                   # [H, n, k]
    values = intra.value(x)
    idx = nbrs.level(k)
    n, H, C = x.shape[0], w.shape[0], x.shape[1]
    terms = values[idx].view(n, k, H, C // H) * w.permute(1, 2, 0).unsqueeze(-1)
    terms = terms.reshape(n, k, C)
    u = terms.sum(1)
    t = terms[:, :ke]
    a = torch.relu(op.position_scores(-nbrs.rel[:, :ke]) + op.score_term(t))
    b = torch.relu(op.value(t))
    r = torch.zeros(n, H, dtype=x.dtype)
    j = idx[:, :ke]
    for g in range(n):
        sel = j == g
        if sel.any():
            r[g] = (torch.softmax(a[sel], 0) * b[sel]).sum(0)
    return u + op.spread(r)


@pytest.mark.parametrize("channels", [16, 64])   # H * H < C (factored / kernel) and >= C (the terms)
@pytest.mark.parametrize("edge_impl", ["torch", "kernel", "grouped"])
def test_prefix_inter_set_equals_the_loop(channels, edge_impl):
    torch.manual_seed(0)
    mixer = CCMMixer(channels, [4, 8, 12], inter="edges", inter_k=4).double().eval()
    mixer.edge_impl = edge_impl
    pos, batch = _graph()
    nbrs = Neighbourhood.query(pos, batch, 12)
    x = torch.randn(pos.shape[0], channels, dtype=torch.float64)
    torch.testing.assert_close(mixer(x, nbrs), _by_hand(mixer, x, nbrs, 4), rtol=1e-10, atol=1e-12)


def test_prefix_gradients_agree_between_kernel_and_tensor_paths():
    torch.manual_seed(1)
    mixer = CCMMixer(16, [4, 8], inter="edges", inter_k=4).double()
    pos, batch = _graph(40, 1)
    nbrs = Neighbourhood.query(pos, batch, 8)
    x = torch.randn(40, 16, dtype=torch.float64)
    grads = []
    for impl in ("torch", "kernel"):
        mixer.edge_impl = impl
        mixer.zero_grad()
        xx = x.clone().requires_grad_(True)
        (mixer(xx, nbrs) ** 2).sum().backward()
        grads.append([xx.grad] + [p.grad.clone() for p in mixer.parameters() if p.grad is not None])
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-11)


def test_full_prefix_is_the_default_and_a_shorter_one_changes_the_output():
    torch.manual_seed(2)
    pos, batch = _graph()
    nbrs = Neighbourhood.query(pos, batch, 8)
    x = torch.randn(pos.shape[0], 16, dtype=torch.float64)
    outs = {}
    for ke in (None, 8, 4):
        torch.manual_seed(3)
        outs[ke] = CCMMixer(16, [4, 8], inter="edges", inter_k=ke).double().eval()(x, nbrs)
    torch.testing.assert_close(outs[8], outs[None], rtol=0, atol=0)
    assert (outs[4] - outs[None]).abs().max() > 1e-6
