"""Each section's keys against its dataclass (gmnn/config/), and each dataclass against
what it configures, so a key, a type or a default is written once (issue 31)."""

import dataclasses
import inspect
import re
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from gmnn.config import ConfigError, nearest, unknown_key
from gmnn.config.data import AugmentConfig, DataConfig, SyntheticConfig
from gmnn.config.predict import PredictConfig
from gmnn.config.report import REPORT_SPLITS, ReportConfig
from gmnn.config.sections import (CallbacksConfig, CSVLoggerConfig, EarlyStoppingConfig, EvalConfig, LoggersConfig,
                                  MLFlowLoggerConfig, ModelCheckpointConfig, OptimizerConfig, SchedulerConfig,
                                  TensorBoardLoggerConfig, TrainConfig, TrainerConfig)
from gmnn.training.config import compose

PACKAGE = Path(__file__).resolve().parents[2] / "gmnn"


def names(cls):
    return {f.name for f in dataclasses.fields(cls)}


def params(obj):
    return set(inspect.signature(obj).parameters) - {"self", "args", "kwargs"}


# (config, overrides, section path, its dataclass)
SECTIONS = [
    ("train", [], "", TrainConfig), ("train", [], "data", DataConfig), ("train", [], "data.augment", AugmentConfig),
    ("train", [], "data.synthetic", SyntheticConfig), ("train", ["data=esd", "data.root=/x"], "data", DataConfig),
    ("train", ["data=synthetic"], "data", DataConfig), ("train", [], "trainer", TrainerConfig),
    ("train", ["trainer=ddp"], "trainer", TrainerConfig), ("train", [], "optimizer", OptimizerConfig),
    ("train", [], "scheduler", SchedulerConfig), ("train", [], "report", ReportConfig),
    ("train", [], "logger", LoggersConfig), ("train", [], "logger.csv", CSVLoggerConfig),
    ("train", ["logger=[csv,tensorboard,mlflow]"], "logger.mlflow", MLFlowLoggerConfig),
    ("train", ["logger=tensorboard"], "logger.tensorboard", TensorBoardLoggerConfig),
    ("train", [], "callbacks", CallbacksConfig), ("train", [], "callbacks.best", ModelCheckpointConfig),
    ("train", ["callbacks=early_stopping"], "callbacks.early_stopping", EarlyStoppingConfig),
    ("eval", ["ckpt=x"], "", EvalConfig), ("eval", ["ckpt=x"], "report", ReportConfig),
    ("eval", ["ckpt=x", "data=esd"], "data", DataConfig), ("predict", ["ckpt=x", "input=y"], "", PredictConfig),
]


@pytest.mark.parametrize("name, overrides, path, cls", SECTIONS, ids=[f"{s[0]}:{s[2] or '.'}:{','.join(s[1])}" for s in SECTIONS])
def test_each_section_holds_exactly_its_dataclass_keys(name, overrides, path, cls):
    cfg = compose(name, overrides + (["output_dir=x"] if name == "train" else []))
    node = OmegaConf.select(cfg, path) if path else cfg
    assert OmegaConf.get_type(node) is cls  # typed: Hydra refuses a key the dataclass lacks
    assert set(node.keys()) == names(cls)


def test_the_dataclasses_match_what_they_configure():
    import lightning.pytorch as pl
    from lightning.pytorch import loggers
    from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint

    from gmnn.data.datamodule import EventDataModule
    from gmnn.data.synthetic import SyntheticDatasetSpec

    assert names(DataConfig) - {"_target_", "_convert_"} == params(EventDataModule)
    assert names(SyntheticConfig) == {f.name for f in dataclasses.fields(SyntheticDatasetSpec)}
    assert names(TrainerConfig) - {"_target_"} <= params(pl.Trainer)
    assert names(ModelCheckpointConfig) - {"_target_"} <= params(ModelCheckpoint)
    assert names(EarlyStoppingConfig) - {"_target_"} <= params(EarlyStopping)
    assert names(CSVLoggerConfig) - {"_target_"} <= params(loggers.CSVLogger)
    assert names(TensorBoardLoggerConfig) - {"_target_"} <= params(loggers.TensorBoardLogger)
    assert names(MLFlowLoggerConfig) - {"_target_"} <= params(loggers.MLFlowLogger)
    assert len(names(PredictConfig)) == 24


def test_the_data_module_takes_its_defaults_from_the_data_base():
    from gmnn.data.datamodule import EventDataModule

    for p in inspect.signature(EventDataModule).parameters.values():
        if p.name in ("num_classes", "in_channels"):  # None: derived from the settings (the YAML's are checked)
            continue
        f = {f.name: f for f in dataclasses.fields(DataConfig)}[p.name]
        if f.default is not dataclasses.MISSING and not (isinstance(f.default, str) and "${" in f.default) \
                and f.default != "???":
            assert p.default == f.default, p.name


def test_optimizer_and_scheduler_options_are_those_of_the_registered_entries():
    import gmnn.training.optim  # noqa: F401  (fills the registries)
    from gmnn.training.registries import OPTIMIZERS, SCHEDULERS

    taken = set().union(*(params(obj) for _, obj in OPTIMIZERS.items()))
    assert names(OptimizerConfig) - {"name"} <= taken
    taken = set().union(*(list(inspect.signature(fn).parameters)[2:] for _, fn in SCHEDULERS.items()))
    assert names(SchedulerConfig) - {"name", "interval"} <= taken


def test_report_splits_are_the_evaluations():
    from gmnn.evaluation.evaluate import DATA_SPLITS, SPLITS

    assert tuple(SPLITS) == tuple(DATA_SPLITS) == REPORT_SPLITS


def _package_text():
    for p in sorted(PACKAGE.rglob("*")):
        if p.suffix in (".py", ".yaml"):
            yield p, p.read_text()


def test_each_default_is_written_once_in_the_package():
    n_max = [(p.name, m) for p, t in _package_text() for m in re.findall(r"n_max\b[^\n#]*?[=:]\s*(?:setting\()?10_?000\b", t)]
    assert len(n_max) == 1 and n_max[0][0] == "data.py", n_max  # gmnn/config/data.py
    texts = dict((p.name, t) for p, t in _package_text())
    assert not any("DEFAULT_REPORT" in t or "PREDICT_KEYS" in t for t in texts.values())
    assert not (PACKAGE / "conf" / "report").exists()


def test_nearest_key():
    assert nearest("data.nmax", ["data.n_max", "data.min_events"]) == "data.n_max"
    assert nearest("formt", ["format", "input"]) == "format"
    assert nearest("zzz", ["format", "input"]) is None
    assert unknown_key("zzz", ["format", "input"]) == "zzz: unknown key; top-level keys: format, input"
    with pytest.raises(ConfigError, match=r"^augment\.flip_x_p: expected a number >= 0 and <= 1, got 1\.5$"):
        AugmentConfig(flip_x_p=1.5)  # the dataclass holds its ranges, built from Python too
