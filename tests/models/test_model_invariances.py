"""Model-level properties: permutation equivariance, batch independence, tiny and large graphs."""


import pytest
import torch
from torch_geometric.data import Batch, Data

from gmnn.models import GMNN, GTNN, PointMixerNet

from models_testutil import TINY, batch_of, graph, randomise_norms

VARIANTS = [GMNN, PointMixerNet, GTNN]


def _eval_model(cls, dtype=torch.float64, **kw):
    torch.manual_seed(0)
    model = cls(num_classes=6, **{**TINY, **kw}).to(dtype)
    randomise_norms(model)
    return model.eval()


@pytest.mark.parametrize("cls", VARIANTS)
def test_permuting_the_events_permutes_the_outputs(cls):
    # Well-defined only if the sampler and kNN do not depend on the input order: distinct
    # random positions (no distance ties) and FPS starting at each graph's first point
    # (the torch FPS backend does; fpsample starts at a data-dependent point), with the
    # permutation keeping the first point first.
    model = _eval_model(cls, sampler_backend="torch")
    d = graph(300, seed=5, dtype=torch.float64)
    perm = torch.cat([torch.zeros(1, dtype=torch.long), torch.randperm(299, generator=torch.Generator().manual_seed(1)) + 1])
    with torch.no_grad():
        out = model(d)
        out_p = model(Data(pos=d.pos[perm]))
    torch.testing.assert_close(out_p, out[perm], rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("cls", VARIANTS)
def test_a_batch_equals_each_graph_alone(cls):
    model = _eval_model(cls)
    a, b = graph(230, seed=1, dtype=torch.float64), graph(90, seed=2, dtype=torch.float64)
    with torch.no_grad():
        both = model(Batch.from_data_list([a, b]))
        alone = torch.cat([model(a), model(b)])
    torch.testing.assert_close(both, alone, rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("cls", [GMNN, GTNN])
def test_eval_batches_run_in_groups_of_whole_graphs_with_the_same_outputs(cls, monkeypatch):
    from gmnn.models import eval_groups

    model = _eval_model(cls)
    graphs = [graph(n, seed=20 + i, dtype=torch.float64) for i, n in enumerate([120, 200, 80, 150])]
    data = Batch.from_data_list(graphs)
    with torch.no_grad():
        whole = model(data)
        monkeypatch.setattr(eval_groups, "CHUNK_NODES", 250)  # groups: [120], [200], [80, 150]
        assert eval_groups.graph_groups(data.batch, 250) == [(0, 120), (120, 320), (320, 550)]
        grouped = model(data)
    torch.testing.assert_close(grouped, whole, rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("cls", VARIANTS)
@pytest.mark.parametrize("n", [1, 2, 16, 17, 64, 65])
def test_tiny_graphs_give_finite_outputs(cls, n):
    torch.manual_seed(0)
    model = cls(num_classes=4, **TINY)
    out = model(graph(n, seed=n))              # training mode, then a step
    assert out.shape == (n, 4) and torch.isfinite(out).all()
    out.square().mean().backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    with torch.no_grad():
        assert torch.isfinite(model.eval()(graph(n, seed=n))).all()
    # a tiny graph next to a normal one
    with torch.no_grad():
        assert torch.isfinite(model(Batch.from_data_list([graph(n), graph(200, seed=9)]))).all()


def test_tiny_graph_with_many_copies_of_one_event():
    model = _eval_model(GMNN, dtype=torch.float32)
    with torch.no_grad():
        out = model(Data(pos=torch.full((20, 3), 0.5)))
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, out[:1].expand_as(out))  # identical events, identical logits


@pytest.mark.parametrize("cls", VARIANTS)
def test_float32_matches_float64(cls):
    m64 = _eval_model(cls)
    m32 = _eval_model(cls, dtype=torch.float32)
    m32.load_state_dict({k: v.float() for k, v in m64.state_dict().items()})
    d = graph(250, seed=4, dtype=torch.float64)
    with torch.no_grad():
        out64 = m64(d)
        out32 = m32(Data(pos=d.pos.float()))
    assert out32.dtype == torch.float32 and out64.dtype == torch.float64
    torch.testing.assert_close(out32.double(), out64, rtol=1e-3, atol=1e-4)


def test_training_and_inference_paths_agree():
    # without gradients the mixers use sparse products and row chunks; with them, gathers
    model = _eval_model(GMNN)
    d = graph(400, seed=6, dtype=torch.float64)
    with torch.no_grad():
        fast = model(d)
    slow = model(d)
    assert slow.requires_grad
    torch.testing.assert_close(fast, slow.detach(), rtol=1e-9, atol=1e-10)
    with torch.inference_mode():
        torch.testing.assert_close(model(d), fast, rtol=1e-9, atol=1e-10)


def test_n_max_graph():
    torch.manual_seed(0)
    model = GMNN(num_classes=3, **TINY).eval()
    d = graph(10000, seed=8)
    out = model.predict(d)
    assert out.shape == (10000, 3) and torch.isfinite(out).all()


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("cls", VARIANTS)
def test_cpu_and_gpu_agree(cls):
    # the torch FPS backend exists on both devices and picks the same points
    model = _eval_model(cls, dtype=torch.float32, sampler_backend="torch")
    b = batch_of(3000, 700, seed=3)
    with torch.no_grad():
        cpu = model(b)
        gpu = model.cuda()(b.cuda()).cpu()
    torch.testing.assert_close(gpu, cpu, rtol=1e-3, atol=1e-4)


def test_gmnn_with_the_reference_ccm_everywhere_gives_the_same_outputs():
    fused = _eval_model(GMNN)
    # another mixer's node replaces the variant's (its keys are given again); down_args merge into the down node
    ref = GMNN(num_classes=6, **TINY, mixer="ccm_reference", mixer_args={"value_pos": True},
               down_args={"impl": "reference"}).double().eval()
    ref.load_state_dict(fused.state_dict(), strict=True)
    b = batch_of(260, 140, seed=11, dtype=torch.float64)
    with torch.no_grad():
        torch.testing.assert_close(ref(b), fused(b), rtol=1e-9, atol=1e-10)
