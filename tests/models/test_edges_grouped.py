"""The ``grouped`` path of the edges inter-set (``auto`` off the kernel): the factored
contraction as one batched product per source node gives the tensor reference's numbers."""

import pytest
import torch

from gmnn.models import CCMMixer
from gmnn.models.interset import grouped_is_larger, source_slots
from gmnn.models.neighbourhood import Neighbourhood


def _batch(sizes=(50, 7, 30), seed=0):
    """Graphs of these sizes; the 7-node one is shorter than k = 12 (padded rows)."""
    g = torch.Generator().manual_seed(seed)
    pos = torch.rand(sum(sizes), 3, generator=g, dtype=torch.float64)
    return pos, torch.repeat_interleave(torch.arange(len(sizes)), torch.tensor(sizes))


def test_source_slots_lay_each_pair_in_its_sources_block():
    idx = torch.tensor([[0, 2, 2], [1, 0, 2], [2, 2, 0]])
    slot, d, pair, full = source_slots(idx, 4)
    assert full
    assert d == 5  # source 2 is picked five times; source 3 never
    assert len(set(slot.tolist())) == idx.numel() and int(slot.max()) < 4 * d   # one row per pair
    assert torch.equal(torch.div(slot, d, rounding_mode="floor"), idx.reshape(-1))
    # within a source's block, pairs keep their order (stable): source 2's pairs 1, 2, 5, 6, 7
    assert (slot[[1, 2, 5, 6, 7]] % d).tolist() == [0, 1, 2, 3, 4]
    # the inverse: each used row names its pair, the empty ones the zero row (n * k)
    assert torch.equal(pair[slot], torch.arange(idx.numel()))
    assert (pair == idx.numel()).sum() == 4 * d - idx.numel()
    cache = {}
    assert source_slots(idx, 4, cache) is source_slots(idx, 4, cache)


def test_the_layout_moves_are_each_others_transpose_with_gradients():
    from gmnn.models.interset import _FromSlots, _ToSlots

    idx = torch.tensor([[0, 2, 2], [1, 0, 2], [2, 2, 0]])
    slot, _, pair, _ = source_slots(idx, 4)
    rows = torch.randn(idx.numel(), 2, dtype=torch.float64, requires_grad=True)
    grouped = torch.randn(pair.numel(), 2, dtype=torch.float64, requires_grad=True)
    # <to(rows), grouped> == <rows, from(grouped)>: the two are transposes
    lhs = (_ToSlots.apply(rows, slot, pair, True) * grouped).sum()
    rhs = (rows * _FromSlots.apply(grouped, slot, pair, True)).sum()
    torch.testing.assert_close(lhs, rhs, rtol=1e-12, atol=1e-12)
    assert torch.autograd.gradcheck(lambda r: _ToSlots.apply(r, slot, pair, True), (rows,))
    assert torch.autograd.gradcheck(lambda g: _FromSlots.apply(g, slot, pair, True), (grouped,))
    assert torch.autograd.gradgradcheck(lambda r: _ToSlots.apply(r, slot, pair, True) ** 2, (rows,))


def test_padded_slots_are_left_out_of_the_layout_and_read_zero():
    from gmnn.models.interset import _FromSlots, _ToSlots

    # a graph of 2 nodes at k = 4: the padded slots repeat the farthest neighbour
    idx = torch.tensor([[0, 1, 1, 1], [1, 0, 0, 0]])
    valid = torch.tensor([[True, True, False, False], [True, True, False, False]])
    slot, d, pair, full = source_slots(idx, 2, valid=valid)
    assert not full and d == 2                   # the real in-degree (4 with the padded slots)
    flat = valid.reshape(-1)
    assert (slot[~flat] == 2 * d).all()          # the zero row past the layout
    assert torch.equal(pair[slot[flat]], flat.nonzero().view(-1))
    rows = torch.randn(idx.numel(), 3, dtype=torch.float64, requires_grad=True)
    grouped = torch.randn(pair.numel(), 3, dtype=torch.float64, requires_grad=True)
    out = _FromSlots.apply(grouped, slot, pair, False)
    assert (out[~flat] == 0).all()
    lhs = (_ToSlots.apply(rows, slot, pair, False) * grouped).sum()
    torch.testing.assert_close(lhs, (rows * out).sum(), rtol=1e-12, atol=1e-12)
    assert torch.autograd.gradcheck(lambda r: _ToSlots.apply(r, slot, pair, False), (rows,))
    assert torch.autograd.gradcheck(lambda g: _FromSlots.apply(g, slot, pair, False), (grouped,))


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
