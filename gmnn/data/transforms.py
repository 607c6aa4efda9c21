"""Training-time augmentations of event graphs.

Each augmentation is applied with its own probability and draws from the
``numpy.random.Generator`` it is given, so the same (seed, epoch, window) always gives
the same graph whatever the number of loader workers. Every change of the node set
indexes every per-node attribute (``NODE_KEYS``: ``pos``, ``x``, ``y``, ``pix``, ``p``,
``instance``) together, so labels and instance ids stay with their events.
Evaluation datasets get no augmentation at all (the data module passes ``None``).

* flips: mirror x (or y) on the sensor: ``pix`` -> W - 1 - pix, and ``pos`` recomputed
  from ``pix`` so both stay consistent;
* scale jitter: scale x and y about the sensor centre by a factor in
  [1 - s, 1 + s]; events leaving the sensor are dropped and ``pix`` becomes the pixel
  under the new position;
* time jitter: add N(0, sigma²) (sigma in units of the window) to the time coordinate,
  clipped to [0, 1);
* event drop: remove a random fraction in [0, max_fraction] of the events.
"""

from __future__ import annotations

import copy
from typing import Any, Mapping, Optional

import numpy as np
import torch
from torch_geometric.data import Data

from gmnn.config.data import AugmentConfig  # noqa: F401  (its keys and ranges; re-exported: it lived here)
from gmnn.data.graphs import NODE_KEYS

_ONE_BELOW = float(np.nextafter(np.float32(1.0), np.float32(0.0)))  # largest float32 < 1


class EventAugment:
    """Callable ``(data, rng) -> data`` applying :class:`AugmentConfig` to one graph.

    Works on NumPy views of the CPU tensors: these small element-wise ops cost
    microseconds in NumPy but milliseconds in torch when its intra-op threads
    compete for a loaded CPU (the main process when ``num_workers=0``).
    """

    def __init__(self, config: Optional[AugmentConfig] = None):
        self.config = config or AugmentConfig()

    def __repr__(self) -> str:
        return f"EventAugment({self.config})"

    def __call__(self, data: Data, rng: np.random.Generator) -> Data:
        c = self.config
        if not c.enabled:
            return data
        width, height = (int(v) for v in data.sensor_size.view(-1)[:2])
        cols = {k: data[k].numpy() for k in NODE_KEYS if k in data}
        pix = cols["pix"].copy()
        pos = cols["pos"].copy()
        keep = None  # bool mask / indices of the surviving nodes, composed lazily
        if rng.random() < c.flip_x_p:
            pix[:, 0] = (width - 1) - pix[:, 0]
        if rng.random() < c.flip_y_p:
            pix[:, 1] = (height - 1) - pix[:, 1]
        if c.scale_strength > 0 and rng.random() < c.scale_p:
            factor = rng.uniform(1.0 - c.scale_strength, 1.0 + c.scale_strength)
            centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
            scaled = np.rint((pix - centre) * factor + centre).astype(np.int64)
            inside = (scaled[:, 0] >= 0) & (scaled[:, 0] < width) & (scaled[:, 1] >= 0) & (scaled[:, 1] < height)
            if inside.any():  # never leave an empty graph
                keep = np.flatnonzero(inside)
                pix, pos = scaled[keep], pos[keep]
        pos[:, 0] = pix[:, 0].astype(np.float32) / np.float32(width)
        pos[:, 1] = pix[:, 1].astype(np.float32) / np.float32(height)
        if c.time_jitter_std > 0 and rng.random() < c.time_jitter_p:
            noise = rng.normal(0.0, c.time_jitter_std, size=pos.shape[0]).astype(np.float32)
            pos[:, 2] = np.clip(pos[:, 2] + noise, 0.0, _ONE_BELOW)
        if c.drop_max_fraction > 0 and rng.random() < c.drop_p and pos.shape[0] > 1:
            n = pos.shape[0]
            n_keep = max(1, int(round(n * (1.0 - rng.uniform(0.0, c.drop_max_fraction)))))
            sub = np.sort(rng.choice(n, size=n_keep, replace=False))  # sorted: time order kept
            keep = sub if keep is None else keep[sub]
            pix, pos = pix[sub], pos[sub]
        out = copy.copy(data)  # shallow: the per-node tensors are replaced below, the input is untouched
        out.pos = torch.from_numpy(np.ascontiguousarray(pos))
        out.pix = torch.from_numpy(np.ascontiguousarray(pix, dtype=np.int64))
        for k in NODE_KEYS:  # every other per-node attribute (x, y, p, ...) follows the kept nodes
            if k not in ("pos", "pix") and k in cols:
                out[k] = torch.from_numpy(np.ascontiguousarray(cols[k] if keep is None else cols[k][keep]))
        return out


def build_augment(cfg: Optional[Mapping[str, Any]]) -> Optional[EventAugment]:
    """An :class:`EventAugment` from ``data.augment``, or ``None`` when disabled/empty."""
    if cfg is None:
        return None
    conf = cfg if isinstance(cfg, AugmentConfig) else AugmentConfig.from_mapping(cfg)
    return EventAugment(conf) if conf.enabled else None
