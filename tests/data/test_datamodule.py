"""EventDataModule on a tiny hand-written ESD tree: splits, cache, effective scheme, errors."""

import os
from pathlib import Path

import numpy as np
import pytest
import torch
from torch_geometric.data import Batch

from gmnn.data import cache as window_cache
from gmnn.data.datamodule import EpochSubsetSampler, EventDataModule
from gmnn.data.esd import write_esd_mat
from gmnn.data.events import EventStream, make_events

REPO = Path(__file__).resolve().parents[2]
T0_NS = 1_600_000_000_000_000_000  # ROS-clock timestamps, as real ESD, so the unit detection is unambiguous
KNOWN = ["2_obj_1speed_linear_goodlight_082height", "3_obj_2speed_rotate_lowlight_062height",
         "4_obj_3speed_linearrotate_goodlight_062height", "5_obj_1speed_linear_lowlight_082height",
         "2_obj_2speed_linear_goodlight_062height", "3_obj_1speed_rotate_goodlight_082height"]
UNKNOWN = ["2_obj_1speed_linear_goodlight_082height", "3_obj_3speed_rotate_lowlight_082height"]
DENSE_PER_WINDOW = 400
DENSE_WINDOWS = 3  # per sequence; a 4th, sparse window (5 events) must be skipped


def _sequence(seed, object_ids):
    """DENSE_WINDOWS dense 100 ms windows then one sparse one; label = object of the pixel column."""
    rng = np.random.default_rng(seed)
    n = DENSE_PER_WINDOW * DENSE_WINDOWS
    t = np.sort(rng.integers(0, 100_000 * DENSE_WINDOWS, n))
    t[0] = 0
    t = np.concatenate([t, np.sort(rng.integers(300_000, 400_000, 5))])
    x = rng.integers(0, 346, t.size)
    y = rng.integers(0, 260, t.size)
    band = x // 70  # 5 columns of pixels: 0 is background, 1..4 objects
    label = np.where(band == 0, 0, np.asarray(object_ids)[(band - 1) % len(object_ids)])
    return EventStream(make_events(x, y, t, rng.integers(0, 2, t.size), label))


def _write_tree(root: Path):
    for i, cond in enumerate(KNOWN):
        write_esd_mat(root / "ESD-1" / cond / "events" / "left.mat", _sequence(i, [1 + i, 6 + i % 5]), t0_ns=T0_NS)
    for i, cond in enumerate(UNKNOWN):
        write_esd_mat(root / "ESD-2" / cond / "events" / "left.mat", _sequence(100 + i, [1 + i, 3 + i]), t0_ns=T0_NS)
    return root


@pytest.fixture(scope="module")
def esd_root(tmp_path_factory):
    return _write_tree(tmp_path_factory.mktemp("esd"))


def _dm(root, cache_dir, **kw):
    args = dict(source="esd", root=str(root), cache_dir=str(cache_dir), n_max=300, min_events=50,
                batch_size=2, progress=False, augment=None, val_fraction=0.34, test_known_fraction=0.17)
    args.update(kw)
    return EventDataModule(**args)


@pytest.fixture(scope="module")
def ready(esd_root, tmp_path_factory):
    cache_dir = tmp_path_factory.mktemp("cache")
    dm = _dm(esd_root, cache_dir)
    dm.prepare_data()
    dm.setup("fit")
    return dm, cache_dir


SPLITS = ("train", "val", "test_known", "test")


def _sequences(dm):
    return {s: {dm.dataset(s).sequence_name(i) for i in range(len(dm.dataset(s)))} for s in SPLITS}


def test_splits_by_sequence_and_unknown_test_labels(ready):
    dm, _ = ready
    seqs = _sequences(dm)
    # no sequence (hence no window) in two splits
    assert all(not (seqs[a] & seqs[b]) for i, a in enumerate(SPLITS) for b in SPLITS[i + 1:])
    assert [len(seqs[s]) for s in SPLITS] == [3, 2, 1, 2]
    assert seqs["train"] | seqs["val"] | seqs["test_known"] == {f"ESD-1/{c}" for c in KNOWN}
    assert all(s.startswith("ESD-2/") for s in seqs["test"])
    assert dm.dataset("test_known") is not dm.dataset("val")
    test_labels = torch.unique(dm.dataset("test").payload["label"]).tolist()
    assert set(test_labels) <= {0, *range(11, 16)} and any(v >= 11 for v in test_labels)
    train_labels = torch.unique(dm.dataset("train").payload["label"]).tolist()
    assert set(train_labels) <= set(range(0, 11))
    assert dm.num_classes == 16 and dm.in_channels == 0


def test_splits_are_deterministic_by_seed(ready, esd_root, tmp_path):
    dm, cache_dir = ready
    again = _dm(esd_root, cache_dir)
    again.setup()
    assert _sequences(again) == _sequences(dm)
    others = []
    for seed in (1, 2, 3):
        other = _dm(esd_root, tmp_path / "cache", seed=seed)
        other.setup()
        seqs = _sequences(other)
        assert all(not (seqs[a] & seqs[b]) for i, a in enumerate(SPLITS) for b in SPLITS[i + 1:])
        others.append(seqs)
    assert any(o != _sequences(dm) for o in others)  # the seed changes the assignment
    with pytest.raises(ValueError, match=r"data\.test_known_fraction"):
        _dm(esd_root, tmp_path / "cache", test_known_fraction=1.0)
    with pytest.raises(ValueError, match=r"data\.val_fraction \+ data\.test_known_fraction"):
        _dm(esd_root, tmp_path / "cache", val_fraction=0.6, test_known_fraction=0.4)


def test_without_test_known_the_split_is_empty_and_the_report_leaves_it_out(esd_root, tmp_path):
    from gmnn.evaluation.evaluate import _loader

    dm = _dm(esd_root, tmp_path / "cache", test_known_fraction=0.0)
    dm.setup()
    assert len(dm.dataset("test_known")) == 0 and dm.dataset_summary()["train"]["sequences"] == 4
    with pytest.raises(ValueError, match=r"'test_known' has no windows \(data\.test_known_fraction > 0"):
        dm.dataloader("test_known")
    assert _loader(dm, "known") is None and _loader(dm, "val") is not None


def test_class_histogram_counts_every_kept_training_event(ready):
    dm, _ = ready
    ds = dm.dataset("train")
    counts = torch.zeros(dm.num_classes, dtype=torch.long)
    for i in range(len(ds)):
        counts += torch.bincount(ds[i].y[ds[i].y >= 0], minlength=dm.num_classes)
    hist = dm.class_histogram("train")
    assert hist.shape == (16,) and torch.equal(hist, counts) and int(hist[11:].sum()) == 0
    assert int(dm.class_histogram("test")[11:].sum()) > 0  # the unknown objects' ids
    with pytest.raises(ValueError, match="split 'nope'"):
        dm.class_histogram("nope")


def test_windows_carry_the_instance_ids_of_their_events(ready):
    dm, _ = ready
    ds = dm.dataset("test")
    p = ds.payload
    for i in range(len(ds)):
        g = ds[i]
        lo, hi = int(ds.offsets[i]), int(ds.offsets[i + 1])
        assert torch.equal(g.instance, p["instance"][lo:hi].long())
        # ESD without event_instance: instance = the raw object id (ESD-2: label minus its offset)
        assert torch.equal(g.instance, torch.where(g.y > 0, g.y - 10, torch.zeros_like(g.y)))
    batch = Batch.from_data_list([ds[0], ds[1]])
    assert torch.equal(batch.instance, torch.cat([ds[0].instance, ds[1].instance]))
    assert batch.instance.shape == batch.y.shape
    # one segment per (window, object): here every object is seen in every window
    summary = dm.dataset_summary()["test"]
    assert summary["instance_segments"] == sum(len(set(ds[i].instance.tolist()) - {0}) for i in range(len(ds)))
    assert summary["instance_segments"] == 2 * len(ds)


def test_windows_nmax_skips_and_summary(ready):
    dm, _ = ready
    summary = dm.dataset_summary()
    for split, n_seq in (("train", 3), ("val", 2), ("test_known", 1), ("test", 2)):
        s = summary[split]
        assert s["windows"] == DENSE_WINDOWS * n_seq  # the sparse tail window of each sequence is gone
        assert s["skipped_windows"] == n_seq
        assert s["events_per_window_max"] == 300 and s["windows_cut_by_nmax"] == s["windows"]
        assert s["events_before_nmax_mean"] > 300
        assert sum(s["class_histogram"]) == s["windows"] * 300
    g = dm.dataset("val")[0]
    assert g.num_nodes == 300 and int(g.num_events_total) > 300
    assert float(g.pos.min()) >= 0 and float(g.pos.max()) < 1
    # labels still follow the pixel column after windowing and trimming
    band = g.pix[:, 0] // 70
    assert torch.all((g.y == 0) == (band == 0))


def test_loaders_batch_graphs_and_eval_is_not_augmented(ready, esd_root):
    dm, cache_dir = ready
    batch = next(iter(dm.val_dataloader()))
    assert isinstance(batch, Batch) and batch.num_graphs == 2
    assert len(batch.sequence) == 2 and batch.window_start_us.shape == (2,) and batch.pix.shape == (600, 2)
    assert set(batch.conditions) >= {"lighting", "motion", "n_objects"} and "name" not in batch.conditions
    assert batch.conditions["lighting"] == [dm.dataset("val")[i].conditions["lighting"] for i in range(2)]
    # training with augmentation: differs from the raw window, reproducible per (seed, epoch, window)
    aug = _dm(esd_root, cache_dir, augment={"drop_p": 1.0, "drop_max_fraction": 0.5})
    aug.setup("fit")
    raw = aug.dataset("train")[(0, 0)]
    base = dm.dataset("train")[0]
    assert raw.num_nodes < base.num_nodes
    assert torch.equal(raw.pos, aug.dataset("train")[(0, 0)].pos)
    assert aug.dataset("val").augment is None and aug.dataloader("train").dataset.augment is None
    v1 = next(iter(aug.val_dataloader()))
    v2 = next(iter(aug.val_dataloader()))
    assert torch.equal(v1.pos, v2.pos) and v1.num_nodes == 600


def test_a_pickled_window_dataset_maps_its_cache_again_instead_of_carrying_it(ready):
    import pickle

    from gmnn.data.datamodule import WindowDataset

    dm, _ = ready
    ds = dm.dataset("train")
    assert ds.path == dm.cache_paths["train"]
    in_memory = WindowDataset(ds.payload, ds.window_us, ds.use_polarity, ds.augment, ds.seed, ds.name)
    blob = pickle.dumps(ds)
    assert len(blob) * 4 < len(pickle.dumps(in_memory))      # the payload stayed behind
    back = pickle.loads(blob)
    assert back.payload is not ds.payload and len(back) == len(ds) > 0
    for i in range(len(ds)):
        a, b = ds[i], back[i]
        assert torch.equal(a.pos, b.pos) and torch.equal(a.y, b.y)


def test_loader_workers_start_with_forkserver_and_serve_the_same_batches(ready, esd_root):
    from gmnn.processes import START_METHOD

    dm, cache_dir = ready
    assert dm.dataloader("val").multiprocessing_context is None       # no workers: the main process
    workers = _dm(esd_root, cache_dir, num_workers=1)
    workers.setup("fit")
    loader = workers.dataloader("val")
    assert loader.multiprocessing_context.get_start_method() == START_METHOD != "fork"
    got, want = list(loader), list(dm.dataloader("val"))
    assert len(got) == len(want) > 0
    for a, b in zip(got, want):
        assert torch.equal(a.pos, b.pos) and torch.equal(a.y, b.y) and torch.equal(a.batch, b.batch)


def test_cache_reused_when_unchanged_and_rebuilt_on_changes(ready, esd_root, tmp_path):
    dm, cache_dir = ready
    mtimes = {s: p.stat().st_mtime_ns for s, p in dm.cache_paths.items()}
    before = window_cache.BUILD_COUNT
    again = _dm(esd_root, cache_dir)
    again.prepare_data()
    assert again.cache_status == {"train": "reused", "val": "reused", "test_known": "reused", "test": "reused"}
    assert window_cache.BUILD_COUNT == before
    assert {s: p.stat().st_mtime_ns for s, p in again.cache_paths.items()} == mtimes
    # a windowing setting changes every split
    other = _dm(esd_root, cache_dir, n_max=200)
    other.prepare_data()
    assert set(other.cache_status.values()) == {"built"} and window_cache.BUILD_COUNT == before + 4
    # the train/val/test_known assignment changes those splits, not the test split
    other = _dm(esd_root, cache_dir, seed=7)
    other.prepare_data()
    assert other.cache_status["test"] == "reused"
    # no temporary files are left behind
    assert not [p for p in Path(cache_dir).iterdir() if p.name.startswith(".")]


def test_cache_rebuilt_when_an_input_file_changes(tmp_path):
    root = _write_tree(tmp_path / "esd")
    dm = _dm(root, tmp_path / "cache")
    dm.prepare_data()
    f = root / "ESD-2" / UNKNOWN[0] / "events" / "left.mat"
    st = f.stat()
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    dm2 = _dm(root, tmp_path / "cache", cache_workers=2)  # rebuilt by a process pool
    dm2.prepare_data()
    assert dm2.cache_status["test"] == "built" and dm2.cache_status["train"] == "reused"
    dm.setup()
    dm2.setup()
    a, b = dm.dataset("test").payload, dm2.dataset("test").payload
    assert a["sequences"] == b["sequences"]
    for k in ("x", "t", "label", "offsets", "window_start_us"):
        assert torch.equal(a[k], b[k])


def test_effective_subsets_cycle_through_disjoint_parts():
    s = EpochSubsetSampler(10, subsets=3, seed=0)
    parts = [set(s.subset(e)) for e in range(3)]
    assert sum(len(p) for p in parts) == 10 and set().union(*parts) == set(range(10))
    assert all(not (parts[i] & parts[j]) for i in range(3) for j in range(i + 1, 3))
    assert len(parts[0]) == max(len(p) for p in parts)
    seen = []
    for e in range(6):
        s.set_epoch(e)
        items = list(s)
        got = [i for i, _ in items]
        assert all(ep == e for _, ep in items)  # the epoch travels with the index, for augmentation seeds
        assert set(got) == parts[e % 3] and len(got) == len(parts[e % 3])
        seen.append(got)
    assert seen[0] != seen[3] or len(seen[0]) < 2  # same part, reshuffled per epoch
    # without set_epoch it advances by itself after a full pass
    s2 = EpochSubsetSampler(10, subsets=3, seed=0)
    assert [set(i for i, _ in s2) for _ in range(3)] == parts
    with pytest.raises(ValueError, match="effective_subsets"):
        EpochSubsetSampler(2, subsets=3)


def test_effective_subsets_under_lightning(ready, esd_root):
    import lightning as L

    _, cache_dir = ready
    dm = _dm(esd_root, cache_dir, effective_subsets=3, batch_size=1)

    class Recorder(L.LightningModule):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(1))
            self.seen = {}

        def training_step(self, batch, _i):
            key = (batch.sequence[0], int(batch.window_start_us[0]))
            self.seen.setdefault(self.current_epoch, []).append(key)
            return (self.w * batch.pos.sum()).sum()

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.0)

    model = Recorder()
    trainer = L.Trainer(max_epochs=4, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, limit_val_batches=0, num_sanity_val_steps=0)
    trainer.fit(model, datamodule=dm)
    ds = dm.dataset("train")
    keys = [(ds.sequence_name(i), int(ds.payload["window_start_us"][i])) for i in range(len(ds))]
    sampler = dm.train_sampler
    for epoch in range(4):
        assert sorted(model.seen[epoch]) == sorted(keys[i] for i in sampler.subset(epoch))
    assert set(model.seen[0]).isdisjoint(model.seen[1]) and sorted(model.seen[0]) == sorted(model.seen[3])


def test_missing_or_empty_esd_root_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope.*ESD-1/<condition>/events/left\.mat"):
        EventDataModule(source="esd", root=str(tmp_path / "nope"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"empty.*ESD-1"):
        EventDataModule(source="esd", root=str(tmp_path / "empty"))
    (tmp_path / "other" / "stuff").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match=r"other.*no sequences"):
        EventDataModule(source="esd", root=str(tmp_path / "other"))
    with pytest.raises(ValueError, match="data.root is required"):
        EventDataModule(source="esd", root=None)
    with pytest.raises(ValueError, match="data.source"):
        EventDataModule(source="kitti")


def test_class_agnostic_and_num_classes_check(esd_root, tmp_path):
    dm = _dm(esd_root, tmp_path / "cache", class_agnostic=True, num_classes=2)
    assert dm.num_classes == 2
    dm.setup()
    assert set(torch.unique(dm.dataset("test").payload["label"]).tolist()) <= {0, 1}
    # the objects stay apart as instances (ESD's ids 1..) when their classes collapse to 1
    g = dm.dataset("test")[0]
    assert set(torch.unique(g.y).tolist()) == {0, 1} and len(set(torch.unique(g.instance).tolist()) - {0}) >= 2
    with pytest.raises(ValueError, match="num_classes=2"):
        _dm(esd_root, tmp_path / "cache", class_agnostic=True, num_classes=16)
    with pytest.raises(ValueError, match="in_channels=1"):
        _dm(esd_root, tmp_path / "cache", use_polarity=True, in_channels=0)
    assert _dm(esd_root, tmp_path / "cache", use_polarity=True, in_channels=1).in_channels == 1
    with pytest.raises(ValueError, match="augment"):
        _dm(esd_root, tmp_path / "cache", augment={"flip": 0.5})


def test_esd_yaml_instantiates_and_requires_root(esd_root, tmp_path):
    from hydra.utils import instantiate
    from omegaconf.errors import MissingMandatoryValue

    from gmnn.training.config import compose

    cfg = compose("train", ["data=esd", "output_dir=x"]).data  # esd.yaml over the data base (DataConfig)
    assert cfg.window_ms == 100 and cfg.n_max == 10000 and cfg.batch_size == 4 and cfg.num_classes == 16
    with pytest.raises(MissingMandatoryValue):
        instantiate(cfg)
    cfg.root = str(esd_root)
    cfg.cache_dir = str(tmp_path / "cache")
    dm = instantiate(cfg)
    assert isinstance(dm, EventDataModule) and dm.window_us == 100_000 and dm.settings.n_max == 10000
    assert dm.num_workers == cfg.num_workers
    # the paper's data settings: no augmentation, graphs of any size, the effective scheme
    assert dm.augment is None and dm.settings.min_events <= 1 and dm.effective_subsets == 4
    assert (dm.val_fraction, dm.test_known_fraction) == (0.2, 0.2)


# ------------------------------------------------------------------ the synthetic default
TINY_SPEC = dict(n_train=3, n_test=2, duration_s=0.25, speeds=[0.15], motions=["linear"],
                 n_objects_train=[2, 3], n_objects_test=[2, 2])


def test_synthetic_yaml_generates_windows_and_caches(tmp_path):
    from hydra.utils import instantiate

    from gmnn.training.config import compose

    from gmnn.config.data import SyntheticConfig

    cfg = compose("train", ["data=synthetic", "output_dir=x"]).data  # synthetic.yaml over the data base
    assert cfg.source == "synthetic" and cfg.window_ms == 100 and cfg.batch_size == 4
    cfg.root, cfg.cache_dir, cfg.progress, cfg.cache_workers = str(tmp_path / "syn"), str(tmp_path / "c"), False, 0
    cfg.synthetic = SyntheticConfig(**{**TINY_SPEC, "n_train": 4})  # a typed node takes its dataclass
    cfg.val_fraction, cfg.test_known_fraction = 0.25, 0.25
    dm = instantiate(cfg)
    dm.prepare_data()
    dm.setup("fit")
    assert (tmp_path / "syn" / "ESD-1").is_dir() and (tmp_path / "syn" / "ESD-2").is_dir()
    s = dm.dataset_summary()
    assert [s[k]["sequences"] for k in ("train", "val", "test_known", "test")] == [2, 1, 1, 2]
    assert all(s[k]["windows"] > 0 for k in s) and s["train"]["events_per_window_max"] <= cfg.n_max
    test_labels = set(torch.unique(dm.dataset("test").payload["label"]).tolist())
    assert test_labels <= {0, *range(11, 16)} and test_labels & set(range(11, 16))
    assert set(torch.unique(dm.dataset("train").payload["label"]).tolist()) <= set(range(11))
    batch = next(iter(dm.train_dataloader()))
    assert batch.num_graphs == min(4, s["train"]["windows"]) and batch.y.min() >= -1 and batch.y.max() < 16
    # unchanged -> reused; another synthetic spec -> regenerated and rebuilt
    again = instantiate(cfg)
    again.prepare_data()
    assert set(again.cache_status.values()) == {"reused"}
    cfg.synthetic = SyntheticConfig(**{**TINY_SPEC, "n_train": 4, "seed": 1})
    other = instantiate(cfg)
    other.prepare_data()
    assert set(other.cache_status.values()) == {"built"}


def test_overlapping_stride_serves_more_windows(ready, esd_root, tmp_path):
    dm, _ = ready
    half = _dm(esd_root, tmp_path / "cache", stride_ms=50)
    half.setup()
    starts = half.dataset("val").payload["window_start_us"]
    seqs = half.dataset("val").payload["seq"]
    steps = {int(b - a) for a, b, s, t in zip(starts[:-1], starts[1:], seqs[:-1], seqs[1:]) if s == t}
    assert 50_000 in steps
    assert len(half.dataset("val")) > 1.5 * len(dm.dataset("val"))


def test_uniform_subsample_spans_the_window_and_is_cached_apart(ready, esd_root, tmp_path):
    dm, _ = ready
    uni = _dm(esd_root, tmp_path / "cache", subsample="uniform")
    uni.setup()
    g_recent, g_uni = dm.dataset("val")[0], uni.dataset("val")[0]
    assert g_uni.num_nodes == g_recent.num_nodes == 300
    assert int(g_uni.num_events_total) == int(g_recent.num_events_total) > 300
    # the most recent 300 of ~400 events start late in the window; evenly spaced ones start near its start
    assert float(g_recent.pos[:, 2].min()) > 0.1 and float(g_uni.pos[:, 2].min()) < 0.05
    assert float(g_uni.pos[:, 2].max()) == float(g_recent.pos[:, 2].max())  # both end at the latest event
    with pytest.raises(ValueError, match=r"data\.subsample: expected one of"):
        _dm(esd_root, tmp_path / "cache", subsample="first")
