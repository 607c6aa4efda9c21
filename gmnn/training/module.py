"""One LightningModule for every model variant.

The module gets the model as a *config dict* (``_target_`` + primitive arguments) and
builds it with :func:`gmnn.models.build_model` (the one build path of configs, the Python
API and checkpoints); it keeps the model's whole config (``model.get_config()``: the
variant's nodes with the overrides) as its ``model`` hyper-parameter, so its
hyper-parameters are plain dicts, lists, strings and numbers. The losses are the
segmentor's nodes ``model.loss`` and ``model.instance_loss``, built here. Checkpoints load with
``torch.load(path, weights_only=True)`` and rebuild their model without the original
config files (see :mod:`gmnn.training.checkpoint`).

Resuming is exact at epoch boundaries: besides what Lightning stores (epoch, step,
optimiser, schedule), the checkpoint holds the random-number states of torch, NumPy
and Python at the moment it was written, restored when a fit resumes from it, so the
next epoch's shuffling and dropout repeat those of an uninterrupted run.
"""

from __future__ import annotations

import random
import warnings
from typing import Any, Dict, List, Mapping, Optional

import lightning.pytorch as pl
import numpy as np
import torch
from torch import Tensor

from gmnn.metrics import BOUNDARY_CLOSE_PX, SegmentationMetrics, scalar_metrics
from gmnn.plain import to_plain
from gmnn.training.instance_losses import build_instance_loss
from gmnn.training.losses import build_loss
from gmnn.training.object_losses import build_object_loss, object_head_loss
from gmnn.training.optim import build_optimizer, build_scheduler, check_optimizer_config, check_scheduler_config

CHECKPOINT_FORMAT = 1
LOGGED = ("miou", "acc", "oa")


def _primitive(value: Any, what: str) -> Any:
    """``value`` as plain containers (:func:`gmnn.plain.to_plain`): hyper-parameters must be
    primitives so checkpoints load with ``weights_only=True``."""
    return to_plain(value, what)


def variant_of(model_cfg: Mapping[str, Any]) -> str:
    """The variant name of a model config: its ``name`` key if any (conf/model/*.yaml),
    else the name under which :data:`gmnn.models.VARIANTS` lists the ``_target_`` (older
    checkpoints: ``gmnn.models.GMNN`` -> ``"gmnn"``), else the class name in lower case. The same from every entry point,
    since it depends on the config alone."""
    if model_cfg.get("name"):
        return str(model_cfg["name"])
    cls_name = str(model_cfg.get("_target_", "?")).rsplit(".", 1)[-1]
    try:
        from gmnn.models import VARIANTS

        for key, cls in VARIANTS.items():
            if cls.__name__ == cls_name:
                return key
    except ImportError:  # models package broken or absent: fall back to the class name
        pass
    return cls_name.lower()


def rng_state() -> Dict[str, Any]:
    """Random states as tensors / lists (loadable with ``weights_only=True``)."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": [name, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(cached)],
        "python": list(random.getstate()),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


class NonFiniteLossError(FloatingPointError):
    """The training loss became NaN or inf (the run stops; see ``_stop_on_non_finite``)."""


class SegmentationModule(pl.LightningModule):
    """Per-event segmentation of event graphs: loss, metrics, optimiser, checkpoints.

    Args:
        model: model config dict with ``_target_`` (built by :func:`gmnn.models.build_model`); its
            ``loss`` node ``{name, **kwargs}`` (:mod:`gmnn.training.losses`; none: cross-entropy) and
            ``instance_loss`` node ``{weight, name, **kwargs}`` of its instance head, if it has one
            (:mod:`gmnn.training.instance_losses`; none: weight 1, the head's own loss).
        num_classes: classes of the logits (16 for ESD: background, 10 known, 5 unknown).
        optimizer: ``{name, **kwargs}`` (see :mod:`gmnn.training.optim`).
        scheduler: ``{name, **kwargs}`` or None.
        loss, instance_loss: the losses of a model config without them (the Python API before the
            losses were the model's nodes); with them, an error naming ``model.loss``.
        object_loss: ``{weight, name, **kwargs}``: a term per ground-truth object added to the loss
            (:mod:`gmnn.training.object_losses`; None or weight 0: none).
        metrics: options of the validation metrics: ``boundary`` (bool), ``boundary_px``, ``boundary_close_px``,
            ``include_background``.
        variant: the model variant's name (for checks when loading); derived when None.
        data: the data config dict, stored so evaluation can rebuild the data.
        plugins: modules imported before the model is built (user-registered parts).
    """

    def __init__(
        self,
        model: Mapping[str, Any],
        num_classes: int,
        optimizer: Optional[Mapping[str, Any]] = None,
        scheduler: Optional[Mapping[str, Any]] = None,
        loss: Optional[Mapping[str, Any]] = None,
        metrics: Optional[Mapping[str, Any]] = None,
        variant: Optional[str] = None,
        data: Optional[Mapping[str, Any]] = None,
        plugins: Optional[List[str]] = None,
        instance_loss: Optional[Mapping[str, Any]] = None,
        object_loss: Optional[Mapping[str, Any]] = None,
    ):
        super().__init__()
        model = _primitive(model, "model")
        if not isinstance(model, dict) or "_target_" not in model:
            raise ValueError(f"model: expected a config mapping with a '_target_' key, got {model!r}")
        for key, value in (("loss", loss), ("instance_loss", instance_loss)):
            if value is not None:
                if model.get(key) is not None:
                    raise ValueError(f"{key}: the model config has its own (model.{key}); give one of them")
                model[key] = _primitive(value, key)
        optimizer = _primitive(optimizer or {"name": "adamw", "lr": 1e-3}, "optimizer")
        scheduler = _primitive(scheduler, "scheduler")
        check_optimizer_config(optimizer)
        check_scheduler_config(scheduler)
        from gmnn.models import build_model, stored_config
        from gmnn.models.variants import LOSS_KEYS

        # the plugins were imported once by the entry point (validate_config); kept here for the record
        self.model = build_model(model)
        # the whole config (the variant's nodes with the overrides); a model class of one's own without
        # get_config keeps the given one, and its loss nodes only when it takes them
        if hasattr(self.model, "get_config"):
            stored = stored_config(self.model)
        else:
            from gmnn.models.variants import resolve

            stored = {"_target_": model["_target_"], **resolve(model)[1]}
        losses = {k: stored.get(k, model.get(k)) for k in LOSS_KEYS}
        self.save_hyperparameters(
            {
                "model": stored,
                "num_classes": int(num_classes),
                "optimizer": optimizer,
                "scheduler": scheduler,
                "metrics": _primitive(metrics or {}, "metrics"),
                "variant": variant or variant_of(stored),
                "data": _primitive(data, "data"),
                "plugins": _primitive(list(plugins or []), "plugins"),
                "object_loss": _primitive(object_loss, "object_loss"),
            }
        )
        self.criterion = build_loss(losses["loss"], self.hparams.num_classes)
        # None for a model without an instance head (the loss is then the semantic one alone)
        self.instance_criterion = build_instance_loss(self.model, losses["instance_loss"])
        # None unless object_loss.weight > 0 (older checkpoints have no such key)
        self.object_criterion = build_object_loss(self.hparams.get("object_loss"))
        mopts = dict(self.hparams.metrics)
        unknown = sorted(set(mopts) - {"boundary", "boundary_px", "boundary_close_px", "include_background"})
        if unknown:
            raise ValueError(f"metrics: unknown option(s) {unknown}; known: boundary, boundary_px, boundary_close_px, include_background")
        c = self.hparams.num_classes
        common = {"include_background": mopts.get("include_background", True), "boundary_px": mopts.get("boundary_px", 2.0),
                  "boundary_close_px": mopts.get("boundary_close_px", BOUNDARY_CLOSE_PX)}
        self.train_metrics = SegmentationMetrics(c, boundary=False, **common)
        self.val_metrics = SegmentationMetrics(c, boundary=bool(mopts.get("boundary", False)), **common)
        self.test_metrics = SegmentationMetrics(c, boundary=True, **common)

    # -- steps ---------------------------------------------------------------------------
    def forward(self, batch) -> Tensor:
        return self.model(batch)

    def _step(self, batch, stage: str, metrics: SegmentationMetrics) -> Tensor:
        raw = None
        if self.instance_criterion is None:
            logits = self.model(batch)
        else:
            logits, raw = self.model.forward_outputs(batch)
        if logits.ndim != 2 or logits.shape[0] != batch.y.shape[0]:
            raise ValueError(
                f"model {self.hparams.variant!r} returned logits of shape {tuple(logits.shape)}; "
                f"expected [{batch.y.shape[0]}, {self.hparams.num_classes}] (one row per event)"
            )
        loss = self.criterion(logits, batch.y)
        n_graphs = int(getattr(batch, "num_graphs", 1))
        if raw is not None:
            inst = self.instance_criterion(raw, batch)
            self.log(f"{stage}/instance_loss", inst, on_step=False, on_epoch=True, batch_size=n_graphs,
                     sync_dist=stage != "train")
            loss = loss + inst
        head = getattr(self.model, "object_head", None)
        if head is not None:
            # also on the model's own groups of its predictions: what the head classifies at inference
            predicted = self.model.instances(batch, logits.detach().argmax(dim=1), raw) if head.train_on_predicted else None
            obj = object_head_loss(head, batch, predicted)
            self.log(f"{stage}/object_head_loss", obj, on_step=False, on_epoch=True, batch_size=n_graphs,
                     sync_dist=stage != "train")
            loss = loss + obj
        if self.object_criterion is not None:
            obj = self.object_criterion(logits, batch)
            self.log(f"{stage}/object_loss", obj, on_step=False, on_epoch=True, batch_size=n_graphs,
                     sync_dist=stage != "train")
            loss = loss + obj
        # No collectives from logging while training: with DDP the progress bar (rank 0
        # only) would read a synced value that the other ranks never reduce -> deadlock.
        # The epoch's train/loss is therefore rank 0's mean; val/loss is reduced over ranks
        # at the end of validation, on every rank, and kept off the progress bar.
        if stage == "train":
            self.log("train/loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=n_graphs, sync_dist=False)
        else:
            self.log(f"{stage}/loss", loss, on_epoch=True, prog_bar=False, batch_size=n_graphs, sync_dist=True)
        metrics.update(logits.detach().argmax(dim=1), batch.y, getattr(batch, "batch", None), getattr(batch, "pix", None))
        return loss

    def _log_epoch(self, stage: str, metrics: SegmentationMetrics) -> Dict[str, float]:
        # compute() on every rank, updated or not: it is a collective under DDP
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*compute.*before the ..update.. method.*")
            result = metrics.compute()  # states summed over processes by torchmetrics
        metrics.reset()
        if result["num_events"] == 0:
            return {}
        scalars = scalar_metrics(result)
        for key in LOGGED:
            # already global: sync_dist=False, so the progress bar triggers no collective
            self.log(f"{stage}/{key}", float(scalars[key]), prog_bar=stage == "val", sync_dist=False, rank_zero_only=False)
        if metrics.boundary and result["fp"]:
            self.log(f"{stage}/fp_boundary_share", float(scalars["fp_boundary_share"]), sync_dist=False)
        return scalars

    def on_fit_start(self) -> None:
        # inverse_frequency class weights from the whole training split, not its first batch
        self.criterion.weights_from_data(getattr(self.trainer, "datamodule", None))

    def training_step(self, batch, batch_idx: int) -> Tensor:
        loss = self._step(batch, "train", self.train_metrics)
        self._stop_on_non_finite(loss, batch_idx)
        return loss

    def _stop_on_non_finite(self, loss: Tensor, batch_idx: int) -> None:
        """Stop before a NaN/inf loss reaches the weights (lr=1e9 trained on NaN to the end,
        saving checkpoints). Every process takes the same decision (one small collective
        under DDP), so none waits for the others in backward."""
        bad = not bool(torch.isfinite(loss.detach()))
        trainer = self._trainer
        if trainer is not None:
            bad = trainer.strategy.reduce_boolean_decision(bad, all=False)
        if bad:
            lr = (self.hparams.optimizer or {}).get("lr")
            lr = f"{lr:g}" if isinstance(lr, (int, float)) else lr
            step, epoch = (trainer.global_step, trainer.current_epoch) if trainer is not None else (None, None)
            raise NonFiniteLossError(
                f"train/loss is {float(loss.detach()):g} at step {step} (epoch {epoch}, batch {batch_idx}); training "
                f"stopped before this step changed the weights. Likely cause: a learning rate too high for this model "
                f"(optimizer.lr={lr}); else non-finite input values. The checkpoints written so far hold finite weights")

    def on_train_epoch_end(self) -> None:
        self._log_epoch("train", self.train_metrics)

    def validation_step(self, batch, batch_idx: int) -> Tensor:
        return self._step(batch, "val", self.val_metrics)

    def on_validation_epoch_end(self) -> None:
        self._log_epoch("val", self.val_metrics)

    def test_step(self, batch, batch_idx: int) -> Tensor:
        return self._step(batch, "test", self.test_metrics)

    def on_test_epoch_end(self) -> None:
        self._log_epoch("test", self.test_metrics)

    def predict_step(self, batch, batch_idx: int) -> Tensor:
        return self.model(batch).argmax(dim=1)

    # -- optimisation --------------------------------------------------------------------
    def configure_optimizers(self):
        optimizer = build_optimizer(self.parameters(), self.hparams.optimizer)
        if self.hparams.scheduler is None:
            return optimizer
        sched = build_scheduler(
            optimizer,
            self.hparams.scheduler,
            total_steps=self.trainer.estimated_stepping_batches,
            max_epochs=self.trainer.max_epochs if self.trainer.max_epochs and self.trainer.max_epochs > 0 else None,
        )
        return optimizer if sched is None else {"optimizer": optimizer, "lr_scheduler": sched}

    # -- checkpoints ---------------------------------------------------------------------
    def on_save_checkpoint(self, checkpoint: Dict[str, Any]) -> None:
        from gmnn import __version__

        dm = getattr(self._trainer, "datamodule", None) if self._trainer is not None else None
        checkpoint["gmnn"] = {
            "format": CHECKPOINT_FORMAT,
            "gmnn_version": __version__,
            "variant": self.hparams.variant,
            "model_config": self.hparams.model,
            "num_classes": self.hparams.num_classes,
            "data_config": self.hparams.data,
            # (W, H) of the training recordings; prediction checks recordings against it
            "sensor_size": dm.training_sensor_size() if hasattr(dm, "training_sensor_size") else None,
            "num_parameters": int(sum(p.numel() for p in self.model.parameters())),
        }
        checkpoint["gmnn_rng"] = rng_state()

    def on_load_checkpoint(self, checkpoint: Dict[str, Any]) -> None:
        # Only when a fit resumes: loading weights for evaluation must not reseed anything.
        trainer = self._trainer
        if trainer is not None and trainer.state.fn == "fit" and "gmnn_rng" in checkpoint:
            set_rng_state(checkpoint["gmnn_rng"])


__all__ = ["SegmentationModule", "NonFiniteLossError", "variant_of", "rng_state", "set_rng_state", "CHECKPOINT_FORMAT"]
