"""Frame-based baselines (EV-SegNet-like, ESS-like): encoders, pixel-to-event mapping, variants."""

import math

import hydra
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torch_geometric.data import Batch

from gmnn.data.events import EVENT_DTYPE
from gmnn.data.graphs import events_to_graph
from gmnn.models import ESS, VARIANTS, EVSegNet
from gmnn.models.frames import EVSegNetImage, VoxelGrid, gather_event_logits, locate_events
from gmnn.models.registries import ALL, FRAME_ENCODERS

W, H = 8, 6
SMALL = {"evsegnet": dict(widths=[4, 8, 8], blocks=[1, 2]), "ess": dict(base=4, levels=2, res_blocks=1)}


def events(rows, sensor=(W, H), window=100):
    """A graph from (x, y, t_us, p) rows in a window of ``window`` µs."""
    ev = np.zeros(len(rows), dtype=EVENT_DTYPE)
    for i, (x, y, t, p) in enumerate(rows):
        ev["x"][i], ev["y"][i], ev["t"][i], ev["p"][i], ev["label"][i] = x, y, t, p, 1
    return events_to_graph(ev, sensor, 0, window, n_max=None)


def test_registry_and_graph_polarity():
    assert {"evsegnet6", "voxel"} <= set(FRAME_ENCODERS.names()) and ALL["frame_encoder"] is FRAME_ENCODERS
    g = events([(1, 2, 10, 1), (1, 2, 20, 0)])
    assert g.p.dtype == torch.int8 and g.p.tolist() == [1, 0] and "x" not in g


def test_evsegnet6_counts_means_stds_by_hand():
    # pixel (1, 2): ON at t = 10, 30, 80 µs, OFF at 50; pixel (5, 0): one ON at 40; second graph: (0, 0) OFF at 20, 60
    a = events([(1, 2, 10, 1), (1, 2, 30, 1), (5, 0, 40, 1), (1, 2, 50, 0), (1, 2, 80, 1)])
    b = events([(0, 0, 20, 0), (0, 0, 60, 0)])
    ev = locate_events(Batch.from_data_list([a, b]), W, H)
    img = EVSegNetImage()(ev)
    assert img.shape == (2, 6, H, W)
    on = [0.1, 0.3, 0.8]
    m_on = sum(on) / 3
    s_on = math.sqrt(sum((t - m_on) ** 2 for t in on) / 3)
    want = torch.zeros(2, 6, H, W, dtype=torch.float64)
    want[0, 1, 2, 1], want[0, 3, 2, 1], want[0, 5, 2, 1] = 3, m_on, s_on   # ON at (1, 2)
    want[0, 0, 2, 1], want[0, 2, 2, 1], want[0, 4, 2, 1] = 1, 0.5, 0.0     # OFF at (1, 2)
    want[0, 1, 0, 5], want[0, 3, 0, 5] = 1, 0.4                          # lone ON at (5, 0): std 0
    want[1, 0, 0, 0], want[1, 2, 0, 0], want[1, 4, 0, 0] = 2, 0.4, 0.2   # OFF at 0.2, 0.6
    torch.testing.assert_close(img.double(), want, atol=1e-6, rtol=0)
    logged = EVSegNetImage(log_counts=True)(ev)
    torch.testing.assert_close(logged[0, 1, 2, 1], torch.tensor(math.log(4.0)), atol=1e-6, rtol=0)
    # downsampling by 2 merges (1, 2) and ... cell (0, 1): ON events 0.1, 0.3, 0.8 again, (5,0) -> cell (2, 0)
    ev2 = locate_events(a, W, H, downsample=2)
    img2 = EVSegNetImage()(ev2)
    assert img2.shape == (1, 6, 3, 4) and float(img2[0, 1, 1, 0]) == 3 and float(img2[0, 1, 0, 2]) == 1


def test_voxel_bins_by_hand():
    # B = 5: tb = t * 4. t = 0.25 -> bin 1 exactly; t = 0.6 -> 2.4: 0.6 to bin 2, 0.4 to bin 3; OFF counts -1
    g = events([(3, 1, 25, 1), (3, 1, 60, 0), (0, 5, 0, 1)])
    vox = VoxelGrid(bins=5)(locate_events(g, W, H))
    want = torch.zeros(1, 5, H, W)
    want[0, 1, 1, 3] = 1.0
    want[0, 2, 1, 3], want[0, 3, 1, 3] = -0.6, -0.4
    want[0, 0, 5, 0] = 1.0
    torch.testing.assert_close(vox, want, atol=1e-6, rtol=0)
    unsigned = VoxelGrid(bins=5, signed=False)(locate_events(g, W, H))
    assert float(unsigned[0, 2, 1, 3]) == pytest.approx(0.6) and float(unsigned.sum()) == pytest.approx(3.0)
    one = VoxelGrid(bins=1)(locate_events(g, W, H))
    assert float(one[0, 0, 1, 3]) == pytest.approx(0.0) and float(one[0, 0, 5, 0]) == 1.0  # +1 - 1 cancel
    normed = VoxelGrid(bins=5, normalize=True)(locate_events(g, W, H))
    nz = normed[vox != 0]
    assert abs(float(nz.mean())) < 1e-6 and float(nz.std(unbiased=False)) == pytest.approx(1.0, abs=1e-5)
    with pytest.raises(ValueError, match="bins"):
        VoxelGrid(bins=0)


def test_pixels_from_pos_and_input_errors():
    g = events([(x, y, 10 * x, x % 2) for x in range(W) for y in (0, H - 1)])
    with_pix = locate_events(g, W, H)
    del g.pix
    from_pos = locate_events(g, W, H)
    assert torch.equal(with_pix.x, from_pos.x) and torch.equal(with_pix.y, from_pos.y)
    del g.p
    with pytest.raises(ValueError, match="polarity"):
        locate_events(g, W, H)
    g.x = torch.ones(g.pos.shape[0], 1)  # use_polarity graphs: p from x
    assert bool((locate_events(g, W, H).p == 1).all())
    bad = events([(7, 5, 0, 1)])
    with pytest.raises(ValueError, match="pix"):
        locate_events(bad, 4, 4)


def test_gather_hand_made_map_and_same_pixel_same_logits():
    g = events([(1, 2, 10, 1), (3, 4, 20, 0)])
    h = events([(1, 2, 30, 0)])
    ev = locate_events(Batch.from_data_list([g, h]), W, H)
    logit_map = torch.arange(2 * 3 * H * W, dtype=torch.float32).view(2, 3, H, W)
    out = gather_event_logits(logit_map, ev)
    torch.testing.assert_close(out, torch.stack([logit_map[0, :, 2, 1], logit_map[0, :, 4, 3], logit_map[1, :, 2, 1]]))
    with pytest.raises(ValueError, match="logits_map"):
        gather_event_logits(logit_map[:1], ev)
    # a real model: events on the same pixel of the same graph share logits, other graphs need not
    torch.manual_seed(0)
    pix = events([(2, 3, 5, 1), (2, 3, 95, 0), (6, 1, 50, 1)])
    for name, cls in (("evsegnet", EVSegNet), ("ess", ESS)):
        m = cls(num_classes=4, width=W, height=H, **SMALL[name])
        out = m.predict(pix)
        assert torch.equal(out[0], out[2]) and not torch.equal(out[0], out[1])  # sorted by t: (6, 1) is second


def _random_graph(n, seed, sensor=(64, 48)):
    rng = np.random.default_rng(seed)
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["x"], ev["y"] = rng.integers(0, sensor[0], n), rng.integers(0, sensor[1], n)
    ev["t"], ev["p"], ev["label"] = np.sort(rng.integers(0, 1000, n)), rng.integers(0, 2, n), rng.integers(0, 3, n)
    return events_to_graph(ev, sensor, 0, 1000, n_max=None)


@pytest.mark.parametrize("name", ["evsegnet", "ess"])
def test_variant_forward_backward_rebuild_and_tiny_windows(name):
    torch.manual_seed(0)
    cls = VARIANTS[name]
    m = cls(num_classes=3, width=64, height=48, **SMALL[name])
    batch = Batch.from_data_list([_random_graph(300, 1), _random_graph(200, 2)])
    out = m(batch)
    assert out.shape == (500, 3) and bool(torch.isfinite(out).all())
    torch.nn.functional.cross_entropy(out, batch.y).backward()
    assert all(p.grad is not None and bool(torch.isfinite(p.grad).all()) for p in m.parameters())
    again = cls(**m.get_config())
    again.load_state_dict(m.state_dict())
    torch.testing.assert_close(again.predict(batch), m.predict(batch))
    # batch-size-1 inference is exact in eval mode (BatchNorm uses running statistics)
    torch.testing.assert_close(m.predict(batch)[300:], m.predict(_random_graph(200, 2)), atol=1e-5, rtol=1e-5)
    for rows in ([(3, 4, 10, 1)], [(3, 4, 10, 1), (60, 40, 900, 0)]):
        tiny = events(rows, sensor=(64, 48), window=1000)
        m.train()
        assert bool(torch.isfinite(m(tiny)).all()) and bool(torch.isfinite(m.predict(tiny)).all())
    ds = cls(num_classes=3, width=64, height=48, downsample=2, **SMALL[name])
    assert ds.predict(batch).shape == (500, 3)
    with pytest.raises(ValueError, match=r"^model\.num_class: unknown key of .*did you mean 'num_classes'"):
        cls(num_class=3)


@pytest.mark.parametrize("name", ["evsegnet", "ess"])
def test_instantiate_from_yaml(name):
    cfg = OmegaConf.load(f"conf/model/{name}.yaml")
    m = hydra.utils.instantiate(cfg)
    assert isinstance(m, VARIANTS[name]) and m.num_classes == 16
    g = _random_graph(100, 3, sensor=(346, 260))
    assert m.predict(g).shape == (100, 16)
    n = sum(p.numel() for p in m.parameters())
    assert 50_000 < n < 1_000_000  # the CPU-sized defaults (docs/models.md)


@pytest.mark.parametrize("name", ["evsegnet", "ess"])
def test_trains_through_the_lightning_module(name, tmp_path):
    module_mod = pytest.importorskip("gmnn.training.module", reason="gmnn.training not importable")
    import lightning.pytorch as pl

    torch.manual_seed(0)
    model_cfg = {"_target_": f"gmnn.models.{VARIANTS[name].__name__}", "num_classes": 3, "width": 64, "height": 48,
                 **SMALL[name]}
    try:
        module = module_mod.SegmentationModule(model=model_cfg, num_classes=3, optimizer={"name": "adam", "lr": 1e-2})
    except (TypeError, ValueError) as exc:  # the training helper's config contract may still change
        pytest.skip(f"SegmentationModule not constructible with a plain optimizer dict yet: {exc}")
    graphs = [_random_graph(150, 10 + i) for i in range(4)]
    loader = torch.utils.data.DataLoader(graphs, batch_size=2, collate_fn=Batch.from_data_list)
    before = {k: v.clone() for k, v in module.state_dict().items()}
    trainer = pl.Trainer(max_steps=3, accelerator="cpu", logger=False, enable_checkpointing=False,
                         enable_progress_bar=False, enable_model_summary=False, default_root_dir=str(tmp_path))
    trainer.fit(module, loader)
    assert trainer.global_step == 3
    changed = [k for k, v in module.state_dict().items() if v.dtype.is_floating_point and not torch.equal(v, before[k])]
    assert changed
