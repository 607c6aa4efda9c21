"""The Lightning data module that serves event graphs to every model variant.

Flow: ``prepare_data`` (synthetic: generate the dataset once) → find the ESD sequences
→ split them (ESD-1 → train / val / test_known by sequence, ESD-2 → test = unknown
objects) →
window each split once into the on-disk cache (:mod:`gmnn.data.cache`) → ``setup``
memory-maps the cached splits into :class:`WindowDataset` s, which build one
:class:`torch_geometric.data.Data` per window on access (augmented for training only).

Splits served: ``train``, ``val`` (held-out ESD-1 sequences that select the checkpoint),
``test_known`` (other held-out ESD-1 sequences: the known-object test set, never used for
selection) and ``test`` (ESD-2, unknown objects). ``test_dataloader`` returns the
splits in ``test_splits`` (default just ``test``; one loader, or a list of loaders).
"""

from __future__ import annotations

import functools
import logging
import os
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

import lightning as L
import numpy as np
import torch
from torch.utils.data import Dataset, Sampler
from torch_geometric.data import Data
from torch_geometric.loader import DataLoader

from gmnn.data import cache as window_cache
from gmnn.data import esd
from gmnn.config.data import DataConfig as D
from gmnn.data.graphs import graph_from_columns, in_channels as graph_in_channels
from gmnn.data.transforms import EventAugment, build_augment
from gmnn.data.sources import source_of
from gmnn.data.validation import check_data_root
from gmnn import processes
from gmnn.plain import to_plain
from gmnn.registry import DATA_MODULES

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test_known", "test")
EMPTY_SPLIT_HINTS = {
    "test": " (is ESD-2 under {root}?)",
    "val": " (data.val_fraction > 0 and at least 2 ESD-1 sequences?)",
    "test_known": " (data.test_known_fraction > 0 and at least 3 ESD-1 sequences?)",
}
ESD_LAYOUT = "<root>/ESD-1/<condition>/events/left.mat (training, known objects) and <root>/ESD-2/<condition>/events/left.mat (testing, unknown objects)"


def _plain(obj):
    """OmegaConf containers → plain Python (so nothing Hydra-specific is kept)."""
    return to_plain(obj, strict=False)


class WindowDataset(Dataset):
    """The windows of one cached split; item ``i`` (or ``(i, epoch)``) is a graph.

    ``augment`` (training only) draws from ``numpy.random.default_rng([seed, epoch, i])``,
    so augmentations are reproducible whatever the worker layout. ``path``: the cache file the
    payload was memory-mapped from; a pickled dataset (a loader worker's copy) then maps that
    file again instead of carrying the payload, which pickling would copy into shared memory.
    """

    def __init__(
        self,
        payload: Mapping[str, Any],
        window_us: int,
        use_polarity: bool = False,
        augment: Optional[EventAugment] = None,
        seed: int = 0,
        name: str = "",
        path: Optional[Path] = None,
    ):
        self.payload = payload
        self.path = None if path is None else Path(path)
        self.window_us = int(window_us)
        self.use_polarity = bool(use_polarity)
        self.augment = augment
        self.seed = int(seed)
        self.name = name
        self.offsets = payload["offsets"]
        # Batch collates dict attributes key by key, so give every window the same keys.
        keys = sorted({k for c in payload["conditions"] for k in c})
        self._conditions = [{k: c.get(k, "") for k in keys} for c in payload["conditions"]]

    def __len__(self) -> int:
        return int(self.offsets.shape[0]) - 1

    def __getstate__(self):
        state = dict(self.__dict__)
        if self.path is not None:
            state.update(payload=None, offsets=None, windows=len(self))
        return state

    def __setstate__(self, state):
        windows = state.pop("windows", None)
        self.__dict__.update(state)
        if self.payload is None:
            self.payload = window_cache.load_payload(self.path)
            self.offsets = self.payload["offsets"]
            if len(self) != windows:
                raise RuntimeError(f"{self.path}: the window cache changed under a loader ({len(self)} windows, "
                                   f"expected {windows}); build the data module again")

    def sequence_index(self, i: int) -> int:
        return int(self.payload["seq"][i])

    def sequence_name(self, i: int) -> str:
        return self.payload["sequences"][self.sequence_index(i)]

    def num_events(self) -> torch.Tensor:
        """Kept events per window (after N_max)."""
        return self.offsets[1:] - self.offsets[:-1]

    def __getitem__(self, key: Union[int, Tuple[int, int]]) -> Data:
        i, epoch = (key if isinstance(key, tuple) else (key, 0))
        i = int(i)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"{self.name or 'WindowDataset'}: index {i} out of range for {len(self)} windows")
        lo, hi = int(self.offsets[i]), int(self.offsets[i + 1])
        p = self.payload
        s = int(p["seq"][i])
        data = graph_from_columns(
            p["x"][lo:hi].numpy(),
            p["y"][lo:hi].numpy(),
            p["t"][lo:hi].numpy(),
            p["p"][lo:hi].numpy(),
            p["label"][lo:hi].numpy(),
            sensor_size=p["sensor_size"][s],
            window_us=self.window_us,
            use_polarity=self.use_polarity,
            meta={
                "sequence": p["sequences"][s],
                "condition": p["condition"][s],
                "conditions": self._conditions[s],
                "window_start_us": int(p["window_start_us"][i]),
                "num_events_total": int(p["num_events_total"][i]),
            },
            instance=p["instance"][lo:hi].numpy(),
        )
        if self.augment is not None:
            data = self.augment(data, np.random.default_rng([self.seed, int(epoch), i]))
        return data


class EpochSubsetSampler(Sampler):
    """Training sampler for the "effective" scheme: the windows are split once (seeded)
    into ``subsets`` disjoint parts and epoch ``e`` visits part ``e mod subsets``,
    shuffled with a seed of its own. ``subsets=1`` is a plain seeded shuffle.

    Yields ``(index, epoch)`` so :class:`WindowDataset` can seed augmentations per
    epoch. Lightning calls :meth:`set_epoch` before each epoch; without it the sampler
    advances by itself after each complete pass. Part 0 is the largest (parts differ by
    at most one window), so a length taken before the first epoch is never too short.
    """

    def __init__(self, n: int, subsets: int = 1, shuffle: bool = True, seed: int = 0):
        subsets = int(subsets)
        if subsets < 1:
            raise ValueError(f"effective_subsets: expected an integer >= 1, got {subsets}")
        if n < subsets:
            raise ValueError(f"effective_subsets={subsets}: the training split has only {n} windows")
        self.n, self.num_subsets, self.shuffle, self.seed = int(n), subsets, bool(shuffle), int(seed)
        order = np.random.default_rng([self.seed, 0x5B]).permutation(self.n) if subsets > 1 else np.arange(self.n)
        self.subsets: List[np.ndarray] = np.array_split(order, subsets)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def subset(self, epoch: Optional[int] = None) -> np.ndarray:
        """Window indices shown in ``epoch`` (default: the current one), unshuffled."""
        return self.subsets[(self.epoch if epoch is None else int(epoch)) % self.num_subsets]

    def __len__(self) -> int:
        return int(len(self.subset()))

    def __iter__(self) -> Iterator[Tuple[int, int]]:
        epoch = self.epoch
        idx = self.subset(epoch)
        if self.shuffle:
            idx = idx[np.random.default_rng([self.seed, epoch]).permutation(len(idx))]
        for i in idx:
            yield int(i), epoch
        if self.epoch == epoch:  # nobody called set_epoch meanwhile: move on
            self.epoch = epoch + 1


@DATA_MODULES.register("events")  # checkpoints may rebuild it from their stored data config
class EventDataModule(L.LightningDataModule):
    """Event graphs for training and evaluation; see ``docs/event_graphs.md``.

    Args: :class:`gmnn.config.data.DataConfig` (their defaults are its). Times are in ms (``window_ms``, ``stride_ms``;
    ``stride_ms=None`` → non-overlapping). ``num_classes`` / ``in_channels`` may be
    passed (the YAML repeats them so model configs can interpolate them); they must
    agree with what the settings give.
    """

    def __init__(
        self,
        source: str = D.source,
        root: Optional[str] = None,  # null: the source's default root (synthetic: $GMNN_DATA/synthetic)
        camera: str = D.camera,
        window_ms: float = D.window_ms,
        stride_ms: Optional[float] = D.stride_ms,
        n_max: int = D.n_max,
        min_events: int = D.min_events,
        subsample: str = D.subsample,
        use_polarity: bool = D.use_polarity,
        val_fraction: float = D.val_fraction,
        test_known_fraction: float = D.test_known_fraction,
        seed: int = D.seed,
        batch_size: int = D.batch_size,
        eval_batch_size: Optional[int] = D.eval_batch_size,
        num_workers: int = D.num_workers,
        pin_memory: bool = D.pin_memory,
        class_agnostic: bool = D.class_agnostic,
        effective_subsets: int = D.effective_subsets,
        augment: Optional[Mapping[str, Any]] = None,  # null: none
        cache_dir: Optional[str] = None,  # null: $GMNN_CACHE (else data_cache)
        cache_workers: int = D.cache_workers,
        synthetic: Optional[Mapping[str, Any]] = None,  # the synthetic source's generator settings
        test_splits: Sequence[str] = ("test",),
        predict_split: str = D.predict_split,
        progress: bool = D.progress,
        num_classes: Optional[int] = None,
        in_channels: Optional[int] = None,
    ):
        super().__init__()
        self.data_source = source_of(source)  # a registered source (gmnn.data.sources)
        self.source = str(source)
        if camera not in esd.CAMERAS:
            raise ValueError(f"data.camera: expected one of {esd.CAMERAS}, got {camera!r}")
        self.camera = str(camera)
        self.window_us = int(round(float(window_ms) * 1000))
        self.stride_us = self.window_us if stride_ms is None else int(round(float(stride_ms) * 1000))
        if self.window_us <= 0:
            raise ValueError(f"data.window_ms: expected > 0, got {window_ms}")
        if self.stride_us <= 0:
            raise ValueError(f"data.stride_ms: expected > 0 (or null for stride = window), got {stride_ms}")
        try:
            self.settings = window_cache.WindowSettings(self.window_us, self.stride_us, int(n_max), int(min_events), str(subsample))
        except ValueError as exc:
            raise ValueError(f"data.{exc}") from None
        self.use_polarity = bool(use_polarity)
        esd.check_split_fractions(val_fraction, test_known_fraction, prefix="data.")
        self.val_fraction = float(val_fraction)
        self.test_known_fraction = float(test_known_fraction)
        self.seed = int(seed)
        for name, v in (("batch_size", batch_size), ("effective_subsets", effective_subsets)):
            if int(v) < 1:
                raise ValueError(f"data.{name}: expected an integer >= 1, got {v}")
        if int(num_workers) < 0:
            raise ValueError(f"data.num_workers: expected >= 0, got {num_workers}")
        self.batch_size = int(batch_size)
        self.eval_batch_size = int(eval_batch_size or batch_size)
        self.num_workers = int(num_workers)
        self.pin_memory = bool(pin_memory)
        self.class_agnostic = bool(class_agnostic)
        self.effective_subsets = int(effective_subsets)
        self.augment_cfg = _plain(augment)
        self.augment = build_augment(self.augment_cfg)  # validates the keys now, not mid-training
        self.cache_workers = int(cache_workers)
        self.synthetic_cfg = dict(_plain(synthetic) or {})
        self.test_splits = [str(s) for s in ([test_splits] if isinstance(test_splits, str) else _plain(test_splits))]
        for s in self.test_splits + [str(predict_split)]:
            if s not in ("train", "val", "test", "test_known"):
                raise ValueError(f"data.test_splits / predict_split: unknown split {s!r}; known: train, val, test, test_known")
        self.predict_split = str(predict_split)
        self.progress = bool(progress)

        if self.data_source.reads_root:
            self.root = self._check_esd_root(self.data_source.root_or_default(root), self.camera)
        else:
            self.root = self.data_source.root_or_default(root)
        self.cache_dir = Path(cache_dir).expanduser() if cache_dir else Path(os.environ.get("GMNN_CACHE", "data_cache"))

        if num_classes is not None and int(num_classes) != self.num_classes:
            raise ValueError(
                f"data.num_classes={num_classes} disagrees with class_agnostic={self.class_agnostic}, "
                f"which gives {self.num_classes} classes; set data.num_classes={self.num_classes}"
            )
        if in_channels is not None and int(in_channels) != self.in_channels:
            raise ValueError(f"data.in_channels={in_channels} disagrees with use_polarity={self.use_polarity}, "
                             f"which gives {self.in_channels} node-feature channels; set data.in_channels={self.in_channels}")

        self.cache_status: Dict[str, str] = {}
        self.cache_paths: Dict[str, Path] = {}
        self.datasets: Dict[str, WindowDataset] = {}
        self._train_sampler: Optional[EpochSubsetSampler] = None

    # ---- what the model configs interpolate -------------------------------------
    @property
    def num_classes(self) -> int:
        return 2 if self.class_agnostic else int(esd.NUM_CLASSES)

    @property
    def in_channels(self) -> int:
        return graph_in_channels(self.use_polarity)

    # ---- data discovery and cache ------------------------------------------------
    @staticmethod
    def _check_esd_root(root, camera: str = "left") -> Path:
        path = check_data_root(root, ESD_LAYOUT)
        try:
            found = esd.find_sequences(path, camera=camera)
        except (FileNotFoundError, ValueError) as err:  # its message names the root and the layout
            raise FileNotFoundError(f"data.root: {err}") from err
        if not found:
            raise FileNotFoundError(f"data.root={path}: no sequences found; expected {ESD_LAYOUT}")
        return path

    def _synthetic_spec(self):
        from gmnn.data import synthetic

        try:
            # null: the spec's own default (a composed data.synthetic lists every field)
            return synthetic.SyntheticDatasetSpec(**{k: v for k, v in self.synthetic_cfg.items() if v is not None})
        except TypeError as err:
            raise ValueError(f"data.synthetic: {err} (fields of SyntheticDatasetSpec: "
                             f"{sorted(f for f in synthetic.SyntheticDatasetSpec.__dataclass_fields__)})") from err

    def _dataset_root(self) -> Path:
        if self.data_source.generate is not None:
            return self.data_source.generate(self.root, self._synthetic_spec(), self.progress, self.cache_workers)
        return self.root

    def _plan(self) -> Dict[str, Tuple[str, list]]:
        """Per split: (cache key, its sequences)."""
        root = self._dataset_root()
        sequences = esd.find_sequences(root, camera=self.camera)
        if not sequences:
            raise FileNotFoundError(f"{root}: no sequences found; expected {ESD_LAYOUT}")
        splits = esd.make_splits(sequences, val_fraction=self.val_fraction, seed=self.seed,
                                 test_known_fraction=self.test_known_fraction)
        spec = self._synthetic_spec() if self.data_source.generate is not None else None
        common = {
            "source": self.source,
            "camera": self.camera,
            "window": asdict(self.settings),
            "class_agnostic": self.class_agnostic,
            "class_offset": int(esd.ESD2_CLASS_OFFSET),
            "num_classes": int(esd.NUM_CLASSES),
            "synthetic": asdict(spec) if spec is not None and is_dataclass(spec) else None,
        }
        plan = {}
        for split in SPLITS:
            infos = sorted(splits.get(split, []), key=lambda s: str(s.path))
            key = window_cache.cache_key({**common, "split": split}, [s.path for s in infos])
            plan[split] = (key, infos)
        return plan

    @staticmethod
    def _name(info) -> Dict[str, Any]:
        # keep the recording factors only: the folder name, its raw tokens and the
        # leftovers are per-sequence strings already carried by ``condition``
        factors = {k: v for k, v in dict(info.conditions or {}).items()
                   if k not in ("name", "unknown_tokens") and not k.endswith("_token")}
        return {"sequence": f"{info.part}/{info.condition}", "condition": info.condition, "conditions": factors}

    def _ensure_cache(self) -> None:
        load_fn = functools.partial(esd.load_info, class_agnostic=self.class_agnostic)
        for split, (key, infos) in self._plan().items():
            build = functools.partial(
                window_cache.build_payload, infos, load_fn, [self._name(i) for i in infos], self.settings,
                workers=self.cache_workers, progress=self.progress, desc=f"windowing {split}",
            )
            path, status = window_cache.get_or_build(self.cache_dir, split, key, build)
            self.cache_paths[split], self.cache_status[split] = path, status

    def prepare_data(self) -> None:
        """Generate the synthetic data if needed and build the window cache (once)."""
        self._ensure_cache()

    def setup(self, stage: Optional[str] = None) -> None:
        """Memory-map the cached splits (building any that are missing)."""
        if self.datasets:
            return
        if not self.cache_paths or not all(p.is_file() for p in self.cache_paths.values()):
            self._ensure_cache()
        for split in SPLITS:
            payload = window_cache.load_payload(self.cache_paths[split])
            self.datasets[split] = WindowDataset(
                payload, self.window_us, self.use_polarity,
                augment=self.augment if split == "train" else None, seed=self.seed, name=split,
                path=self.cache_paths[split],
            )
        for split in SPLITS:
            p = self.datasets[split].payload
            log.info("data %s: %d windows from %d sequences, %d windows skipped (< %d events) [cache %s]",
                     split, len(self.datasets[split]), len(p["sequences"]), p["skipped"],
                     self.settings.min_events, self.cache_status.get(split, "loaded"))
        if len(self.datasets["train"]) == 0:
            raise ValueError("data: the training split has no windows (check data.root, data.min_events, "
                             "data.val_fraction, data.test_known_fraction)")

    # ---- loaders -----------------------------------------------------------------
    def training_sensor_size(self) -> Optional[List[int]]:
        """The (W, H) of the training split's sequences when they share one (checkpoints
        store it so that prediction can check recordings against it), else None."""
        ds = self.datasets.get("train") if self.datasets else None
        if ds is None or not len(ds):
            return None
        sizes = {tuple(int(v) for v in s) for s in ds.payload["sensor_size"]}
        return list(sizes.pop()) if len(sizes) == 1 else None

    def class_histogram(self, split: str = "train") -> torch.Tensor:
        """[num_classes] labelled events per class in a split's kept windows (from its cache)."""
        h = self.dataset(split).payload["label_hist"]
        return torch.cat([h, h.new_zeros(max(0, self.num_classes - h.numel()))])

    def dataset(self, split: str) -> WindowDataset:
        if not self.datasets:
            raise RuntimeError("EventDataModule: call setup() first")
        if split not in self.datasets:
            raise ValueError(f"split {split!r}: known splits {sorted(self.datasets)}")
        return self.datasets[split]

    def _loader(self, dataset, batch_size, sampler=None, generator=None) -> DataLoader:
        return DataLoader(
            dataset,
            batch_size=batch_size,
            shuffle=False,
            sampler=sampler,
            num_workers=self.num_workers,
            # never fork: torch's thread pools may run here (gmnn/processes.py), as for the other pools
            multiprocessing_context=processes.pool_context() if self.num_workers > 0 else None,
            persistent_workers=self.num_workers > 0,
            pin_memory=self.pin_memory,
            generator=generator,
        )

    @property
    def train_sampler(self) -> EpochSubsetSampler:
        if self._train_sampler is None:
            self._train_sampler = EpochSubsetSampler(
                len(self.dataset("train")), self.effective_subsets, shuffle=True, seed=self.seed
            )
        return self._train_sampler

    def train_dataloader(self) -> DataLoader:
        gen = torch.Generator().manual_seed(self.seed)  # seeds worker base seeds
        return self._loader(self.dataset("train"), self.batch_size, sampler=self.train_sampler, generator=gen)

    def dataloader(self, split: str) -> DataLoader:
        """An unshuffled, unaugmented loader over ``split`` (train, val, test, test_known)."""
        ds = self.dataset(split)
        if ds.augment is not None:  # evaluation over the training windows: no augmentation
            ds = WindowDataset(ds.payload, ds.window_us, ds.use_polarity, None, ds.seed, ds.name, ds.path)
        if len(ds) == 0:
            hint = EMPTY_SPLIT_HINTS.get(split, "").format(root=self.root)
            raise ValueError(f"data: split {split!r} has no windows{hint}")
        return self._loader(ds, self.eval_batch_size)

    def val_dataloader(self) -> DataLoader:
        return self.dataloader("val")

    def test_dataloader(self):
        loaders = [self.dataloader(s) for s in self.test_splits]
        return loaders[0] if len(loaders) == 1 else loaders

    def predict_dataloader(self) -> DataLoader:
        return self.dataloader(self.predict_split)

    # ---- reporting ---------------------------------------------------------------
    def dataset_summary(self) -> Dict[str, Dict[str, Any]]:
        """Per split: windows, sequences, events per window (kept mean / max, and before
        N_max), windows cut by N_max, skipped windows, class histogram, unlabelled events,
        ground-truth object segments (distinct window-instance pairs: the things of
        panoptic quality)."""
        out = {}
        for split in SPLITS:
            ds = self.dataset(split)
            p = ds.payload
            kept = ds.num_events().to(torch.float64)
            total = p["num_events_total"].to(torch.float64)
            out[split] = {
                "windows": len(ds),
                "sequences": len(p["sequences"]),
                "events_per_window_mean": float(kept.mean()) if len(ds) else 0.0,
                "events_per_window_max": int(kept.max()) if len(ds) else 0,
                "events_before_nmax_mean": float(total.mean()) if len(ds) else 0.0,
                "windows_cut_by_nmax": int((p["num_events_total"] > self.settings.n_max).sum()),
                "skipped_windows": int(p["skipped"]),
                "class_histogram": [int(v) for v in p["label_hist"].tolist()],
                "unlabelled_events": int(p["unlabelled_events"]),
                "instance_segments": int(p.get("instance_segments", 0)),
            }
        return out
