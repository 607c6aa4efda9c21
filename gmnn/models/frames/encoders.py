"""Event-to-frame encoders of the frame-based baselines (registry ``FRAME_ENCODERS``).

An encoder turns the events of a batch of windows into dense frames [G, C, H, W],
one per graph. :func:`locate_events` first maps every event to its frame cell
(graph, y, x) at the chosen ``downsample`` factor; the encoders then reduce per
cell with ``index_add_`` over flat (graph, channel, y, x) indices: no Python loop
over events. Inputs carry no gradient (the frame is data, not a learned map).

* ``evsegnet6`` (EV-SegNet): 6 channels, per polarity (channel ``2 s + p``, p = 0
  OFF first, then ON): s = 0 event count, 1 mean and 2 (population) standard
  deviation of the normalised timestamps ``t in [0, 1)`` of the cell's events
  (0 where a cell has none of that polarity). ``log_counts`` replaces the counts
  by ``log1p(count)`` (the networks use it: counts of a 10 k-event window span
  1 to hundreds).
* ``voxel`` (ESS / E2VID): ``bins`` temporal bins. Event time ``tb = t (B - 1)``
  spreads its value bilinearly over the two nearest bins (``max(0, 1 - |tb - b|)``);
  the value is the polarity sign (+1 ON, -1 OFF) with ``signed`` (default), else 1.
  ``normalize`` (E2VID's preprocessing) rescales each graph's non-zero cells to
  mean 0 and standard deviation 1.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torch import nn

from gmnn.models import nodes
from gmnn.models.registries import FRAME_ENCODERS


@dataclass
class EventCells:
    """Where each event of a batch lands in the frames: graph, row, column (downsampled)."""

    graph: torch.Tensor  # long [N]
    y: torch.Tensor  # long [N]
    x: torch.Tensor  # long [N]
    t: torch.Tensor  # float [N], normalised time in [0, 1)
    p: torch.Tensor  # long [N], polarity 0 / 1
    num_graphs: int
    height: int  # frame size after downsampling
    width: int

    def flat(self, channels: int, channel: torch.Tensor) -> torch.Tensor:
        """Flat index into a [G, channels, H, W] tensor for each event's ``channel``."""
        return ((self.graph * channels + channel) * self.height + self.y) * self.width + self.x


def _field(data, name: str):
    if isinstance(data, Mapping):
        return data.get(name)
    return getattr(data, name, None)


def locate_events(data, width: int, height: int, downsample: int = 1) -> EventCells:
    """The frame cells of a Data/Batch (or dict) of events on a ``width`` x ``height`` sensor.

    Reads ``pos`` [N, 3] (x / W, y / H, normalised t), ``pix`` long [N, 2] (derived
    from ``pos`` as round(x/W * W) when absent), ``batch`` [N] (absent: one graph) and
    the polarity ``p`` [N] 0/1 (absent: from ``x`` > 0 when ``x`` is polarity ±1).
    Cells are ``pix // downsample`` on frames of ceil(H / d) x ceil(W / d).
    """
    pos = _field(data, "pos")
    if pos is None or not isinstance(pos, torch.Tensor) or pos.dim() != 2 or pos.shape[1] != 3 or pos.shape[0] == 0:
        raise ValueError(f"pos: expected a tensor [N >= 1, 3] (x / W, y / H, normalised t), got "
                         f"{tuple(getattr(pos, 'shape', ())) if pos is not None else None}")
    n = pos.shape[0]
    if not bool(torch.isfinite(pos).all()):
        raise ValueError("pos: contains NaN or infinite values")
    pix = _field(data, "pix")
    if pix is None:
        scale = torch.tensor([width, height], dtype=pos.dtype, device=pos.device)
        pix = torch.round(pos[:, :2] * scale).long()
        pix = torch.minimum(pix.clamp_min(0), torch.tensor([width - 1, height - 1], device=pos.device))
    else:
        if not isinstance(pix, torch.Tensor) or pix.shape != (n, 2) or pix.dtype.is_floating_point:
            raise ValueError(f"pix: expected an integer tensor [{n}, 2] of pixel (x, y), got "
                             f"{getattr(pix, 'dtype', type(pix))} {tuple(getattr(pix, 'shape', ()))}")
        pix = pix.long()
        if bool((pix < 0).any()) or int(pix[:, 0].max()) >= width or int(pix[:, 1].max()) >= height:
            raise ValueError(f"pix: pixel coordinates outside the {width}x{height} sensor (model width/height)")
    p = _field(data, "p")
    if p is None:
        x = _field(data, "x")
        if x is None or x.dim() != 2 or x.shape != (n, 1):
            raise ValueError("p: the frame baselines need each event's polarity: a 'p' attribute [N] of 0/1 "
                             "(graphs from gmnn.data carry it) or polarity 'x' [N, 1] of -1/+1")
        p = (x[:, 0] > 0).long()
    else:
        if not isinstance(p, torch.Tensor) or p.shape != (n,):
            raise ValueError(f"p: expected a tensor [{n}] of polarities 0/1, got {tuple(getattr(p, 'shape', ()))}")
        p = p.long()
        if bool(((p != 0) & (p != 1)).any()):
            raise ValueError("p: expected polarities 0 / 1")
    batch = _field(data, "batch")
    if batch is None:
        graph = torch.zeros(n, dtype=torch.long, device=pos.device)
    else:
        if not isinstance(batch, torch.Tensor) or batch.shape != (n,) or batch.dtype.is_floating_point:
            raise ValueError(f"batch: expected an integer tensor [{n}] of graph indices")
        graph = batch.long()
        if bool((graph < 0).any()):
            raise ValueError("batch: graph indices must be >= 0")
    num_graphs = int(graph.max()) + 1
    d = int(downsample)
    t = pos[:, 2].detach()
    return EventCells(graph=graph, y=pix[:, 1] // d, x=pix[:, 0] // d, t=t, p=p, num_graphs=num_graphs,
                      height=-(-height // d), width=-(-width // d))


@FRAME_ENCODERS.register("evsegnet6")
class EVSegNetImage(nn.Module):
    """EV-SegNet's 6-channel event image: per cell and polarity count, mean and std of t."""

    def __init__(self, log_counts: bool = False):
        super().__init__()
        self.log_counts = bool(log_counts)
        self.channels = 6

    def forward(self, ev: EventCells) -> torch.Tensor:
        g, h, w = ev.num_graphs, ev.height, ev.width
        t = ev.t
        f = ev.flat(2, ev.p)  # into [G, 2, H, W]: channel = polarity
        size = g * 2 * h * w
        count = torch.zeros(size, dtype=t.dtype, device=t.device).index_add_(0, f, torch.ones_like(t))
        denom = count.clamp_min(1.0)
        mean = torch.zeros_like(count).index_add_(0, f, t) / denom
        # two passes: the spread about the cell mean, exact 0 for a lone event
        dev = t - mean[f]
        std = (torch.zeros_like(count).index_add_(0, f, dev * dev) / denom).sqrt()
        if self.log_counts:
            count = torch.log1p(count)
        shape = (g, 2, h, w)
        return torch.cat([count.view(shape), mean.view(shape), std.view(shape)], dim=1)


@FRAME_ENCODERS.register("voxel")
class VoxelGrid(nn.Module):
    """A voxel grid of ``bins`` temporal bins, bilinear in time, signed by polarity."""

    def __init__(self, bins: int = 5, signed: bool = True, normalize: bool = False):
        super().__init__()
        if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
            raise ValueError(f"bins: expected a positive integer, got {bins!r}")
        self.bins, self.signed, self.normalize = bins, bool(signed), bool(normalize)
        self.channels = bins

    def forward(self, ev: EventCells) -> torch.Tensor:
        b, g, h, w = self.bins, ev.num_graphs, ev.height, ev.width
        tb = ev.t.clamp(0.0, 1.0) * (b - 1)
        b0 = tb.floor().long().clamp(0, b - 1)
        frac = tb - b0.to(tb.dtype)
        b1 = (b0 + 1).clamp(max=b - 1)
        value = (2.0 * ev.p.to(tb.dtype) - 1.0) if self.signed else torch.ones_like(tb)
        vox = torch.zeros(g * b * h * w, dtype=tb.dtype, device=tb.device)
        vox.index_add_(0, ev.flat(b, b0), value * (1.0 - frac))
        vox.index_add_(0, ev.flat(b, b1), value * frac)  # frac = 0 when b1 == b0 (B = 1)
        vox = vox.view(g, b * h * w)
        if self.normalize:
            nz = vox != 0
            n = nz.sum(1, keepdim=True).clamp_min(1)
            mean = vox.sum(1, keepdim=True) / n
            std = (((vox - mean) * nz) ** 2).sum(1, keepdim=True).div(n).sqrt()
            vox = torch.where(nz & (std > 0), (vox - mean) / std.clamp_min(1e-12), torch.where(nz, vox - mean, vox))
        return vox.view(g, b, h, w)


def build_encoder(name: str, args=None) -> nn.Module:
    """The registered encoder ``name`` built with ``args`` (a dict; its keys checked against the
    encoder's signature, an unknown one a ConfigError naming ``<model>.encoder_args.<key>``)."""
    return nodes.build(FRAME_ENCODERS, "encoder_args", {"name": name, **dict(args or {})})
