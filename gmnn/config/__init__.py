"""Typed configs: one dataclass per section, registered in Hydra's ConfigStore; the YAML
files of ``gmnn/conf`` override their defaults.

=========================  ===============================================  =================
section                    dataclass                                         YAML
=========================  ===============================================  =================
train (top level)          :class:`~gmnn.config.sections.TrainConfig`        conf/train.yaml
data                       :class:`~gmnn.config.data.DataConfig`             conf/data/*.yaml
trainer                    :class:`~gmnn.config.sections.TrainerConfig`      conf/trainer/
optimizer, scheduler       ``OptimizerConfig``, ``SchedulerConfig``          (recipes)
metrics, report            :mod:`gmnn.config.report`                          (experiments)
logger, callbacks          ``LoggersConfig``, ``CallbacksConfig``            conf/logger/, conf/callbacks/
eval, predict              ``EvalConfig``, :class:`~gmnn.config.predict.PredictConfig`   conf/eval.yaml, conf/predict.yaml
=========================  ===============================================  =================

Hydra refuses a key a dataclass does not declare and converts values to the field's type
when it composes; :func:`check` then holds the composed config against the dataclasses
(ranges, and keys forced in with ``++``), and :func:`composition_error` turns Hydra's own
errors into the same one line (:class:`ConfigError`). ``model`` is free-form
here: its nodes are checked by :func:`gmnn.models.check_model_config`.
"""

from __future__ import annotations

from typing import Dict

from gmnn.config.checks import check_node
from gmnn.config.data import DataConfig
from gmnn.config.composition import from_composition
from gmnn.config.errors import ConfigError, nearest, unknown_key
from gmnn.config.predict import PredictConfig
from gmnn.config.report import MetricsConfig, ReportConfig, report_config
from gmnn.config.sections import EvalConfig, TrainConfig, TrainerConfig

SCHEMAS: Dict[str, type] = {"train": TrainConfig, "eval": EvalConfig, "predict": PredictConfig}
# ConfigStore names: the primary configs start their defaults list with them, and each
# conf/data/ file with `- /gmnn_data@_here_` (not a group, so no option `data=gmnn_data`)
STORED = {"gmnn_train": TrainConfig, "gmnn_eval": EvalConfig, "gmnn_predict": PredictConfig, "gmnn_data": DataConfig}


def register() -> None:
    """Store the dataclasses in Hydra's ConfigStore (idempotent; before composing)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    for name, node in STORED.items():
        cs.store(name=name, node=node, provider="gmnn")


def check(cfg, name: str) -> None:
    """Raise :class:`ConfigError` for the first key of the composed config ``cfg`` (of
    ``train``, ``eval`` or ``predict``) that its dataclass does not declare, or whose value
    does not fit; a section that names a dataclass of its own (``data``) is held to it."""
    check_node(cfg, SCHEMAS[name])


def composition_error(exc: BaseException, name: str) -> ConfigError:
    """Hydra's error while composing config ``name`` as one :class:`ConfigError` line."""
    return from_composition(exc, SCHEMAS.get(name))


def default_of(path: str):
    """The dataclass default of a dotted key (``data.n_max`` → DataConfig's), the
    ``${gmnn_default:data.n_max}`` of conf/experiment/paper.yaml."""
    import dataclasses

    from gmnn.config.checks import dataclass_of, hints_of

    head, _, rest = path.partition(".")
    cls, parts = (DataConfig, rest.split(".")) if head == "data" else (TrainConfig, path.split("."))
    obj = None
    for part in parts:
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if part not in fields:
            raise ConfigError(unknown_key(path, [f"{head}.{k}" if head == "data" else k for k in fields]))
        f = fields[part]
        if obj is not None:
            value = getattr(obj, part)
        elif f.default is not dataclasses.MISSING:
            value = f.default
        elif f.default_factory is not dataclasses.MISSING:
            value = f.default_factory()
        else:
            raise ConfigError(f"{path}: has no default")
        sub = dataclass_of(hints_of(cls)[part])
        if sub is not None:
            cls, obj = sub, value
    return value


def _register_resolver() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("gmnn_default"):
        OmegaConf.register_new_resolver("gmnn_default", default_of)


register()
_register_resolver()

__all__ = ["ConfigError", "SCHEMAS", "register", "check", "composition_error", "nearest", "unknown_key", "DataConfig",
           "TrainConfig", "EvalConfig", "PredictConfig", "TrainerConfig", "ReportConfig", "MetricsConfig",
           "report_config"]
