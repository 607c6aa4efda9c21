"""Windowing, event graphs, batching and augmentations on tiny in-memory streams."""

import numpy as np
import pytest
import torch
from torch_geometric.data import Batch

from gmnn.data.events import EventStream, make_events
from gmnn.data.graphs import (
    IGNORE_INDEX,
    events_to_graph,
    in_channels,
    kept_indices,
    select_nodes,
    stream_to_graphs,
    window_bounds,
)
from gmnn.data.transforms import AugmentConfig, EventAugment, build_augment

W, H = 346, 260


def _stream(n=2000, duration_us=500_000, seed=0, labelled=True):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, duration_us, n)) + 1_000_000
    x = rng.integers(0, W, n)
    y = rng.integers(0, H, n)
    p = rng.integers(0, 2, n)
    # label is a function of the pixel, so alignment can be checked after any reordering
    label = ((x // 50) % 4) if labelled else None
    return make_events(x, y, t, p, label)


def test_window_bounds_exact_indices_and_tail():
    t = np.array([0, 10, 10, 50, 99, 100, 150, 250])
    b = window_bounds(t, window_us=100)
    np.testing.assert_array_equal(b[:, 0], [0, 100, 200])
    np.testing.assert_array_equal(b[:, 1], [100, 200, 300])
    np.testing.assert_array_equal(b[:, 2], [0, 5, 7])
    np.testing.assert_array_equal(b[:, 3], [5, 7, 8])
    # a last event exactly on a boundary opens one more window
    b2 = window_bounds(np.array([0, 100]), 100)
    assert b2.shape[0] == 2 and tuple(b2[1, 2:]) == (1, 2)


def test_window_bounds_overlapping_stride_covers_every_event_and_matches_brute_force():
    t = np.sort(np.random.default_rng(1).integers(0, 1000, 300))
    b = window_bounds(t, window_us=100, stride_us=25)
    assert np.all(np.diff(b[:, 0]) == 25)
    assert b[-1, 1] > t[-1] and b[-2, 1] <= t[-1]  # stops at the first window past the end
    for start, end, i0, i1 in b:
        inside = np.nonzero((t >= start) & (t < end))[0]
        assert (i0, i1) == ((inside[0], inside[-1] + 1) if inside.size else (i0, i0))
    covered = np.zeros(t.size, bool)
    for _s, _e, i0, i1 in b:
        covered[i0:i1] = True
    assert covered.all()


def test_window_bounds_rejects_bad_input():
    with pytest.raises(ValueError, match="sorted"):
        window_bounds(np.array([5, 3]), 100)
    with pytest.raises(ValueError, match="window_us"):
        window_bounds(np.array([1, 2]), 0)
    with pytest.raises(ValueError, match="stride_us"):
        window_bounds(np.array([1, 2]), 10, -1)
    assert window_bounds(np.array([], dtype=np.int64), 10).shape == (0, 4)


def test_n_max_keeps_the_most_recent_events():
    ev = make_events(np.arange(20) % W, np.zeros(20), np.arange(20) * 10, np.ones(20), np.arange(20))
    assert kept_indices(0, 20, 7).tolist() == list(range(13, 20))
    g = events_to_graph(ev, (W, H), t_start_us=0, window_us=200, n_max=7)
    assert g.num_nodes == 7
    assert g.y.tolist() == list(range(13, 20))  # labels = original indices 13..19
    assert int(g.num_events_total) == 20
    # unsorted input is sorted first, so "most recent" still means the latest timestamps
    perm = np.random.default_rng(0).permutation(20)
    g2 = events_to_graph(ev[perm], (W, H), 0, 200, n_max=7)
    assert sorted(g2.y.tolist()) == list(range(13, 20))


@pytest.mark.parametrize("n,n_max", [(20, 7), (21, 20), (1000, 3), (7, 7), (5, 7)])
def test_uniform_subsample_spreads_over_the_whole_window(n, n_max):
    idx = kept_indices(10, 10 + n, n_max, "uniform")
    assert idx.size == min(n, n_max)
    assert (np.diff(idx) > 0).all() and idx[0] >= 10 and idx[-1] == 10 + n - 1  # ends at the latest event
    if n > n_max:  # gaps differ by at most one event: evenly spaced, not a block
        gaps = np.diff(np.concatenate([[9], idx]))
        assert gaps.max() - gaps.min() <= 1 and gaps.min() >= n // n_max
    ev = make_events(np.arange(n) % W, np.zeros(n), np.arange(n) * 10, np.ones(n), np.arange(n))
    g = events_to_graph(ev, (W, H), 0, 10 * n, n_max=n_max, subsample="uniform")
    assert g.y.tolist() == (idx - 10).tolist() and int(g.num_events_total) == n


def test_unknown_subsample_rule_is_refused():
    with pytest.raises(ValueError, match=r"subsample: expected one of \['recent', 'uniform'\], got 'oldest'"):
        kept_indices(0, 20, 7, "oldest")


def test_graph_normalisation_and_attributes():
    ev = make_events([0, 10, W - 1], [0, 5, H - 1], [1000, 1500, 1000 + 99_999], [0, 1, 1], [-1, 0, 3])
    g = events_to_graph(ev, (W, H), 1000, 100_000, meta={"sequence": "s1", "condition": "c", "conditions": {"speed": 1, "light": None}})
    assert g.pos.dtype == torch.float32 and g.pos.shape == (3, 3)
    assert float(g.pos.min()) >= 0.0 and float(g.pos.max()) < 1.0
    torch.testing.assert_close(g.pos[0], torch.tensor([0.0, 0.0, 0.0]))
    torch.testing.assert_close(g.pos[2], torch.tensor([(W - 1) / W, (H - 1) / H, 99_999 / 100_000]))
    torch.testing.assert_close(g.pos[1, 2], torch.tensor(0.005))  # time relative to the window start
    assert g.y.dtype == torch.long and g.y.tolist() == [IGNORE_INDEX, 0, 3]
    assert g.pix.tolist() == [[0, 0], [10, 5], [W - 1, H - 1]]
    assert in_channels(False) == 0 and g.x is None  # positions are the only features
    gp = events_to_graph(ev, (W, H), 1000, 100_000, use_polarity=True)
    assert gp.x.shape[1] == in_channels(True) and gp.x.view(-1).tolist() == [-1.0, 1.0, 1.0]
    assert g.sequence == "s1" and g.conditions == {"speed": "1", "light": ""}
    assert int(g.window_start_us) == 1000 and g.sensor_size.tolist() == [[W, H]]


def test_graph_rejects_events_outside_window_or_sensor():
    ev = make_events([0], [0], [250], [1], [0])
    with pytest.raises(ValueError, match="window"):
        events_to_graph(ev, (W, H), 0, 100)
    ev = make_events([W], [0], [0], [1], [0])
    with pytest.raises(ValueError, match="sensor"):
        events_to_graph(ev, (W, H), 0, 100)


def test_stream_to_graphs_skips_and_counts_sparse_windows():
    dense = _stream(n=1000, duration_us=200_000)  # windows 0, 1 dense
    sparse_t = np.array([1_250_000, 1_260_000])  # window 2: 2 events; window 3 empty; window 4: 1 event
    sparse = make_events([1, 2], [1, 2], sparse_t, [1, 1], [0, 0])
    last = make_events([3], [3], [1_450_000], [0], [0])
    stream = EventStream(np.concatenate([dense, sparse, last]), (W, H), {"sequence": "seq"})
    graphs, skipped = stream_to_graphs(stream, window_us=100_000, n_max=300, min_events=100)
    assert len(graphs) == 2 and skipped == 3
    assert all(g.num_nodes == 300 for g in graphs)
    assert sum(int(g.num_events_total) for g in graphs) == 1000
    # labels stay a function of the pixel in every window
    for g in graphs:
        assert torch.equal(g.y, (g.pix[:, 0] // 50) % 4)


def test_batch_keeps_provenance_per_graph():
    ev = _stream(n=600, duration_us=200_000)
    stream = EventStream(ev, (W, H), {"sequence": "A", "condition": "2_obj", "conditions": {"objects": 2}})
    graphs, _ = stream_to_graphs(stream, window_us=100_000, min_events=1)
    graphs[1].sequence = "B"
    batch = Batch.from_data_list(graphs[:2])
    assert batch.num_graphs == 2
    assert batch.sequence == ["A", "B"] and batch.condition == ["2_obj", "2_obj"]
    assert batch.conditions == {"objects": ["2", "2"]}
    assert batch.window_start_us.tolist() == [int(g.window_start_us) for g in graphs[:2]]
    assert batch.sensor_size.shape == (2, 2)
    assert batch.pos.shape[0] == batch.y.shape[0] == batch.pix.shape[0]
    assert torch.equal(batch.y[batch.batch == 1], graphs[1].y)
    assert batch.get_example(1).sequence == "B"


def _instance_events(n=400, seed=3):
    """Events whose instance id is a function of the pixel (objects = pixel bands), unsorted."""
    ev = _stream(n=n, duration_us=90_000, seed=seed)
    ev["instance"] = np.where(ev["label"] > 0, ev["x"] // 50 + 1, 0)
    return ev[np.random.default_rng(seed).permutation(n)]


def _instance_of(pix):
    return torch.where((pix[:, 0] // 50) % 4 > 0, pix[:, 0] // 50 + 1, 0)


def test_graphs_keep_instances_aligned_through_sorting_nmax_subsets_and_batches():
    ev = _instance_events()
    for subsample in ("recent", "uniform"):
        g = events_to_graph(ev, (W, H), 1_000_000, 100_000, n_max=150, subsample=subsample)
        assert g.instance.dtype == torch.long and g.instance.shape == (150,)
        assert torch.equal(g.instance, _instance_of(g.pix))
    sub = select_nodes(g, g.pix[:, 1] < 100)
    assert torch.equal(sub.instance, _instance_of(sub.pix)) and sub.instance.shape == sub.y.shape
    plain = events_to_graph(_stream(n=50, duration_us=90_000), (W, H), 1_000_000, 100_000)
    assert (plain.instance == 0).all()  # no instances: zeros, so it batches with the others
    batch = Batch.from_data_list([g, plain])
    assert torch.equal(batch.instance[batch.batch == 0], g.instance)
    assert (batch.instance[batch.batch == 1] == 0).all()


def test_augmentations_keep_instances_with_their_events():
    g = events_to_graph(_instance_events(n=600), (W, H), 1_000_000, 100_000, n_max=None)
    aug = EventAugment(AugmentConfig(drop_p=1.0, drop_max_fraction=0.5, scale_p=1.0, scale_strength=0.3))
    for seed in range(4):
        out = aug(g, np.random.default_rng(seed))
        assert out.instance.shape == out.y.shape and out.instance.shape[0] < g.instance.shape[0]
        # each kept event keeps its (label, instance) pair: the pair says which event it is
        pairs = set(zip(g.y.tolist(), g.instance.tolist()))
        assert set(zip(out.y.tolist(), out.instance.tolist())) <= pairs
        assert ((out.y > 0) == (out.instance > 0)).all()


def test_select_nodes_keeps_alignment():
    g = events_to_graph(_stream(n=200, duration_us=90_000), (W, H), 1_000_000, 100_000)
    sub = select_nodes(g, g.pix[:, 0] < 100)
    assert sub.num_nodes == int((g.pix[:, 0] < 100).sum())
    assert torch.equal(sub.y, (sub.pix[:, 0] // 50) % 4)
    assert sub.x is None and sub.sequence == g.sequence
    gp = events_to_graph(_stream(n=200, duration_us=90_000), (W, H), 1_000_000, 100_000, use_polarity=True)
    subp = select_nodes(gp, gp.pix[:, 0] < 100)
    assert subp.x.shape == (subp.num_nodes, 1)


def _graph(seed=0, n=3000):
    return events_to_graph(_stream(n=n, duration_us=99_000, seed=seed), (W, H), 1_000_000, 100_000, use_polarity=True)


def test_augment_keeps_labels_aligned_and_positions_consistent():
    aug = EventAugment(AugmentConfig(flip_x_p=1.0, flip_y_p=1.0, scale_p=1.0, scale_strength=0.2,
                                     time_jitter_p=1.0, time_jitter_std=0.05, drop_p=1.0, drop_max_fraction=0.5))
    g = _graph()
    for s in range(5):
        out = aug(g, np.random.default_rng(s))
        assert out.num_nodes < g.num_nodes  # drop (and possibly scale) removed events
        assert out.pos.shape[0] == out.x.shape[0] == out.y.shape[0] == out.pix.shape[0]
        # pos x, y are always the pixel normalised by the sensor size
        torch.testing.assert_close(out.pos[:, 0], out.pix[:, 0].float() / W)
        torch.testing.assert_close(out.pos[:, 1], out.pix[:, 1].float() / H)
        assert float(out.pos.min()) >= 0 and float(out.pos.max()) < 1
    # flips only: a pure pixel map, labels follow their events exactly
    flip = EventAugment(AugmentConfig(flip_x_p=1.0, flip_y_p=0.0, scale_p=0, time_jitter_p=0, drop_p=0))
    out = flip(g, np.random.default_rng(0))
    assert torch.equal(out.pix[:, 0], (W - 1) - g.pix[:, 0]) and torch.equal(out.y, g.y)
    assert torch.equal(out.pos[:, 2], g.pos[:, 2])
    # drop only: the kept events are a subsequence with their own labels and polarities
    drop = EventAugment(AugmentConfig(flip_x_p=0, flip_y_p=0, scale_p=0, time_jitter_p=0, drop_p=1.0, drop_max_fraction=0.5))
    out = drop(g, np.random.default_rng(3))
    assert torch.equal(out.y, (out.pix[:, 0] // 50) % 4)
    assert bool((out.pos[1:, 2] >= out.pos[:-1, 2]).all())  # time order kept
    assert g.num_nodes == 3000  # the input graph was not modified


def test_augment_deterministic_under_seed_and_off_for_eval():
    aug = EventAugment(AugmentConfig())
    g = _graph(1)
    a = aug(g, np.random.default_rng(42))
    b = aug(g, np.random.default_rng(42))
    assert torch.equal(a.pos, b.pos) and torch.equal(a.y, b.y)
    outs = [aug(g, np.random.default_rng(s)).pos for s in range(6)]
    assert any(not torch.equal(outs[0], o) for o in outs[1:])
    assert build_augment({"enabled": False}) is None and build_augment(None) is None
    assert build_augment({"flip_x_p": 0.3}).config.flip_x_p == 0.3
    with pytest.raises(ValueError, match="unknown key"):
        build_augment({"flipx": 0.5})
    with pytest.raises(ValueError, match="flip_x_p"):
        AugmentConfig(flip_x_p=1.5)
