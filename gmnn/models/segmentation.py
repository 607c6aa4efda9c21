"""SegmentationNet: a segmentor of nodes (backbone, head, instance head, losses), built from primitives.

Every variant (``gmnn``, ``pointmixer``, ``gtnn``) is this class with its node table
(gmnn.models.variants), so they share the backbone, the heads and (in training) the
losses. Constructor arguments are primitives only (ints, floats, strings, lists, dicts of
those): ``model.config`` holds them and ``type(model)(**model.config)`` rebuilds the model,
which is what a checkpoint stores.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any, Dict, Optional

import torch
from torch import nn

from gmnn import ops
from gmnn.models import eval_groups, nodes
from gmnn.models import heads as _heads  # noqa: F401  (registers the head linear)
from gmnn.models.instance_heads import build_instance_head
from gmnn.models.object_heads import build_object_head
from gmnn.models import unet as _unet  # noqa: F401  (registers the backbone unet)
from gmnn.models.registries import BACKBONES, HEADS, INSTANCE_HEADS, OBJECT_HEADS
from gmnn.plain import to_plain
from gmnn.config.errors import ConfigError


def plain(value: Any, what: str = "model") -> Any:
    """A model argument as primitives (:func:`gmnn.plain.to_plain`)."""
    return to_plain(value, what)


def _field(data, name: str):
    if isinstance(data, Mapping):
        return data.get(name)
    return getattr(data, name, None)


def check_plugins_imported(plugins) -> None:
    """``plugins`` of an older model config: the modules must have been imported already.
    Plugins are the config's top-level ``plugins:`` list, imported once by the entry point
    (train, evaluate, predict, ``load_model(plugins=...)``) before anything is built."""
    import sys

    missing = [str(m) for m in (plugins or []) if str(m) not in sys.modules]
    if missing:
        raise ValueError(f"model.plugins: {missing} are not imported; list them in the config's top-level "
                         f"plugins: [{', '.join(missing)}] (the entry point imports them once, before building)")


class EventModel(nn.Module):
    """What every variant shares: ``predict`` and ``get_config`` over ``forward`` and the
    primitive constructor arguments kept in ``self.config``."""

    config: Dict[str, Any]

    @torch.inference_mode()
    def predict(self, data) -> torch.Tensor:
        """Eval-mode logits under ``torch.inference_mode`` (restores the previous mode)."""
        was = self.training
        self.eval()
        try:
            return self.forward(data)
        finally:
            self.train(was)

    def forward_outputs(self, data) -> tuple:
        """(logits [N, C], the instance head's raw output [N, d] or None) of one pass."""
        return self.forward(data), None

    def instances(self, data, pred: torch.Tensor, raw: Optional[torch.Tensor] = None) -> torch.Tensor:
        """Instance id per event (long [N], unique within a graph, 0 = none) of the events
        predicted as objects (``pred`` >= 1): the instance head's grouping of ``raw``, or,
        without a head, the connected components of their pixels
        (:func:`gmnn.instances.pixel_components`; one instance per graph when the data carry
        no ``pix``). Ids are class-agnostic: one group may span object classes."""
        head = getattr(self, "instance_head", None)
        obj = pred > 0
        batch = _field(data, "batch")
        batch = torch.zeros_like(pred) if batch is None else batch
        if head is not None and raw is not None:
            return head.group(raw, _field(data, "pos"), batch, obj)
        pix = _field(data, "pix")
        if pix is None:
            return obj.long()
        from gmnn.instances import pixel_components

        ids = pixel_components(pix.cpu().numpy(), obj.cpu().numpy(), batch.cpu().numpy())
        return torch.from_numpy(ids).to(pred.device)

    @torch.inference_mode()
    def segment(self, data) -> tuple:
        """Eval-mode (labels [N], instance ids [N]) under ``torch.inference_mode``."""
        was = self.training
        self.eval()
        try:
            logits, raw = self.forward_outputs(data)
        finally:
            self.train(was)
        pred = logits.argmax(dim=1)
        return pred, self.instances(data, pred, raw)

    def get_config(self) -> Dict[str, Any]:
        """A copy of the primitive constructor arguments: ``type(model)(**cfg)`` rebuilds it."""
        return copy.deepcopy(self.config)


class SegmentationNet(EventModel):
    """Per-event segmentor: a backbone, a semantic head, an optional instance head and their
    losses, each a node ``{name: <registered name>, ...its arguments}`` (docs/overview.md,
    "Building a part"), built by :func:`gmnn.models.nodes.build`:

    * ``backbone``: a ``BACKBONES`` node (``unet``: gmnn.models.unet.UNet), given the input
      width (3 positions + ``in_channels``);
    * ``head``: a ``HEADS`` node (``linear``), given the backbone's width, ``num_classes``
      and the backbone's first norm;
    * ``instance_head``: an ``INSTANCE_HEADS`` node or null (none: the models before issue 29);
    * ``object_head``: an ``OBJECT_HEADS`` node or null (none: the models before issue 28's head),
      given ``num_classes``: in eval mode it classifies each instance group as a whole and gives
      its class to the group's events (gmnn.models.object_heads);
    * ``loss``, ``instance_loss``: the training's nodes (gmnn.training.losses /
      instance_losses: built and checked there, kept here so that the config and the
      checkpoint hold the whole segmentor).

    Input features: the normalised positions (x, y, t) always, followed by ``x``
    [N, in_channels] when ``in_channels > 0`` (``in_channels=0``: the positions are the
    only features; a ``x`` attribute is then ignored). Every argument is a primitive:
    ``get_config()`` returns them and ``SegmentationNet(**cfg)`` rebuilds the model. The
    variants (gmnn, pointmixer, gtnn) are node tables over these defaults
    (gmnn.models.variants); configs of the flat layout go through gmnn.models.convert.
    """

    # "bfloat16": the backbone under CPU autocast (GEMMs in bfloat16, the pair sums in float32:
    # gmnn.ops.amp); None: float32, the default. No config key: measured in docs/benchmarks.md
    # (issue 30) with benchmarks/switch_ab.py.
    autocast = None
    NODES = {"backbone": BACKBONES, "head": HEADS, "instance_head": INSTANCE_HEADS,
             "object_head": OBJECT_HEADS}  # (nodes.skeleton)

    def __init__(self, name: str = "segmentation_net", num_classes: int = 16, in_channels: int = 0,
                 backbone: Any = "unet", head: Any = "linear", instance_head: Any = None, loss: Any = None,
                 instance_loss: Any = None, plugins: Optional[list] = None, object_head: Any = None):
        super().__init__()
        cfg = {k: plain(v, nodes.here(k)) for k, v in dict(
            name=name, num_classes=num_classes, in_channels=in_channels, backbone=backbone, head=head,
            instance_head=instance_head, loss=loss, instance_loss=instance_loss, plugins=plugins,
            object_head=object_head).items()}
        self.config: Dict[str, Any] = cfg
        check_plugins_imported(cfg["plugins"])  # older configs: now the config's top-level list
        if isinstance(cfg["num_classes"], bool) or not isinstance(cfg["num_classes"], int) or cfg["num_classes"] < 1:
            raise ConfigError(f"{nodes.here('num_classes')}: expected a positive integer, got {cfg['num_classes']!r}")
        if isinstance(cfg["in_channels"], bool) or not isinstance(cfg["in_channels"], int) or cfg["in_channels"] < 0:
            raise ConfigError(f"{nodes.here('in_channels')}: expected an integer >= 0, got {cfg['in_channels']!r}")
        self.num_classes, self.in_channels = cfg["num_classes"], cfg["in_channels"]
        nodes.check_external(cfg)  # the losses' nodes, checked by their owner (the training) when it is loaded
        self.backbone = nodes.build(BACKBONES, "backbone", cfg["backbone"], 3 + self.in_channels)
        width, norm = self.backbone.out_channels, self.backbone.norms[0]
        self.head = nodes.build(HEADS, "head", cfg["head"], width, self.num_classes, context={"norm": norm})
        # registered as a child only when configured, so head-free state dicts load unchanged
        self.instance_head = build_instance_head(cfg["instance_head"], width, norm)
        self.object_head = build_object_head(cfg["object_head"], self.num_classes)

    # -- input -------------------------------------------------------------------
    def features(self, data) -> tuple:
        """(features [N, 3 + in_channels], pos [N, 3], batch [N]) of a Data/Batch (or dict)."""
        pos = _field(data, "pos")
        if pos is None:
            raise ValueError("batch: expected a 'pos' attribute [N, 3] (normalised x, y, t)")
        ops.check_pos("pos", pos)
        if pos.shape[1] != 3 or pos.shape[0] == 0:
            raise ValueError(f"pos: expected shape [N >= 1, 3], got {tuple(pos.shape)}")
        batch = ops.check_batch("batch", _field(data, "batch"), pos.shape[0], pos.device)
        if self.in_channels == 0:
            return pos, pos, batch
        x = _field(data, "x")
        if x is None:
            raise ValueError(f"x: the model expects node features [N, {self.in_channels}] (in_channels="
                             f"{self.in_channels}) but the batch has no 'x'")
        if x.dim() != 2 or x.shape != (pos.shape[0], self.in_channels):
            raise ValueError(f"x: expected shape [{pos.shape[0]}, {self.in_channels}], got {tuple(x.shape)}")
        return torch.cat([pos, x.to(pos.dtype)], dim=1), pos, batch

    def forward(self, data) -> torch.Tensor:
        """Logits [N, num_classes], in the order of ``data.pos``.

        In eval mode on CPU a batch runs in groups of whole graphs, side by side on
        several threads (:mod:`gmnn.models.eval_groups`): the same outputs, up to rounding.
        """
        return self._run(data, False)[0]

    def forward_outputs(self, data) -> tuple:
        """(logits, instance head output [N, d] or None) from one backbone pass."""
        return self._run(data, self.instance_head is not None)

    def event_outputs(self, data) -> tuple:
        """(the per-event head's logits, instance head output or None) without the object head's
        fusion: what ``forward_outputs`` gives in training mode, in either mode."""
        return self._run_events(*self.features(data), self.instance_head is not None)

    def _run(self, data, instances: bool) -> tuple:
        feat, pos, batch = self.features(data)
        if self.object_head is None or self.training:
            return self._run_events(feat, pos, batch, instances)
        # eval: the object head's class for each group, which the instance head's output makes
        logits, raw = self._run_events(feat, pos, batch, self.instance_head is not None)
        ids = self.instances(data, logits.argmax(dim=1), raw)
        return self.object_head.fuse(logits, pos, ids, batch), (raw if instances else None)

    def _run_events(self, feat, pos, batch, instances: bool) -> tuple:
        def outputs(a: int, b: int) -> tuple:
            x = self._backbone(feat[a:b], pos[a:b], batch[a:b] - batch[a])
            return self.head(x), (self.instance_head(x) if instances else None)

        if not self.training and pos.is_cpu:
            groups = eval_groups.plan(batch)
            if len(groups) > 1:
                parts = eval_groups.run_groups(outputs, groups)
                return (torch.cat([p[0] for p in parts]),
                        torch.cat([p[1] for p in parts]) if instances else None)
        x = self._backbone(feat, pos, batch)
        return self.head(x), (self.instance_head(x) if instances else None)

    def _backbone(self, feat, pos, batch):
        # autocast is per thread: entered here, inside each eval group's worker
        if self.autocast is None or not pos.is_cpu:
            return self.backbone(feat, pos, batch)
        with torch.autocast("cpu", dtype=getattr(torch, self.autocast)):
            return self.backbone(feat, pos, batch).float()
