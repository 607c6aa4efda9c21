"""Maps trimmed to their real width (``Neighbourhood.width``): a batch whose graphs all have
fewer nodes than k computes on the slots that hold a real neighbour, with every number as
it was on the padded map (outputs, gradients, batch-norm statistics)."""

import copy

import pytest
import torch
from torch import nn

from gmnn.models import GMNN
from gmnn.models.layers import EdgeNorm, linear_norm
from gmnn.models.levels import LevelWeights
from gmnn.models.neighbourhood import Neighbourhood

from models_testutil import TINY, batch_of, randomise_norms


def _nbrs(*sizes, k=16):
    b = batch_of(*sizes, seed=3, dtype=torch.float64)
    return Neighbourhood.query(b.pos, b.batch, k)


def test_width_is_the_most_real_neighbours_of_any_row():
    nb = _nbrs(5, 9)
    assert nb.padded and nb.width(16) == 9 and nb.width() == 9
    assert nb.width(4) == 4                             # within the real slots: unchanged
    assert nb.valid_or_none(9) is not None              # the 5-node graph's rows are padded there
    assert nb.valid_or_none(5) is None                  # no row is padded in its first 5 slots
    assert bool(nb.valid[:, 9:].logical_not().all())    # what makes the trimming exact
    even = _nbrs(7, 7)
    assert even.width(16) == 7 and even.valid_or_none(7) is None
    full = _nbrs(20)
    assert not full.padded and full.width(16) == 16
    keep = torch.tensor([0, 4, 5, 13])                  # rows of the fine map (a transition down)
    assert nb.rows(keep, 12).width() == 9
    with pytest.raises(ValueError, match="17 neighbours requested"):
        nb.width(17)


def test_levels_past_the_width_merge_into_it():
    lv = LevelWeights([16, 32, 48, 64])
    ks, w = lv.clamped(20)
    assert ks == [16, 20]
    torch.testing.assert_close(w, torch.tensor([0.1, 0.9]))
    ks, w = lv.clamped(64)
    assert ks == [16, 32, 48, 64]
    torch.testing.assert_close(w, lv.folded())
    ks, w = lv.clamped(10)
    assert ks == [10]
    torch.testing.assert_close(w, torch.tensor([1.0]))
    learn = LevelWeights([3, 3, 9, 12], [0.1, 0.2, 0.3, 0.4], learnable=True)
    ks, w = learn.clamped(5)
    assert ks == [3, 5]
    (w * torch.tensor([1.0, 10.0])).sum().backward()
    torch.testing.assert_close(learn.weight.grad, torch.tensor([1.0, 1.0, 10.0, 10.0]))


@pytest.mark.parametrize("norm", ["batch", "layer"])
def test_linear_norm_counts_the_repeated_last_column_as_copies(norm):
    torch.manual_seed(0)
    lin, nrm = nn.Linear(3, 3, bias=False).double(), EdgeNorm(norm, 3).double()
    lin2, nrm2 = copy.deepcopy(lin), copy.deepcopy(nrm)
    g = torch.Generator().manual_seed(1)
    for step in range(3):
        x = (torch.rand(30, 7, 3, generator=g, dtype=torch.float64) - 0.5) * 0.1 + 0.03
        grad = torch.randn(30, 7, 3, generator=g, dtype=torch.float64)
        padded = torch.cat([x, x[:, -1:].expand(-1, 5, -1)], 1)      # 5 copies of the last slot
        ref = nrm(lin(padded))[:, :7]
        got = linear_norm(lin2, nrm2, x, repeat_last=5)
        torch.testing.assert_close(got, ref, rtol=0, atol=1e-10)
        (ref * grad).sum().backward()
        (got * grad).sum().backward()
        for a, b in zip((*lin2.parameters(), *nrm2.parameters()), (*lin.parameters(), *nrm.parameters())):
            torch.testing.assert_close(a.grad, b.grad, rtol=0, atol=1e-9)
    for a, b in zip(nrm2.buffers(), nrm.buffers()):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-12)


def _untrimmed(monkeypatch):
    """Turns trimming off (Neighbourhood.trim), recording (width it would have had, k) per call."""
    calls = []
    real = Neighbourhood.width

    def spy(self, k=None):
        self.trim = True
        would = real(self, k)
        self.trim = False
        calls.append((would, real(self, k)))
        return calls[-1][1]

    monkeypatch.setattr(Neighbourhood, "width", spy)
    return calls


@pytest.mark.parametrize("mixer_args", [{}, {"inter_k": 16}, {"inter": "summary"}],
                         ids=["edges", "edges-inter_k", "summary"])
def test_gmnn_on_short_graphs_trains_as_on_the_padded_maps(monkeypatch, mixer_args):
    # graphs of 40, 25 and 12 events: every resolution has fewer nodes per graph than k = 64
    torch.manual_seed(0)
    args = dict(mixer_args)  # merged into the variant's mixer node
    trimmed = GMNN(num_classes=5, **TINY, mixer_args=args, instance_head=None).double()
    randomise_norms(trimmed)
    padded = copy.deepcopy(trimmed)
    b = batch_of(40, 25, 12, seed=4, dtype=torch.float64)
    labels = torch.randint(0, 5, (b.pos.shape[0],), generator=torch.Generator().manual_seed(2))

    def step(model):
        model.train()
        loss = torch.nn.functional.cross_entropy(model(b), labels)
        loss.backward()
        model.eval()
        with torch.no_grad():
            return loss.detach(), model(b)

    loss_t, eval_t = step(trimmed)
    calls = _untrimmed(monkeypatch)
    loss_p, eval_p = step(padded)
    assert any(w < k for w, k in calls), "nothing was trimmed: the test would prove nothing"
    torch.testing.assert_close(loss_t, loss_p, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(eval_t, eval_p, rtol=1e-9, atol=1e-10)
    for (name, p), q in zip(trimmed.named_parameters(), padded.parameters()):
        assert p.grad is not None, name
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-8, atol=1e-10, msg=name)
    for (name, a), c in zip(trimmed.named_buffers(), padded.buffers()):
        torch.testing.assert_close(a, c, rtol=1e-9, atol=1e-11, msg=name)
