"""``linear_norm``: a batch norm folded into the bias-free linear before it equals the two modules."""

import copy

import pytest
import torch
from torch import nn

from gmnn.models.interset import EdgeInterSet
from gmnn.models.layers import EdgeNorm, linear_norm


def _pair(norm="batch", momentum=0.1, affine=True):
    torch.manual_seed(0)
    lin, nrm = nn.Linear(3, 3, bias=False), EdgeNorm(norm, 3)
    inner = nrm.norm
    if isinstance(inner, nn.BatchNorm1d):
        inner.momentum = momentum
        if affine:   # away from the (1, 0) start, so that a wrong scale or shift shows
            with torch.no_grad():
                inner.weight.uniform_(0.5, 2.0)
                inner.bias.uniform_(-1.0, 1.0)
        else:
            inner.weight, inner.bias, inner.affine = None, None, False
    return lin.double(), nrm.double()


def _offsets(*shape, seed=1):
    g = torch.Generator().manual_seed(seed)
    # not centred: the folded variance must not lose the mean
    return (torch.rand(*shape, 3, generator=g, dtype=torch.float64) - 0.5) * 0.1 + 0.03


def _run(fn, lin, nrm, x, grad):
    x = x.clone().requires_grad_(True)
    y = fn(lin, nrm, x)
    (torch.relu(y) * grad).sum().backward()
    return y, x.grad, [p.grad for p in (*lin.parameters(), *nrm.parameters())]


@pytest.mark.parametrize("momentum", [0.1, None])
@pytest.mark.parametrize("affine", [True, False])
def test_training_outputs_gradients_and_running_stats_match_the_modules(momentum, affine):
    lin, nrm = _pair(momentum=momentum, affine=affine)
    lin2, nrm2 = copy.deepcopy(lin), copy.deepcopy(nrm)
    for step in range(3):   # several steps: the running statistics' update rule, not only the first
        x, grad = _offsets(50, 16, seed=step), torch.randn(50, 16, 3, dtype=torch.float64)
        ref = _run(lambda a, b, v: b(a(v)), lin, nrm, x, grad)
        got = _run(linear_norm, lin2, nrm2, x, grad)
        torch.testing.assert_close(got[0], ref[0], rtol=0, atol=1e-10)
        torch.testing.assert_close(got[1], ref[1], rtol=0, atol=1e-9)     # the input's gradient too
        for a, b in zip(got[2], ref[2]):
            torch.testing.assert_close(a, b, rtol=0, atol=1e-9)
    for name in ("running_mean", "running_var", "num_batches_tracked"):
        torch.testing.assert_close(getattr(nrm2.norm, name), getattr(nrm.norm, name), rtol=0, atol=1e-12)


def test_eval_uses_the_running_statistics():
    lin, nrm = _pair()
    nrm.train()
    nrm(lin(_offsets(40, 8)))              # some running statistics away from (0, 1)
    nrm.eval()
    x = _offsets(30, 8, seed=5)
    torch.testing.assert_close(linear_norm(lin, nrm, x), nrm(lin(x)), rtol=0, atol=1e-12)


def test_float32_is_as_close_to_float64_as_the_modules_are():
    lin, nrm = _pair()
    x = _offsets(20000, 16)
    ref = nrm(lin(x))
    l32, n32 = copy.deepcopy(lin).float(), copy.deepcopy(nrm).float()
    err_mod = (n32(l32(x.float())).double() - ref).abs().max()
    l32, n32 = copy.deepcopy(lin).float(), copy.deepcopy(nrm).float()
    err_fold = (linear_norm(l32, n32, x.float()).double() - ref).abs().max()
    assert err_fold <= max(err_mod, 1e-5), (err_fold, err_mod)


@pytest.mark.parametrize("norm", ["layer", "none"])
def test_other_norms_run_as_modules(norm):
    lin, nrm = _pair(norm)
    x = _offsets(10, 4)
    torch.testing.assert_close(linear_norm(lin, nrm, x), nrm(lin(x)), rtol=0, atol=0)


def test_a_single_row_in_training_normalises_with_the_running_statistics():
    lin, nrm = _pair()
    x = _offsets(1, 1)
    before = nrm.norm.running_mean.clone()
    torch.testing.assert_close(linear_norm(lin, nrm, x), nrm(lin(x)), rtol=0, atol=0)
    assert torch.equal(nrm.norm.running_mean, before)


def test_edge_inter_set_position_scores_equal_the_unfolded_modules():
    torch.manual_seed(3)
    op = EdgeInterSet(16, 4).double()
    x = _offsets(25, 12)
    ref = op.score_pos(op.pos(x))            # the whole delta MLP, then the score half
    torch.testing.assert_close(op.position_scores(x), ref, rtol=0, atol=1e-10)
