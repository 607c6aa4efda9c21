"""The ``grouped`` path of the edges inter-set (``auto`` off the kernel): the factored
contraction as one batched product per source node gives the tensor reference's numbers."""

import pytest
import torch

from gmnn.models import CCMMixer
from gmnn.models.interset import grouped_is_larger
from gmnn.models.neighbourhood import Neighbourhood


@pytest.fixture(autouse=True)
def _operators_path(monkeypatch):
    # these tests compare the operator paths of the edges inter-set (edge_impl): keep the
    # one-pass block kernel (CCMMixer.block_impl, tests/ops/test_ccm_edges.py) out of them
    monkeypatch.setattr(CCMMixer, "block_impl", "ops")


def _batch(sizes=(50, 7, 30), seed=0):
    """Graphs of these sizes; the 7-node one is shorter than k = 12 (padded rows)."""
    g = torch.Generator().manual_seed(seed)
    pos = torch.rand(sum(sizes), 3, generator=g, dtype=torch.float64)
    return pos, torch.repeat_interleave(torch.arange(len(sizes)), torch.tensor(sizes))


# 64 channels (8 heads): the by-source layout; 16 (2 heads): the padded graph's skewed in-degree
# makes that layout larger than the gather, so the gather form runs (the same numbers)
@pytest.mark.parametrize("channels", [16, 64])
@pytest.mark.parametrize("inter_k", [None, 4])
def test_grouped_equals_the_tensor_reference_with_gradients(channels, inter_k):
    pos, batch = _batch()
    nbrs = Neighbourhood.query(pos, batch, 12)
    assert not bool(nbrs.valid.all())           # the short graph is padded
    heads = channels // 8
    assert grouped_is_larger(nbrs.level(12)[:, :inter_k or 12], nbrs, heads, 2 * heads) == (channels == 16)
    torch.manual_seed(0)
    mixer = CCMMixer(channels, [4, 8, 12], inter="edges", inter_k=inter_k).double()
    x = torch.randn(pos.shape[0], channels, dtype=torch.float64)
    runs = {}
    for impl in ("torch", "grouped"):
        mixer.edge_impl = impl
        mixer.zero_grad()
        xx = x.clone().requires_grad_(True)
        out = mixer(xx, nbrs)
        (out ** 2).sum().backward()
        runs[impl] = {"out": out.detach(), "x": xx.grad,
                      **{n: p.grad for n, p in mixer.named_parameters() if p.grad is not None}}
    assert runs["torch"].keys() == runs["grouped"].keys()
    for name, ref in runs["torch"].items():
        # a bias added to every score of a softmax has a zero gradient: rounding noise only
        atol = 1e-9 if name.endswith("score.pair.out.bias") else 1e-11
        torch.testing.assert_close(runs["grouped"][name], ref, rtol=1e-9, atol=atol, msg=name)
    mixer.eval()
    mixer.edge_impl = "grouped"
    with torch.no_grad():
        grouped = mixer(x, nbrs)
    mixer.edge_impl = "torch"
    with torch.no_grad():
        torch.testing.assert_close(grouped, mixer(x, nbrs), rtol=1e-10, atol=1e-12)
