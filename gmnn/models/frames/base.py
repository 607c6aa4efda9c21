"""FrameSegmentationNet: events -> frame -> CNN -> per-pixel logits -> per-event logits.

The frame baselines follow the graph models' contract (docs/models.md): primitive
constructor arguments (``get_config()`` rebuilds the model), ``forward(batch)`` on a
torch_geometric Batch returning logits [N, num_classes] in the order of ``pos``,
``predict`` in eval mode under ``torch.inference_mode``. Each event takes the logits
of its (graph, downsampled y, x) cell of the predicted map, so all methods are
scored per event by the same metrics.
"""

from __future__ import annotations

from typing import Any, Dict

import torch
from torch import nn

from gmnn.models.frames.encoders import EventCells, build_encoder, locate_events
from gmnn.models import nodes
from gmnn.models.segmentation import EventModel, plain
from gmnn.config.errors import ConfigError


def gather_event_logits(logits_map: torch.Tensor, ev: EventCells) -> torch.Tensor:
    """Per-event logits [N, K] from a per-cell map [G, K, H, W] at each event's (graph, y, x)."""
    if logits_map.dim() != 4 or logits_map.shape[0] != ev.num_graphs or logits_map.shape[2:] != (ev.height, ev.width):
        raise ValueError(f"logits_map: expected [{ev.num_graphs}, K, {ev.height}, {ev.width}], got "
                         f"{tuple(logits_map.shape)}")
    return logits_map[ev.graph, :, ev.y, ev.x]


def _positive_int(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ValueError(f"{name}: expected a positive integer, got {v!r}")
    return v


class FrameSegmentationNet(EventModel):
    """Base of the frame baselines; subclasses set ``DEFAULTS`` and ``build_network``.

    ``in_channels`` is accepted for the shared YAML interface and ignored: the frame is
    built from positions, pixels and polarity ``p`` (see :mod:`.encoders`).
    """

    # loss, instance_loss: the training's nodes, kept in the config like SegmentationNet's (a
    # frame model has no instance head, so instance_loss is unused)
    COMMON: Dict[str, Any] = dict(num_classes=16, in_channels=0, width=346, height=260, downsample=1,
                                  encoder="evsegnet6", encoder_args=None, loss=None, instance_loss=None)
    DEFAULTS: Dict[str, Any] = {}

    def __init__(self, **kwargs):  # the keys of COMMON and DEFAULTS, checked here (no **unused)
        super().__init__()
        known = {**self.COMMON, **self.DEFAULTS}
        for key in sorted(set(kwargs) - set(known)):
            raise ConfigError(f"{nodes.here(key)}: unknown key of {type(self).__name__}{nodes.nearest(key, sorted(known))} "
                              f"(its keys: {', '.join(sorted(known))})")
        cfg = {k: plain(v) for k, v in {**known, **kwargs}.items()}
        nodes.check_external(cfg)
        self.config: Dict[str, Any] = cfg
        for name in ("num_classes", "width", "height", "downsample"):
            _positive_int(name, cfg[name])
        if isinstance(cfg["in_channels"], bool) or not isinstance(cfg["in_channels"], int) or cfg["in_channels"] < 0:
            raise ValueError(f"in_channels: expected an integer >= 0, got {cfg['in_channels']!r}")
        self.num_classes, self.in_channels = cfg["num_classes"], cfg["in_channels"]
        self.encoder = build_encoder(cfg["encoder"], cfg["encoder_args"])
        self.network = self.build_network(self.encoder.channels, cfg)

    def build_network(self, in_channels: int, cfg: Dict[str, Any]) -> nn.Module:  # pragma: no cover - abstract
        """A module mapping frames [G, in_channels, H, W] to logits [G, num_classes, H, W]."""
        raise NotImplementedError

    def cells(self, data) -> EventCells:
        """Each event's frame cell (graph, y, x) at this model's sensor size and downsampling."""
        c = self.config
        return locate_events(data, c["width"], c["height"], c["downsample"])

    def frames(self, data) -> tuple:
        """(frames [G, C, H, W], cells) of a batch: the encoder's input to the CNN."""
        ev = self.cells(data)
        with torch.no_grad():
            frame = self.encoder(ev)
        return frame.to(next(self.network.parameters()).dtype), ev

    def forward(self, data) -> torch.Tensor:
        """Logits [N, num_classes], in the order of ``data.pos``."""
        frame, ev = self.frames(data)
        return gather_event_logits(self.network(frame), ev)

