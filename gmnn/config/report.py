"""The ``report`` section (:class:`ReportConfig`) of ``train`` and ``eval``, and the
``metrics`` section of ``train`` (:class:`MetricsConfig`): what the evaluation scores
and draws (docs/evaluation.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional

from gmnn.config.checks import NONNEG_INT, POS_INT, STR, list_of, number, one_of, setting

REPORT_SPLITS = ("val", "known", "unknown")  # val = the validation split, known = test_known, unknown = test
BOUNDARY_PX = 2.0  # an FP is "on a boundary" within this distance (px) of a ground-truth object's contour
BOUNDARY_CLOSE_PX = 3.0  # an object's filled mask: closing of its events' pixels with this disc, then hole filling


MATCHING = ("none", "hungarian")  # gmnn.metrics.match_objects: class ids as they are, or matched per window
MATCHED = one_of(*MATCHING)


@dataclass
class MatchingConfig:
    """Per split, ``none`` (class ids as they are) or ``hungarian`` (per window, predicted
    object labels matched one-to-one to the ground-truth objects first: unknown objects were
    never seen in training, so their class ids cannot be predicted)."""

    val: str = setting("none", MATCHED)
    known: str = setting("none", MATCHED)
    unknown: str = setting("hungarian", MATCHED)


@dataclass
class TimingConfig:
    enabled: bool = True
    num_graphs: int = setting(40, POS_INT)  # the paper times 40 graphs
    batch_size: int = setting(40, POS_INT)
    repeats: int = setting(1, POS_INT)
    warmup: int = setting(1, NONNEG_INT)


@dataclass
class PlotsConfig:
    enabled: bool = True
    num_windows: int = setting(3, NONNEG_INT)  # windows drawn truth vs prediction (those with the most objects)


@dataclass
class ReportConfig:
    splits: List[str] = setting(factory=lambda: list(REPORT_SPLITS), check=list_of(one_of(*REPORT_SPLITS), nonempty=True))
    max_batches: Optional[int] = setting(None, POS_INT)  # only the first N batches of each split (quick looks)
    boundary_px: float = setting(BOUNDARY_PX, number(0, lo_open=True))
    boundary_close_px: float = setting(BOUNDARY_CLOSE_PX, number(0))
    device: str = setting("auto", STR)  # auto = cuda when available
    paper_reference: bool = True  # the paper's published numbers beside ours (labelled)
    chance_reference: bool = True  # also score "all background" on the same splits (gmnn.evaluation.reference)
    matching: MatchingConfig = setting(factory=MatchingConfig)
    timing: TimingConfig = setting(factory=TimingConfig)
    plots: PlotsConfig = setting(factory=PlotsConfig)
    progress: bool = True  # a bar per split with events per second (only on a terminal)


@dataclass
class MetricsConfig:
    """Validation metrics during training (the report always analyses boundaries)."""

    boundary: bool = False
    boundary_px: float = setting(BOUNDARY_PX, number(0, lo_open=True))
    boundary_close_px: float = setting(BOUNDARY_CLOSE_PX, number(0))
    include_background: bool = True


def report_config(cfg=None) -> dict:
    """``cfg`` (a partial report section, plain or OmegaConf) over :class:`ReportConfig`'s
    defaults, as a plain dict; an unknown key or a bad value raises :class:`ConfigError`."""
    from omegaconf import OmegaConf

    from gmnn.config.checks import check_node

    base = OmegaConf.structured(ReportConfig)
    if cfg:
        node = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(cfg))
        check_node(node, ReportConfig, "report.")
        base = OmegaConf.merge(base, node)
    return OmegaConf.to_container(base, resolve=True)


__all__ = ["ReportConfig", "MetricsConfig", "MatchingConfig", "TimingConfig", "PlotsConfig", "REPORT_SPLITS",
           "BOUNDARY_PX", "BOUNDARY_CLOSE_PX", "MATCHING", "report_config"]
