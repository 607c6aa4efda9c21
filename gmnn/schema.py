"""Types and ranges of every config key, checked before anything is built.

:func:`check_config` walks a composed config (``train``, ``eval`` or ``predict``) and
raises :class:`ConfigError` on the first value that does not fit its key's entry here:
one line naming the key, the value and what is expected
(``data.n_max: expected an integer >= 1, got 'abc'``). The entry points print that line
and exit with status 2 (docs/reliability.md).

Adding a key: add one line to :data:`TRAIN` (or ``EVAL``/``PREDICT``, or :data:`COMMON`
for keys several configs share), ``"section.key": spec``; ``*`` matches one path
segment (``logger.*.save_dir``). tests/reliability/test_config_errors.py fails for a
key of conf/ that has no entry. Keys without an entry (``+trainer.profiler=simple``)
are left to whatever they are given to.
"""

from __future__ import annotations

import fnmatch
import math
from typing import Any, Callable, Dict, Mapping, Optional, Sequence


class ConfigError(ValueError):
    """A config value of the wrong type or out of range (message: one line)."""


class Spec:
    """What a key accepts: a test and the words for it."""

    def __init__(self, test: Callable[[Any], bool], expected: str):
        self.test, self.expected = test, expected

    def __call__(self, v: Any) -> bool:
        try:
            return bool(self.test(v))
        except (TypeError, ValueError):
            return False

    def __or__(self, other: "Spec") -> "Spec":
        return Spec(lambda v: self(v) or other(v), f"{self.expected} or {other.expected}")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _bounds(lo, hi, lo_open: bool, hi_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi}")
    return " and ".join(parts)


def _in(v, lo, hi, lo_open, hi_open) -> bool:
    return ((lo is None or (v > lo if lo_open else v >= lo)) and (hi is None or (v < hi if hi_open else v <= hi)))


def integer(lo: Optional[int] = None, hi: Optional[int] = None) -> Spec:
    b = _bounds(lo, hi, False, False)
    return Spec(lambda v: _is_int(v) and _in(v, lo, hi, False, False), "an integer" + (f" {b}" if b else ""))


def number(lo=None, hi=None, lo_open: bool = False, hi_open: bool = False, finite: bool = False) -> Spec:
    """``finite``: inf refused too (a learning rate of inf passed "> 0" and trained on NaN)."""
    b = _bounds(lo, hi, lo_open, hi_open)
    return Spec(lambda v: _is_num(v) and _in(v, lo, hi, lo_open, hi_open) and (not finite or math.isfinite(v)),
                ("a finite number" if finite else "a number") + (f" {b}" if b else ""))


def one_of(*values: Any) -> Spec:
    return Spec(lambda v: isinstance(v, (str, bool, int, float)) and v in values and type(v) in {type(x) for x in values},
                "one of " + ", ".join(repr(x) for x in values))


def list_of(item: Spec, length: Optional[int] = None, nonempty: bool = False) -> Spec:
    n = f"{length} " if length else ("a non-empty " if nonempty else "a ")
    words = f"a list of {n}({item.expected})" if length else f"{n}list of ({item.expected})"
    return Spec(lambda v: isinstance(v, (list, tuple)) and (length is None or len(v) == length)
                and (not nonempty or len(v) > 0) and all(item(x) for x in v), words)


def optional(spec: Spec) -> Spec:
    return Spec(lambda v: v is None or spec(v), f"{spec.expected} or null")


BOOL = Spec(lambda v: isinstance(v, bool), "true or false")
STR = Spec(lambda v: isinstance(v, str) and v != "", "a non-empty string")
MAPPING = Spec(lambda v: isinstance(v, Mapping), "a mapping (key: value, ...)")
ANY = Spec(lambda v: True, "anything")
POS_INT, NONNEG_INT = integer(1), integer(0)
PROB = number(0, 1)
FRACTION = number(0, 1, hi_open=True)
MODULES = list_of(STR)
INTS = list_of(NONNEG_INT, nonempty=True)
BATCH_LIMIT = optional(integer(0) | number(0, 1))  # Lightning: a number of batches or a fraction
DEVICES = integer(-1) | STR | list_of(NONNEG_INT, nonempty=True)
NORM = STR | list_of(STR, nonempty=True)
SPLITS = ("train", "val", "test", "test_known")

DATA: Dict[str, Spec] = {
    "data": MAPPING,
    "data._target_": STR, "data._convert_": STR,
    "data.source": one_of("synthetic", "esd"), "data.root": optional(STR), "data.camera": one_of("left", "right"),
    "data.window_ms": number(0, lo_open=True), "data.stride_ms": optional(number(0, lo_open=True)),
    "data.n_max": POS_INT, "data.min_events": NONNEG_INT, "data.subsample": one_of("recent", "uniform"),
    "data.use_polarity": BOOL, "data.val_fraction": FRACTION, "data.test_known_fraction": FRACTION, "data.seed": integer(),
    "data.batch_size": POS_INT, "data.eval_batch_size": optional(POS_INT), "data.num_workers": NONNEG_INT,
    "data.pin_memory": BOOL, "data.class_agnostic": BOOL, "data.effective_subsets": POS_INT,
    "data.augment": optional(MAPPING), "data.augment.enabled": BOOL,
    "data.augment.flip_x_p": PROB, "data.augment.flip_y_p": PROB, "data.augment.scale_p": PROB,
    "data.augment.scale_strength": FRACTION, "data.augment.time_jitter_p": PROB,
    "data.augment.time_jitter_std": number(0), "data.augment.drop_p": PROB, "data.augment.drop_max_fraction": PROB,
    "data.cache_dir": STR, "data.cache_workers": NONNEG_INT,
    "data.test_splits": list_of(one_of(*SPLITS), nonempty=True) | one_of(*SPLITS),
    "data.predict_split": one_of(*SPLITS), "data.progress": BOOL,
    "data.synthetic": optional(MAPPING),
    "data.synthetic.n_train": NONNEG_INT, "data.synthetic.n_test": NONNEG_INT,
    "data.synthetic.duration_s": number(0, lo_open=True), "data.synthetic.seed": integer(),
    "data.synthetic.n_objects_train": list_of(NONNEG_INT, length=2), "data.synthetic.n_objects_test": list_of(NONNEG_INT, length=2),
    "data.synthetic.contrast": optional(number(0, 2)), "data.synthetic.texture": optional(number(0, 2)),
    "data.synthetic.shading": optional(number(0, 2)),
    "data.num_classes": integer(2), "data.in_channels": NONNEG_INT,
}

REPORT: Dict[str, Spec] = {
    "report": MAPPING, "report.matching": MAPPING, "report.plots": MAPPING, "report.timing": MAPPING,
    "report.boundary_px": number(0, lo_open=True), "report.boundary_close_px": number(0), "report.chance_reference": BOOL, "report.device": STR,
    "report.matching.known": STR, "report.matching.unknown": STR, "report.matching.val": STR, "report.max_batches": optional(POS_INT),
    "report.paper_reference": BOOL, "report.progress": BOOL, "report.plots.enabled": BOOL, "report.plots.num_windows": NONNEG_INT,
    "report.splits": list_of(STR, nonempty=True), "report.timing.batch_size": POS_INT, "report.timing.enabled": BOOL,
    "report.timing.num_graphs": POS_INT, "report.timing.repeats": POS_INT, "report.timing.warmup": NONNEG_INT,
}

TRAINER: Dict[str, Spec] = {
    "trainer": MAPPING, "trainer._target_": STR, "trainer.accelerator": STR, "trainer.devices": DEVICES, "trainer.num_nodes": POS_INT, "trainer.strategy": STR,
    "trainer.max_epochs": optional(integer(-1)), "trainer.max_steps": integer(-1),
    "trainer.limit_train_batches": BATCH_LIMIT, "trainer.limit_val_batches": BATCH_LIMIT,
    "trainer.precision": STR | integer(), "trainer.deterministic": BOOL | one_of("warn"),
    "trainer.gradient_clip_val": optional(number(0)), "trainer.accumulate_grad_batches": POS_INT,
    "trainer.log_every_n_steps": POS_INT, "trainer.check_val_every_n_epoch": optional(POS_INT),
    "trainer.num_sanity_val_steps": integer(-1), "trainer.enable_progress_bar": BOOL,
    "trainer.enable_model_summary": BOOL, "trainer.sync_batchnorm": BOOL,
}

TRAIN: Dict[str, Spec] = {
    **DATA, **REPORT, **TRAINER,
    "plugins": MODULES, "seed": optional(integer()), "deterministic": BOOL | one_of("warn"),
    "ckpt_path": optional(STR), "init_from": optional(STR), "evaluate": BOOL, "output_dir": STR, "overwrite_run": BOOL,
    "optimizer": MAPPING, "optimizer.name": STR, "optimizer.lr": number(0, lo_open=True, finite=True),
    "optimizer.weight_decay": optional(number(0, finite=True)), "optimizer.momentum": optional(number(0, 1, hi_open=True)),
    "scheduler": optional(MAPPING), "scheduler.name": STR, "scheduler.warmup": number(0),
    "scheduler.min_lr_ratio": PROB,
    "object_loss": optional(MAPPING), "object_loss.weight": number(0), "object_loss.name": optional(STR),
    "object_loss.label_smoothing": optional(FRACTION),
    "metrics": MAPPING, "checkpoint": MAPPING, "metrics.boundary": BOOL, "metrics.boundary_px": number(0, lo_open=True), "metrics.boundary_close_px": number(0), "metrics.include_background": BOOL,
    "callbacks": MAPPING, "callbacks.*": MAPPING, "callbacks.*._target_": STR,
    "callbacks.*.dirpath": optional(STR), "callbacks.*.filename": STR, "callbacks.*.monitor": optional(STR),
    "callbacks.*.mode": one_of("min", "max"), "callbacks.*.save_top_k": integer(-1), "callbacks.*.save_last": BOOL,
    "callbacks.*.auto_insert_metric_name": BOOL, "callbacks.*.enable_version_counter": BOOL,
    "callbacks.*.patience": integer(0), "callbacks.*.min_delta": number(0),
    "logger": optional(MAPPING), "logger.*": optional(MAPPING), "logger.*._target_": STR, "logger.*.save_dir": STR,
    "logger.*.name": STR, "logger.*.experiment_name": STR, "logger.*.tracking_uri": STR,
    "logger.*.default_hp_metric": BOOL,
}

EVAL: Dict[str, Spec] = {
    **DATA, **REPORT,
    "ckpt": STR | list_of(STR, nonempty=True), "out_dir": optional(STR), "data_root": optional(STR),
    "variant": optional(STR), "plugins": MODULES,
}

PREDICT: Dict[str, Spec] = {
    "ckpt": STR, "input": STR, "output": optional(STR), "format": optional(one_of("h5", "csv", "npz")),
    "overwrite": BOOL, "device": STR, "window_ms": optional(number(0, lo_open=True)),
    "stride_ms": optional(number(0, lo_open=True)), "n_max": optional(POS_INT),
    "subsample": optional(one_of("recent", "uniform")), "batch_size": POS_INT, "rule": one_of("latest", "mean"),
    "chunk_size": NONNEG_INT, "probs": BOOL, "rescale": BOOL, "sensor_size": optional(list_of(POS_INT, length=2)),
    "progress": BOOL, "threads": Spec(lambda v: v is None or (_is_int(v) and v >= 1), "a positive number of CPU threads or null"), "plots": BOOL, "plots_dir": optional(STR),
    "plot_window": optional(NONNEG_INT), "plot_max_points": POS_INT, "plot_frames": POS_INT, "plugins": MODULES,
}

SCHEMAS: Dict[str, Dict[str, Spec]] = {"train": TRAIN, "eval": EVAL, "predict": PREDICT}
MISSING = "???"


def spec_for(schema: Mapping[str, Spec], key: str) -> Optional[Spec]:
    """The entry of ``key`` (exact, else the first matching ``*`` pattern), or None."""
    if key in schema:
        return schema[key]
    for pattern, spec in schema.items():
        if "*" in pattern and pattern.count(".") == key.count(".") and fnmatch.fnmatchcase(key, pattern):
            return spec
    return None


def _plain(cfg) -> Any:
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(cfg, (DictConfig, ListConfig)):
        cfg = OmegaConf.to_container(cfg, resolve=False)
    return cfg


def _resolved(cfg, key: str, raw: Any) -> Any:
    """The value of ``key`` with interpolations resolved (``raw`` if they cannot be here,
    e.g. ``${hydra:...}`` outside a Hydra run)."""
    if not (isinstance(raw, str) and "${" in raw):
        return raw
    from omegaconf import OmegaConf

    try:
        return OmegaConf.select(cfg, key, throw_on_resolution_failure=True)
    except Exception:
        return raw


def leaves(cfg, prefix: str = "") -> Dict[str, Any]:
    """``{"a.b.c": value}`` for every key of a (possibly nested) config; a mapping's own
    path is listed too, so that ``scheduler: null`` or ``data.augment: {}`` is checked."""
    out: Dict[str, Any] = {}
    node = _plain(cfg)
    if isinstance(node, Mapping):
        for k, v in node.items():
            if prefix == "" and k == "hydra":
                continue
            path = f"{prefix}{k}"
            out[path] = v
            if isinstance(v, Mapping):
                out.update(leaves(v, path + "."))
    return out


def check_config(cfg, name: str, extra: Optional[Mapping[str, Spec]] = None) -> None:
    """Raise :class:`ConfigError` for the first key of ``cfg`` whose value does not fit
    its entry of ``SCHEMAS[name]`` (plus ``extra``); ``???`` (required, unset) is left to
    the caller, which knows what to say about it."""
    schema = {**SCHEMAS[name], **(extra or {})}
    for key, raw in leaves(cfg).items():
        spec = spec_for(schema, key)
        if spec is None or raw == MISSING:
            continue
        value = _resolved(cfg, key, raw)
        if value == MISSING or (isinstance(value, str) and "${" in value):
            continue
        if not spec(value):
            shown = f"a mapping {dict(value)!r}" if isinstance(value, Mapping) else repr(value)
            raise ConfigError(f"{key}: expected {spec.expected}, got {shown}")


def uncovered(cfg, name: str) -> Sequence[str]:
    """Keys of ``cfg`` without an entry in ``SCHEMAS[name]`` (for the coverage test)."""
    schema = SCHEMAS[name]
    return sorted(k for k in leaves(cfg) if spec_for(schema, k) is None)


__all__ = ["ConfigError", "Spec", "check_config", "uncovered", "leaves", "spec_for", "SCHEMAS", "TRAIN", "EVAL",
           "PREDICT", "integer", "number", "one_of", "list_of", "optional", "BOOL", "STR", "MAPPING", "ANY"]
