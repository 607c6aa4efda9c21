"""``fit(cfg)``: the training run, as a plain function.

The train command (:mod:`gmnn.commands.train`: ``python -m gmnn train``, ``train.py``)
calls it and then evaluates; tests call it with a config from Hydra's compose API. Everything that can be wrong in
the config (unknown optimiser, missing data root, checkpoint of another variant, ...)
is checked by :func:`validate_config` before any data is loaded or step is taken.
"""

from __future__ import annotations

import logging
import os
import warnings
from pathlib import Path
from typing import Any, Dict, List, NamedTuple, Optional

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import InterpolationResolutionError, OmegaConfBaseException

from gmnn.atomic import write_text_atomic

log = logging.getLogger(__name__)

REQUIRED_KEYS = ("model", "data", "trainer", "optimizer")


# -- configuration checks ------------------------------------------------------------------
def _locate(target: str, what: str) -> Any:
    from hydra.utils import get_object

    try:
        return get_object(target)
    except Exception as exc:
        raise ValueError(f"{what}._target_: {target!r} cannot be imported: {exc}") from exc


def model_variant(cfg: DictConfig) -> str:
    """The model variant's name, from the model config alone (see
    :func:`gmnn.training.module.variant_of`): ``model=gmnn`` -> ``"gmnn"``."""
    from gmnn.training.module import variant_of

    return variant_of(OmegaConf.to_container(cfg.model, resolve=True))


def check_data_root(data_cfg: DictConfig) -> None:
    """A data config with a ``root`` to read from must point at an existing, non-empty
    directory (:func:`gmnn.data.validation.check_data_root`, the data module's own check).
    A source that writes its root itself (synthetic) is not checked; an unknown source is
    refused, naming the registered ones (:data:`gmnn.data.sources.SOURCES`)."""
    from gmnn.data.datamodule import ESD_LAYOUT
    from gmnn.data.sources import source_of
    from gmnn.data.validation import check_data_root as check_root

    if OmegaConf.is_missing(data_cfg, "root"):  # "???" in the YAML (False for an absent key)
        check_root(None, ESD_LAYOUT)
    if "source" in data_cfg and not source_of(data_cfg.source).reads_root:
        return  # it writes its root itself (synthetic)
    if "root" not in data_cfg or data_cfg.root is None:
        return
    check_root(data_cfg.root, ESD_LAYOUT)


def check_model_section(cfg: DictConfig) -> None:
    """The model's nodes, its losses among them (issue 31), after the plugins are imported: one
    :class:`~gmnn.config.ConfigError` line; shared by ``train.py``'s command-line check and
    :func:`validate_config`."""
    from gmnn.config import ConfigError
    from gmnn.models import check_model_config
    from gmnn.registry import import_user_modules
    from gmnn.training import instance_losses  # noqa: F401  (registers the check of model.instance_loss)

    moved = [k for k in ("loss", "instance_loss") if cfg.get(k) is not None]
    if moved:  # the losses are the model's nodes
        raise ConfigError(f"{moved[0]}: the losses are nodes of the model now: write model.{moved[0]}.<key>=... "
                          f"(e.g. model.loss.name=focal; docs/overview.md)")
    import_user_modules(list(cfg.get("plugins") or []))
    check_model_config(cfg.model)  # every node: keys, names, values (gmnn.models, on the meta device)


def validate_config(cfg: DictConfig) -> None:
    """Raise a clear error for a config that cannot train; cheap (builds no model or data)."""
    from gmnn.training.losses import build_loss
    from gmnn.training.optim import check_optimizer_config, check_scheduler_config

    from gmnn.config import ConfigError, check

    missing = [k for k in REQUIRED_KEYS if k not in cfg or OmegaConf.is_missing(cfg, k) or cfg[k] is None]
    if missing:
        raise ValueError(f"config: missing required section(s) {missing} (compose from conf/train.yaml)")
    check(cfg, "train")  # keys, types and ranges of the typed sections (gmnn/config/)
    check_model_section(cfg)
    for section in ("model", "data"):
        if "_target_" not in cfg[section]:
            raise ValueError(f"{section}: expected a config with '_target_', got keys {sorted(cfg[section])}")
        _locate(cfg[section]._target_, section)
    check_data_root(cfg.data)
    try:
        OmegaConf.to_container(cfg.model, resolve=True, throw_on_missing=True)
        OmegaConf.to_container(cfg.data, resolve=True, throw_on_missing=True)
    except OmegaConfBaseException as exc:
        raise ValueError(f"config: cannot resolve the model/data config: {exc}") from exc
    num_classes = num_classes_of(cfg)
    check_optimizer_config(OmegaConf.to_container(cfg.optimizer, resolve=True))
    check_scheduler_config(OmegaConf.to_container(cfg.scheduler, resolve=True) if cfg.get("scheduler") else None)
    try:
        build_loss(OmegaConf.to_container(cfg.model.loss, resolve=True) if cfg.model.get("loss") else None, num_classes)
    except ValueError as exc:  # its own checks name loss.<key>
        raise ConfigError(f"model.{exc}" if str(exc).startswith("loss") else f"model.loss: {exc}") from None
    seed = cfg.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ValueError(f"seed: expected an integer or null, got {seed!r}")
    if cfg.get("ckpt_path"):
        check_resume_checkpoint(str(cfg.ckpt_path), model_variant(cfg), cfg)
    if cfg.get("init_from"):
        from gmnn.pretrained import resolve_checkpoint

        if not resolve_checkpoint(str(cfg.init_from)).is_file():
            raise FileNotFoundError(f"init_from: checkpoint {str(cfg.init_from)!r} does not exist")


def num_classes_of(cfg: DictConfig) -> int:
    n = OmegaConf.select(cfg, "data.num_classes", default=None)
    if n is None:
        n = OmegaConf.select(cfg, "model.num_classes", default=None)
    if n is None or isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise ValueError(f"data.num_classes: expected an integer >= 2 (set it in the data config), got {n!r}")
    return int(n)


def check_resume_checkpoint(path: str, variant: str, cfg: DictConfig) -> None:
    """``ckpt_path`` must be a readable gmnn checkpoint of the same model variant and target."""
    from gmnn.training.checkpoint import check_variant, checkpoint_info, model_state, non_finite_tensor, read_checkpoint

    ckpt = read_checkpoint(path)
    info = checkpoint_info(ckpt, path)
    check_variant(info, variant)
    bad = non_finite_tensor(model_state(ckpt["state_dict"]))
    if bad is not None:  # a resumed run would train on NaN from its first step
        raise ValueError(f"ckpt_path: {path!r}: weight {bad!r} holds NaN or inf (the run that wrote it diverged); "
                         "resume from an earlier checkpoint")
    from gmnn.models.variants import VariantBuilder, resolve, target_of
    from gmnn.registry import MODELS
    from gmnn.training.checkpoint import stored_class

    # the classes both build (a variant builder, gmnn.models.GMNN, builds a SegmentationNet, as
    # does a stored config of the flat layout); check_variant has matched the variants. The
    # stored class is looked up among registered ones only (a checkpoint imports nothing)
    built = target_of(resolve(cfg.model)[0])
    cls = stored_class(info["model_config"], MODELS, "model", path)[0]
    stored = target_of(resolve({"_target_": target_of(cls)})[0] if isinstance(cls, VariantBuilder) else cls)
    if stored != built:
        raise ValueError(f"ckpt_path: {path!r} holds a model of class {stored!r}, but the config builds {built!r}")
    if "export" in (ckpt.get("gmnn") or {}):  # written by gmnn.training.export; Lightning said "Missing key(s) criterion.weight"
        raise ValueError(f"ckpt_path: {path!r} is an exported model (its weights only, no optimiser or loop state to "
                         f"resume); to start a run from its weights use init_from={path} (init_from=pretrained for the "
                         "packaged model)")


def output_dir_of(cfg: DictConfig) -> Path:
    """Where this run writes: ``cfg.output_dir`` (Hydra's run directory by default)."""
    try:
        out = cfg.get("output_dir")
    except InterpolationResolutionError:
        out = None
    if out is None:
        try:
            from hydra.core.hydra_config import HydraConfig

            out = HydraConfig.get().runtime.output_dir
        except Exception:
            raise ValueError("output_dir: not running under @hydra.main; set output_dir=/some/folder") from None
    return Path(str(out))


RUN_MARKER = "run.json"  # written (exclusively) when a run takes its folder
RUN_FILES = (RUN_MARKER, "config.yaml", "checkpoints")  # what shows that a folder holds a run
_RANK_VARS = ("RANK", "LOCAL_RANK", "SLURM_PROCID", "JSM_NAMESPACE_RANK")


def _is_rank_zero() -> bool:
    """Lightning's rule: a process started as rank > 0 (DDP relaunch, torchrun, SLURM)."""
    return all(int(os.environ.get(v, "0") or 0) == 0 for v in _RANK_VARS)


def claim_output_dir(out: Path, cfg: DictConfig) -> None:
    """Take ``out`` for this run: refuse a folder that already holds a run unless this run
    resumes (``ckpt_path``) or ``overwrite_run`` is set (its checkpoints are then deleted,
    so old and new never mix). The marker is created exclusively, so two runs racing for
    one folder cannot both take it. Ranks > 0 write into rank 0's folder."""
    if not _is_rank_zero():
        return
    resuming, overwrite = bool(cfg.get("ckpt_path")), bool(cfg.get("overwrite_run", False))
    out.mkdir(parents=True, exist_ok=True)
    held = [n for n in RUN_FILES if (out / n).exists()]
    refusal = (f"output_dir: {str(out)!r} already holds a run ({', '.join(held) or RUN_MARKER}); a run never writes "
               "into another's folder: leave output_dir unset for a fresh folder, pass ckpt_path=<its checkpoint> to "
               "resume it, or overwrite_run=true to replace it (its checkpoints are deleted)")
    if held and not (resuming or overwrite):
        raise FileExistsError(refusal)
    if held and overwrite and not resuming:
        for old in sorted((out / "checkpoints").glob("*.ckpt")):
            log.warning("overwrite_run: deleting %s", old)
            old.unlink()
    import json
    import time

    record = json.dumps({"pid": os.getpid(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                         "resumed_from": str(cfg.get("ckpt_path")) if resuming else None})
    try:
        with open(out / RUN_MARKER, "w" if held else "x") as fh:
            fh.write(record + "\n")
    except FileExistsError:  # another run took the folder between our look and now
        raise FileExistsError(refusal) from None


def release_output_dir(out: Path) -> None:
    """Undo :func:`claim_output_dir` for a run that failed before it wrote anything: its
    ``run.json`` goes when the folder holds no other run file (no ``config.yaml``, no
    ``checkpoints/``), so the corrected rerun may take the folder (a typo such as
    ``++data.nmax=5`` left it taken)."""
    import json

    marker = out / RUN_MARKER
    try:
        mine = json.loads(marker.read_text()).get("pid") == os.getpid()
    except (OSError, ValueError, AttributeError):
        return
    if mine and not any((out / n).exists() for n in RUN_FILES if n != RUN_MARKER):
        marker.unlink(missing_ok=True)


def save_hydra_files(cfg: DictConfig) -> None:
    """Hydra's ``.hydra/{config,hydra,overrides}.yaml``, written by the run once it holds its
    folder (``hydra.output_subdir: null`` keeps Hydra from writing them before the checks,
    over the files of the run a refused attempt named). Nothing outside ``@hydra.main``."""
    try:
        from hydra.core.hydra_config import HydraConfig

        hydra_cfg = HydraConfig.get()
    except Exception:
        return
    folder = Path(str(hydra_cfg.runtime.output_dir)) / ".hydra"
    task_cfg = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]) if "hydra" in cfg else cfg
    for name, node in (("config.yaml", task_cfg), ("hydra.yaml", OmegaConf.create({"hydra": hydra_cfg})),
                       ("overrides.yaml", hydra_cfg.overrides.task)):
        write_text_atomic(folder / name, OmegaConf.to_yaml(node))


# -- building ------------------------------------------------------------------------------
def instantiate_clearly(node, what: str, **kwargs):
    """``hydra.utils.instantiate`` that re-raises the constructor's own error (same type
    where possible), prefixed with what was built, instead of Hydra's wrapper."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    try:
        return instantiate(node, **kwargs)
    except InstantiationException as exc:
        cause = exc.__cause__
        if cause is None:
            raise ValueError(f"{what}: {exc}") from exc
        msg = str(cause) if str(cause).startswith(what) else f"{what} ({node.get('_target_')}): {cause}"
        try:
            err = type(cause)(msg)
        except Exception:
            err = ValueError(msg)
        raise err from cause


def allow_mlflow_file_store(uri) -> None:
    """MLflow 3 refuses its local file store (``file:./mlruns``, the logger's default here,
    needing no database packages) unless ``MLFLOW_ALLOW_FILE_STORE`` is set; set it for file
    URIs only, and only when the user has not chosen either way."""
    uri = str(uri or "")
    if not uri or uri.startswith("file:") or "://" not in uri:
        import os

        os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")


def build_loggers(cfg: DictConfig, out: Path) -> List[Any]:
    from hydra.utils import instantiate

    loggers = []
    for name, lcfg in (cfg.get("logger") or {}).items():
        if lcfg is None or "_target_" not in lcfg:
            continue
        if str(lcfg.get("_target_", "")).endswith("MLFlowLogger"):
            allow_mlflow_file_store(lcfg.get("tracking_uri"))
        try:
            loggers.append(instantiate(lcfg))
        except Exception as exc:
            hint = " (pip install -e '.[loggers]')" if name in ("tensorboard", "mlflow") else ""
            raise ValueError(f"logger.{name}: could not be built{hint}: {exc}") from exc
    return loggers


def build_callbacks(cfg: DictConfig, out: Path, with_logger: bool) -> Dict[str, Any]:
    """The ``callbacks`` section's Lightning callbacks, by name (``best``, ``last``,
    ``early_stopping`` and any of the user's own: gmnn.config.sections.CallbacksConfig); a
    ModelCheckpoint without ``dirpath`` writes into ``<out>/checkpoints``. The learning-rate
    monitor is added when there is a logger (Lightning refuses it without one)."""
    from hydra.utils import instantiate
    from lightning.pytorch.callbacks import LearningRateMonitor

    callbacks: Dict[str, Any] = {}
    for name, ccfg in (cfg.get("callbacks") or {}).items():
        if ccfg is None:
            continue
        extra = {}
        if str(ccfg.get("_target_", "")).endswith(".ModelCheckpoint") and not ccfg.get("dirpath"):
            extra["dirpath"] = str(out / "checkpoints")
        try:
            callbacks[str(name)] = instantiate(ccfg, **extra)
        except Exception as exc:
            raise ValueError(f"callbacks.{name}: could not be built: {exc}") from exc
    if with_logger:
        callbacks.setdefault("lr_monitor", LearningRateMonitor(logging_interval="step"))
    return callbacks


def _stored_data(data: Any) -> Any:
    """The data config every checkpoint stores: its relative folders made absolute against the
    folder training runs in, so that a later command rebuilds the data from the same folders
    wherever it runs (:mod:`gmnn.data.paths`)."""
    from gmnn.data.paths import absolute_paths

    return absolute_paths(data, Path.cwd()) if isinstance(data, dict) else data


def build_module(cfg: DictConfig):
    from gmnn.training.module import SegmentationModule

    def c(key):
        node = cfg.get(key)
        return None if node is None else OmegaConf.to_container(node, resolve=True)

    return SegmentationModule(
        model=c("model"),
        num_classes=num_classes_of(cfg),
        optimizer=c("optimizer"),
        scheduler=c("scheduler"),
        object_loss=c("object_loss"),
        metrics=c("metrics"),
        variant=model_variant(cfg),
        data=_stored_data(c("data")),
        plugins=list(cfg.get("plugins") or []),
    )


# -- the run -------------------------------------------------------------------------------
def prepare_run(cfg: DictConfig) -> Path:
    """Everything that can fail because of the config, before anything is built: the
    checks of :func:`validate_config`, then the run's own folder
    (:func:`claim_output_dir`). Returns the folder."""
    validate_config(cfg)
    out = output_dir_of(cfg)
    claim_output_dir(out, cfg)
    return out


class Fitted(NamedTuple):
    """What :func:`fit` returns: the run's numbers and paths, the data module it built (the
    evaluation after training reuses it) and whether this process is rank zero."""

    result: Dict[str, Any]
    datamodule: Any
    is_global_zero: bool


def fit(cfg: DictConfig, out: Optional[Path] = None) -> Fitted:
    """Fit the configured model. ``result`` holds ``output_dir``, ``variant``,
    ``best_checkpoint``, ``last_checkpoint``, ``metrics`` (last logged values),
    ``global_step`` and ``epoch``. The evaluation after it (``evaluate: true``) is the train
    command's (:func:`gmnn.commands.train.train`): training does not import evaluation.
    ``out``: the folder :func:`prepare_run` returned (it is called here otherwise)."""
    import lightning.pytorch as pl

    from gmnn.training.checkpoint_io import AtomicCheckpointIO

    if out is None:
        out = prepare_run(cfg)
    # the module logs metrics that torchmetrics has already reduced over the processes
    warnings.filterwarnings("ignore", message=r".*sync_dist=True.*when logging on epoch level.*")
    if cfg.get("seed") is not None:
        pl.seed_everything(int(cfg.seed), workers=True, verbose=False)

    try:
        # cheapest first, so a bad model argument fails before any data is generated or read
        module = build_module(cfg)
        log.info("model %s: %d parameters", module.hparams.variant, sum(p.numel() for p in module.model.parameters()))
        if cfg.get("init_from") and not cfg.get("ckpt_path"):  # resuming restores its own weights
            from gmnn.training.warm_start import warm_start_for

            ws = warm_start_for(module.model, str(cfg.init_from), module.hparams.variant)
            if ws is None:
                log.warning("init_from=pretrained: the packaged model does not fit this %s (another variant or size); "
                            "training from scratch", module.hparams.variant)
            else:
                log.info("init_from %s: %d tensors loaded, %d initialised afresh (%s)", cfg.init_from, len(ws["loaded"]),
                         len(ws["skipped"]), ", ".join(ws["skipped"]) or "-")
        loggers = build_loggers(cfg, out)
        callbacks = build_callbacks(cfg, out, with_logger=bool(loggers))
        # checkpoints written beside their final name, then renamed (a full disk keeps the old file)
        io = {} if cfg.trainer.get("plugins") else {"plugins": [AtomicCheckpointIO()]}
        trainer = instantiate_clearly(cfg.trainer, "trainer", callbacks=list(callbacks.values()), logger=loggers or False,
                                      default_root_dir=str(out), **io)
        datamodule = instantiate_clearly(cfg.data, "data", _convert_="all")
    except BaseException:
        release_output_dir(out)  # nothing was written: the folder stays free for the corrected run
        raise
    if trainer.is_global_zero:
        save_hydra_files(cfg)
        write_text_atomic(out / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))

    trainer.fit(module, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path") or None)

    best_cb, last_cb = callbacks.get("best"), callbacks.get("last")
    last = getattr(last_cb, "best_model_path", None) or None  # top-1 of "no monitor" = the latest save
    best = getattr(best_cb, "best_model_path", None) or None
    ckpt_dir = out / "checkpoints"
    if last is None and (ckpt_dir / "last.ckpt").is_file():  # ddp_spawn/fork: paths stayed in the workers
        last = str(ckpt_dir / "last.ckpt")
    if best is None:
        found = sorted(ckpt_dir.glob("best*.ckpt"), key=lambda p: p.stat().st_mtime)
        best = str(found[-1]) if found else last
    step, epoch = int(trainer.global_step), int(trainer.current_epoch)
    if step == 0 and last:  # ddp_spawn: the loops' state stayed in the worker processes
        from gmnn.training.checkpoint import read_checkpoint

        ck = read_checkpoint(last)
        step, epoch = int(ck.get("global_step", 0)), int(ck.get("epoch", 0)) + 1
    result: Dict[str, Any] = {
        "output_dir": str(out),
        "variant": module.hparams.variant,
        "best_checkpoint": best,
        "last_checkpoint": last,
        "metrics": {k: float(v) for k, v in trainer.callback_metrics.items() if getattr(v, "numel", lambda: 1)() == 1},
        "global_step": step,
        "epoch": epoch,
    }
    return Fitted(result, datamodule, bool(trainer.is_global_zero))


__all__ = ["fit", "Fitted", "prepare_run", "validate_config", "claim_output_dir", "release_output_dir", "save_hydra_files", "model_variant", "check_data_root", "output_dir_of", "build_module", "num_classes_of"]
