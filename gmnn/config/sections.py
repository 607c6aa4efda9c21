"""The sections of ``train`` and ``eval`` besides data and report: trainer, optimizer,
scheduler, logger, callbacks, and the top-level keys (:class:`TrainConfig`,
:class:`EvalConfig`).

``model`` stays free-form here: its nodes (the losses ``model.loss`` and
``model.instance_loss`` among them) are checked against the parts' signatures by
:func:`gmnn.models.check_model_config`; so does ``data`` when it names a
data module of the user's own (``data={_target_: my.DataModule, ...}``): a data config of
``conf/data/`` extends :class:`gmnn.config.data.DataConfig` and is checked against it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, List, Optional

from omegaconf import MISSING

from gmnn.config.checks import (BOOL, MODULES, NONNEG_INT, POS_INT, PROB, STR, integer, list_of, number, one_of, optional,
                                setting)
from gmnn.config.report import MetricsConfig, ReportConfig

BATCH_LIMIT = integer(0) | number(0, 1)  # Lightning: a number of batches or a fraction
DEVICES = integer(-1) | STR | list_of(NONNEG_INT, nonempty=True)
DETERMINISTIC = BOOL | one_of("warn")


@dataclass
class TrainerConfig:
    """``lightning.pytorch.Trainer``'s arguments that runs set (null: Lightning's default)."""

    _target_: str = "lightning.pytorch.Trainer"
    accelerator: str = setting("auto", STR)
    devices: Any = setting(1, DEVICES)
    num_nodes: int = setting(1, POS_INT)  # machines; >1 with trainer=ddp under hydra/launcher=submitit_slurm
    strategy: str = setting("auto", STR)
    max_epochs: Optional[int] = setting(16, integer(-1))
    max_steps: int = setting(-1, integer(-1))
    min_epochs: Optional[int] = setting(None, NONNEG_INT)
    max_time: Optional[str] = setting(None, STR)  # "DD:HH:MM:SS"
    limit_train_batches: Any = setting(None, optional(BATCH_LIMIT))  # null = all; a float is a fraction, an int batches
    limit_val_batches: Any = setting(None, optional(BATCH_LIMIT))
    val_check_interval: Any = setting(None, optional(BATCH_LIMIT))
    precision: Any = setting("32-true", STR | integer())
    deterministic: Any = setting("${deterministic}", DETERMINISTIC)
    benchmark: Optional[bool] = None
    gradient_clip_val: Optional[float] = setting(1.0, number(0))
    accumulate_grad_batches: int = setting(1, POS_INT)
    log_every_n_steps: int = setting(10, POS_INT)
    check_val_every_n_epoch: Optional[int] = setting(1, POS_INT)
    num_sanity_val_steps: int = setting(0, integer(-1))
    enable_progress_bar: bool = True
    enable_model_summary: bool = True
    sync_batchnorm: bool = False
    profiler: Optional[str] = setting(None, STR)  # simple | advanced | pytorch
    plugins: Any = None  # Lightning plugins; none: checkpoints are written atomically (gmnn.training.checkpoint_io)


@dataclass
class OptimizerConfig:
    """A registered optimiser (``gmnn.training.registries.OPTIMIZERS``) and its options;
    null: the optimiser's own default, and an option it does not take is refused by name."""

    name: str = setting("adamw", STR)
    lr: float = setting(0.003, number(0, lo_open=True, finite=True))
    weight_decay: Optional[float] = setting(0.01, number(0, finite=True))
    momentum: Optional[float] = setting(None, number(0, 1, hi_open=True))
    dampening: Optional[float] = setting(None, number(0))
    nesterov: Optional[bool] = None
    betas: Optional[List[float]] = setting(None, list_of(number(0, 1, hi_open=True), length=2))
    eps: Optional[float] = setting(None, number(0, lo_open=True))
    amsgrad: Optional[bool] = None
    alpha: Optional[float] = setting(None, number(0))
    centered: Optional[bool] = None


@dataclass
class SchedulerConfig:
    """A registered schedule (``gmnn.training.registries.SCHEDULERS``, docs/training.md) and
    its options (null: the schedule's own default); ``scheduler: null`` for none."""

    name: str = setting("warmup_cosine", STR)
    warmup: Optional[float] = setting(0.05, number(0))  # warmup_cosine: a fraction of all steps (< 1) or steps
    min_lr_ratio: Optional[float] = setting(0.02, PROB)  # warmup_cosine: the final lr / lr
    T_max: Optional[int] = setting(None, POS_INT)  # cosine
    eta_min: Optional[float] = setting(None, number(0))
    step_size: Optional[int] = setting(None, POS_INT)  # step
    gamma: Optional[float] = setting(None, number(0, lo_open=True))  # step, multistep
    milestones: Optional[List[int]] = setting(None, list_of(POS_INT, nonempty=True))  # multistep
    pct_start: Optional[float] = setting(None, PROB)  # onecycle
    div_factor: Optional[float] = setting(None, number(0, lo_open=True))
    final_div_factor: Optional[float] = setting(None, number(0, lo_open=True))
    anneal_strategy: Optional[str] = setting(None, one_of("cos", "linear"))
    interval: Optional[str] = setting(None, one_of("step", "epoch"))  # where Lightning steps it


@dataclass
class CSVLoggerConfig:
    _target_: str = "lightning.pytorch.loggers.CSVLogger"
    save_dir: str = setting("${output_dir}", STR)
    name: str = setting("csv", STR)


@dataclass
class TensorBoardLoggerConfig:
    _target_: str = "lightning.pytorch.loggers.TensorBoardLogger"
    save_dir: str = setting("${output_dir}", STR)
    name: str = setting("tensorboard", STR)
    default_hp_metric: bool = False


@dataclass
class MLFlowLoggerConfig:
    _target_: str = "lightning.pytorch.loggers.MLFlowLogger"
    experiment_name: str = setting("gmnn", STR)
    tracking_uri: str = setting("${oc.env:MLFLOW_TRACKING_URI,file:./mlruns}", STR)


@dataclass
class LoggersConfig:
    """The loggers a run writes to; ``logger=csv`` (the default), ``logger=[csv,tensorboard,mlflow]``."""

    csv: Optional[CSVLoggerConfig] = None
    tensorboard: Optional[TensorBoardLoggerConfig] = None
    mlflow: Optional[MLFlowLoggerConfig] = None


@dataclass
class ModelCheckpointConfig:
    """``lightning.pytorch.callbacks.ModelCheckpoint``; without ``dirpath`` it writes into
    ``<run>/checkpoints``."""

    _target_: str = "lightning.pytorch.callbacks.ModelCheckpoint"
    dirpath: Optional[str] = setting(None, STR)
    filename: Optional[str] = setting(None, STR)
    monitor: Optional[str] = setting(None, STR)
    mode: str = setting("min", one_of("min", "max"))
    save_top_k: int = setting(1, integer(-1))
    save_last: Optional[bool] = None
    every_n_epochs: Optional[int] = setting(None, NONNEG_INT)
    auto_insert_metric_name: bool = True
    enable_version_counter: bool = True


@dataclass
class EarlyStoppingConfig:
    _target_: str = "lightning.pytorch.callbacks.EarlyStopping"
    monitor: str = setting("${callbacks.best.monitor}", STR)
    mode: str = setting("${callbacks.best.mode}", one_of("min", "max"))
    patience: int = setting(10, NONNEG_INT)  # validation epochs without improvement before stopping
    min_delta: float = setting(0.0, number(0))


def _best() -> ModelCheckpointConfig:  # the best epoch by the monitored metric (the report scores this one)
    return ModelCheckpointConfig(filename="best-{epoch:03d}", monitor="val/miou", mode="max", auto_insert_metric_name=False)


def _last() -> ModelCheckpointConfig:  # the latest epoch, always (Lightning's save_last follows top-k saves only)
    return ModelCheckpointConfig(filename="last", enable_version_counter=False)


@dataclass
class CallbacksConfig:
    """Checkpointing (``best``, ``last``); ``callbacks=early_stopping`` adds early stopping;
    a key of another name holds a callback of the user's own (``{_target_: ...}``)."""

    best: Optional[ModelCheckpointConfig] = setting(factory=_best)
    last: Optional[ModelCheckpointConfig] = setting(factory=_last)
    early_stopping: Optional[EarlyStoppingConfig] = None
    # a callback of your own: +callbacks.<name>={_target_: ..., ...} (its class checks its arguments)
    _extra_: ClassVar[str] = "_target_"


@dataclass
class ObjectLossConfig:
    """``object_loss``: a term per ground-truth object added to the loss (gmnn/training/object_losses.py;
    issue 28, measured without a gain: off by default)."""

    weight: float = setting(0.0, number(0, finite=True))
    name: str = setting("mean_logits", STR)  # an OBJECT_LOSSES name
    label_smoothing: Optional[float] = setting(None, number(0, 1, hi_open=True))


@dataclass
class TrainConfig:
    """``conf/train.yaml``: ``python train.py`` / ``python -m gmnn train`` (docs/training.md)."""

    data: Any = MISSING  # a conf/data/ config (DataConfig), or a data module of the user's own
    model: Any = MISSING  # nodes: gmnn.models.check_model_config checks them
    trainer: TrainerConfig = setting(factory=TrainerConfig)
    optimizer: OptimizerConfig = setting(factory=OptimizerConfig)
    scheduler: Optional[SchedulerConfig] = setting(factory=SchedulerConfig)
    # moved to model.loss / model.instance_loss (issue 31): given here, an error names the new key
    loss: Any = None
    instance_loss: Any = None
    object_loss: ObjectLossConfig = setting(factory=ObjectLossConfig)
    # the point models' model.object_head node (conf/model/gmnn.yaml reads it; frame models have
    # none): null, or {name: pointnet, ...} (gmnn.models.object_heads; data=synthetic's recipe)
    point_object_head: Any = None
    metrics: MetricsConfig = setting(factory=MetricsConfig)
    report: ReportConfig = setting(factory=ReportConfig)
    logger: LoggersConfig = setting(factory=LoggersConfig)
    callbacks: CallbacksConfig = setting(factory=CallbacksConfig)
    plugins: List[str] = setting(factory=list, check=MODULES)  # modules imported first (their @register calls)
    seed: Optional[int] = setting(42, integer())
    deterministic: Any = setting(False, DETERMINISTIC)
    ckpt_path: Optional[str] = setting(None, STR)  # resume this run's checkpoint
    init_from: Optional[str] = setting(None, STR)  # start from these weights (pretrained: the packaged model)
    evaluate: bool = True  # score the best checkpoint and write the report after training
    output_dir: str = setting("${hydra:runtime.output_dir}", STR)
    overwrite_run: bool = False  # replace a run in output_dir (its checkpoints are deleted first)


@dataclass
class EvalConfig:
    """``conf/eval.yaml``: ``python evaluate.py`` / ``python -m gmnn evaluate`` (docs/evaluation.md)."""

    ckpt: Any = setting(MISSING, STR | list_of(STR, nonempty=True))  # a checkpoint, a list, or a run / multirun folder
    out_dir: Optional[str] = setting(None, STR)  # null: <run>/report beside the checkpoint (common parent for several)
    data_root: Optional[str] = setting(None, STR)  # replaces `root` in the checkpoints' stored data config
    variant: Optional[str] = setting(None, STR)  # e.g. gmnn: refuse checkpoints of another variant
    plugins: List[str] = setting(factory=list, check=MODULES)
    report: ReportConfig = setting(factory=ReportConfig)
    data: Any = None  # null: each checkpoint's stored data config; data=<conf/data/ name> replaces it


__all__ = ["TrainConfig", "EvalConfig", "TrainerConfig", "OptimizerConfig", "SchedulerConfig", "LoggersConfig",
           "CallbacksConfig", "ModelCheckpointConfig", "EarlyStoppingConfig", "CSVLoggerConfig",
           "TensorBoardLoggerConfig", "MLFlowLoggerConfig"]
