"""The ``data`` section: :class:`DataConfig`, the keys, types, defaults and ranges of
``conf/data/*.yaml`` (and of :class:`gmnn.data.datamodule.EventDataModule`'s signature,
which takes its defaults from here).

The defaults are the paper's window settings on ESD (T = 100 ms, N_max = 10000, batch 4,
graphs of any size, the effective scheme with L = 4, no augmentation); ``esd.yaml`` and
``synthetic.yaml`` both extend this one base and say only what differs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, List, Optional

from omegaconf import MISSING

from gmnn.config.checks import (FRACTION, NONNEG_INT, POS_INT, PROB, STR, check_node, integer, list_of, number, one_of,
                                setting)

SPLITS = ("train", "val", "test", "test_known")  # the data module's splits
SUBSAMPLE = one_of("recent", "uniform")  # which n_max events of a fuller window become nodes
CAMERAS = one_of("left", "right")


@dataclass
class AugmentConfig:
    """Probabilities and strengths of the training augmentations (``data.augment``,
    :class:`gmnn.data.transforms.EventAugment`); built directly, it is on."""

    enabled: bool = True
    flip_x_p: float = setting(0.5, PROB)
    flip_y_p: float = setting(0.5, PROB)
    scale_p: float = setting(0.5, PROB)
    scale_strength: float = setting(0.1, FRACTION)  # factor drawn from [1 - s, 1 + s] about the sensor centre
    time_jitter_p: float = setting(0.5, PROB)
    time_jitter_std: float = setting(0.01, number(0))  # in units of the window length T
    drop_p: float = setting(0.5, PROB)
    drop_max_fraction: float = setting(0.2, FRACTION)

    def __post_init__(self):
        check_node(asdict(self), AugmentConfig, "augment.")

    @classmethod
    def from_mapping(cls, cfg) -> "AugmentConfig":
        """From a config mapping; an unknown key raises naming the nearest one."""
        cfg = dict(cfg or {})
        check_node(cfg, cls, "augment.")
        return cls(**cfg)

    def to_dict(self):
        return asdict(self)


@dataclass
class SyntheticConfig:
    """The generated dataset (``data.synthetic``: the fields of
    :class:`gmnn.data.synthetic.SyntheticDatasetSpec`, null = that spec's default); any
    change regenerates it."""

    n_train: int = setting(640, NONNEG_INT)  # ESD-1 sequences (known objects 1-10): train / val / test_known
    n_test: int = setting(32, NONNEG_INT)  # ESD-2 sequences (unknown objects 11-15)
    duration_s: float = setting(0.1, number(0, lo_open=True))  # one 100 ms window per scene
    seed: int = setting(0, integer())
    n_objects_train: List[int] = setting(factory=lambda: [2, 8], check=list_of(NONNEG_INT, length=2))
    n_objects_test: List[int] = setting(factory=lambda: [2, 5], check=list_of(NONNEG_INT, length=2))
    # the recording conditions cycled through, and the noise; null: the generator's own
    speeds: Optional[List[float]] = setting(None, list_of(number(0, lo_open=True), nonempty=True))
    motions: Optional[List[str]] = setting(None, list_of(STR, nonempty=True))
    lightings: Optional[List[str]] = setting(None, list_of(STR, nonempty=True))
    heights_cm: Optional[List[int]] = setting(None, list_of(POS_INT, nonempty=True))
    noise_hz_good: Optional[List[float]] = setting(None, list_of(number(0), length=2))
    noise_hz_low: Optional[List[float]] = setting(None, list_of(number(0), length=2))
    # generator calibration (docs/synthetic.md); null = the calibrated value (scale 1, shading 0.05)
    contrast: Optional[float] = setting(None, number(0, 2))
    texture: Optional[float] = setting(None, number(0, 2))
    shading: Optional[float] = setting(None, number(0, 2))


@dataclass
class DataConfig:
    """:class:`gmnn.data.datamodule.EventDataModule`'s arguments (docs/data.md)."""

    _target_: str = "gmnn.data.datamodule.EventDataModule"
    _convert_: str = "all"
    source: str = setting("synthetic", STR)  # a registered data source (gmnn.data.sources.SOURCES)
    # esd: the folder holding ESD-1/ and ESD-2/; synthetic: where it is generated. Required:
    # each conf/data/ file sets it (a "???" there could not replace a default: OmegaConf's merge)
    root: Optional[str] = setting(MISSING, STR)
    camera: str = setting("left", CAMERAS)
    window_ms: float = setting(100.0, number(0, lo_open=True))  # T
    stride_ms: Optional[float] = setting(None, number(0, lo_open=True))  # null = T (no overlap); < T: overlapping
    n_max: int = setting(10000, POS_INT)  # events kept per window (graph nodes)
    min_events: int = setting(1, NONNEG_INT)  # sparser windows are skipped; the paper keeps graphs of any size
    subsample: str = setting("recent", SUBSAMPLE)  # recent (paper) | uniform (evenly spaced over T)
    use_polarity: bool = False  # true: node feature x = polarity (+-1), in_channels 1
    val_fraction: float = setting(0.2, FRACTION)  # ESD-1 sequences held out for validation (picks the checkpoint)
    test_known_fraction: float = setting(0.2, FRACTION)  # ESD-1 sequences held out as the known-object test set
    seed: int = setting(0, integer())
    batch_size: int = setting(4, POS_INT)
    eval_batch_size: Optional[int] = setting(None, POS_INT)  # null = batch_size
    num_workers: int = setting(0, NONNEG_INT)
    pin_memory: bool = False
    class_agnostic: bool = False  # true: labels become 0 background / 1 object
    effective_subsets: int = setting(4, POS_INT)  # L of the paper's "effective" scheme (one of L subsets per epoch); 1 = off
    augment: Optional[AugmentConfig] = setting(factory=lambda: AugmentConfig(enabled=False))  # the paper names none
    cache_dir: Optional[str] = setting("${oc.env:GMNN_CACHE,data_cache}", STR)
    cache_workers: int = setting(2, NONNEG_INT)  # processes loading recordings while the cache is built
    synthetic: Optional[SyntheticConfig] = None
    test_splits: Any = setting(factory=lambda: ["test"], check=list_of(one_of(*SPLITS), nonempty=True) | one_of(*SPLITS))
    predict_split: str = setting("test", one_of(*SPLITS))
    progress: bool = True
    # read by the model configs as ${data.num_classes} / ${data.in_channels}; checked against the settings
    num_classes: Optional[int] = setting(16, integer(2))  # 2 when class_agnostic
    in_channels: Optional[int] = setting(0, NONNEG_INT)  # 1 when use_polarity


__all__ = ["DataConfig", "AugmentConfig", "SyntheticConfig", "SPLITS", "SUBSAMPLE"]
