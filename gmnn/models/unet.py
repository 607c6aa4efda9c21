"""The U-Net backbone shared by every variant: stem, 4 x (down + blocks), MLP, 4 x (up + blocks).

Each resolution queries kNN once (a :class:`Neighbourhood` at the largest k
that its blocks and its transition down need); the decoder blocks of a
resolution reuse the encoder's map, and transition down takes its rows from it.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import List, Optional, Sequence

import torch
from torch import nn

from gmnn.models import nodes
from gmnn.models.layers import LinearUnit, check_channels, make_norm
from gmnn.models.neighbourhood import Neighbourhood
from gmnn.models.pointmixer_layers import GlobalMid
from gmnn.models.transitions import DOWN, UP
from gmnn.models.registries import BACKBONES, MIXERS


class MixerBlock(nn.Module):
    """Residual mixer block: Linear-norm-ReLU, mixer, mix_norm-ReLU, Linear-norm, + x, ReLU.

    ``mix_norm`` normalises the mixer's output: set-level features, which at coarse
    resolutions (k close to the graph size) are nearly the same for every node of a
    graph; LayerNorm (per node) keeps BatchNorm's few-graphs-per-batch statistics
    away from them (docs/models.md, "Normalisation").
    """

    def __init__(self, channels: int, mixer, levels: Sequence[int], mixer_kwargs: Optional[dict] = None,
                 norm: str = "batch", mix_norm: str = "layer", context: Optional[dict] = None):
        super().__init__()
        self.pre = LinearUnit(channels, channels, norm)
        # mixer: a MIXERS node ({name, ...its arguments} or a name; mixer_kwargs: more of its arguments);
        # context: the backbone's shared values, passed where the mixer's signature names them
        node = {"name": mixer, **(mixer_kwargs or {})} if isinstance(mixer, str) else {**mixer, **(mixer_kwargs or {})}
        self.mixer = nodes.build(MIXERS, "mixer", node, channels, list(levels), context={**(context or {}), "norm": norm})
        k = getattr(self.mixer, "k_max", None)
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"mixer {mixer!r}: expected an integer attribute k_max >= 0 "
                             f"(the neighbours it reads), got {k!r}")
        self.mid = nn.Sequential(make_norm(mix_norm, channels), nn.ReLU(inplace=True))
        self.post = LinearUnit(channels, channels, norm, act=False)

    # torch.compile the blocks at least this wide (the coarse resolutions, where a block is
    # hundreds of small operators: docs/benchmarks.md, issue 30); None: eager everywhere, the
    # default and the reference. No config key (benchmarks, switch_ab.py); where compiling fails
    # (no C++ compiler) the blocks run eager from then on.
    compile_from: Optional[int] = None
    _compiled = None     # the compiled forward, shared by every block (parameters are its inputs)

    @property
    def k_max(self) -> int:
        return self.mixer.k_max

    def forward(self, x: torch.Tensor, nbrs: Neighbourhood) -> torch.Tensor:
        if self.compile_from is not None and x.shape[1] >= self.compile_from and MixerBlock._compiled is not False:
            return self._compiled_forward(x, nbrs)
        return self._forward(x, nbrs)

    def _compiled_forward(self, x: torch.Tensor, nbrs: Neighbourhood) -> torch.Tensor:
        if MixerBlock._compiled is None:
            MixerBlock._compiled = torch.compile(MixerBlock._forward)
        nbrs.prepare(self.k_max)   # the map's derived tensors outside the compiled region (no graph breaks)
        try:
            return MixerBlock._compiled(self, x, nbrs)
        except Exception as err:   # inductor needs a C++ compiler: without one, eager (the same numbers)
            warnings.warn(f"MixerBlock.compile_from: torch.compile failed ({type(err).__name__}: {err}); "
                          "the blocks run eager", RuntimeWarning, stacklevel=2)
            MixerBlock._compiled = False
            return self._forward(x, nbrs)

    def _forward(self, x: torch.Tensor, nbrs: Neighbourhood) -> torch.Tensor:
        y = self.mixer(self.pre(x), nbrs)
        if y.shape != x.shape:
            raise ValueError(f"mixer {type(self.mixer).__name__}: returned shape {tuple(y.shape)}, "
                             f"expected {tuple(x.shape)}")
        return torch.relu(x + self.post(self.mid(y)))


class Stage(nn.Sequential):
    def k_max(self) -> int:
        return max([b.k_max for b in self] or [0])

    def forward(self, x, nbrs):  # type: ignore[override]
        for block in self:
            x = block(x, nbrs)
        return x


def stage_norms(norm, stages: int) -> List[str]:
    """``norm`` as one kind per resolution (a single kind applies to all)."""
    return _stage_norms("norm", norm, stages)


def _stage_norms(name: str, norm, stages: int) -> List[str]:
    if isinstance(norm, str):
        return [norm] * stages
    norms = list(norm) if isinstance(norm, (list, tuple)) else None
    if norms is None or len(norms) != stages or not all(isinstance(n, str) for n in norms):
        raise ValueError(f"{name}: expected a norm kind (batch, layer, none) or a list of {stages} of them "
                         f"(one per resolution), got {norm!r}")
    return norms


MIDS = ("mlp", "global")


def stage_level_lists(levels, stage_levels, stages: int) -> List[List[int]]:
    """The level list of each resolution: ``stage_levels`` (one list per resolution) or ``levels`` everywhere."""
    if stage_levels is None:
        return [list(levels)] * stages
    rows = list(stage_levels) if isinstance(stage_levels, (list, tuple)) else None
    if rows is None or len(rows) != stages or not all(isinstance(r, (list, tuple)) and len(r) for r in rows):
        raise ValueError(f"stage_levels: expected {stages} non-empty level lists (one per resolution), "
                         f"got {stage_levels!r}")
    return [list(r) for r in rows]


def _own_levels(node, lv: List[List[int]]):
    """(the node without ``levels``, the level list of each resolution: the node's own, else ``lv``)."""
    if isinstance(node, Mapping) and node.get("levels") is not None:
        rest = {k: v for k, v in node.items() if k != "levels"}
        return rest, [list(node["levels"])] * len(lv)
    return node, lv


def _check_list(name: str, value, length: int, minimum: int) -> List[int]:
    value = list(value)
    if len(value) != length or any(isinstance(v, bool) or not isinstance(v, int) or v < minimum for v in value):
        raise ValueError(f"{name}: expected {length} integers >= {minimum}, got {value!r}")
    return value


@BACKBONES.register("unet")
class UNet(nn.Module):
    """Encoder-decoder over resolutions 0 (all events) .. S-1 (coarsest); the backbone ``unet``.

    ``mixer``, ``down``, ``up``: nodes of ``MIXERS``, ``DOWN``, ``UP`` ({name, ...its own
    arguments}); ``levels``, ``weights``, ``learnable_weights``, ``share_planes``, ``norm``
    and ``mix_norm`` are shared: each part gets those its signature names
    (:mod:`gmnn.models.nodes`), a key of its node overriding them (``down: {name: mix,
    levels: [...], weights: [...]}`` fixes the transitions' own levels, as the k-set
    ablation does).

    ``norm`` (node-wise linear units) and ``mix_norm`` (units on aggregated, set-level
    features: after each mixer, after the aggregation of a transition down, on the coarse
    features a transition up sends) are one kind for all or one per resolution: resolution
    s's blocks and the transitions into it use entry s (the stem entry 0, the middle MLP the
    last).

    ``stage_levels`` (one level list per resolution; default ``levels`` everywhere)
    gives resolution s's blocks and the transitions into it their levels (PointMixer:
    k = 8 at full resolution, 16 below). ``mid``: ``mlp`` (Linear-norm-ReLU) or
    ``global`` (PointMixer's: features concatenated with a transform of their graph's mean).
    """

    NODES = {"mixer": MIXERS, "down": DOWN, "up": UP}  # the arguments that are parts' nodes (nodes.skeleton)

    def __init__(self, in_channels: int, widths: Sequence[int] = (32, 64, 128, 256, 512),
                 enc_blocks: Sequence[int] = (0, 1, 1, 1, 1), dec_blocks: Sequence[int] = (1, 1, 1, 1, 0),
                 levels: Sequence[int] = (16, 32, 48, 64), weights: Optional[Sequence[float]] = None,
                 learnable_weights: bool = False, share_planes: int = 8,
                 stage_levels: Optional[Sequence[Sequence[int]]] = None, mixer="ccm", down="mix", up="reuse",
                 mid: str = "mlp", norm="batch", mix_norm="layer", knn_backend: str = "auto"):
        super().__init__()
        check_channels("in_channels (incl. the 3 positions)", in_channels)
        widths = list(widths)
        if len(widths) < 2:
            raise ValueError(f"widths: expected at least 2 resolutions, got {widths!r}")
        S = len(widths)
        widths = _check_list("widths", widths, S, 1)
        enc_blocks = _check_list("enc_blocks", enc_blocks, S, 0)
        dec_blocks = _check_list("dec_blocks", dec_blocks, S, 0)
        self.widths, self.knn_backend = widths, knn_backend
        self.norms = norms = stage_norms(norm, S)
        self.mix_norms = mnorms = _stage_norms("mix_norm", mix_norm, S)
        lv = stage_level_lists(levels, stage_levels, S)
        shared = {"weights": weights, "share_planes": share_planes}
        # a down / up node may hold its own levels: the transitions then keep them whatever
        # the mixers' levels are (the k-set ablation varies only the CCM levels)
        down, down_lv = _own_levels(down, lv)
        up, up_lv = _own_levels(up, lv)

        def stage(s, n):
            return Stage(*[MixerBlock(widths[s], mixer, lv[s], None, norms[s], mnorms[s],
                                      {**shared, "learnable_weights": learnable_weights}) for _ in range(n)])

        self.stem = LinearUnit(in_channels, widths[0], norms[0])
        self.enc = nn.ModuleList([stage(s, enc_blocks[s]) for s in range(S)])
        # the transition into resolution s + 1 uses that resolution's levels, the one into s those of s
        self.down = nn.ModuleList([nodes.build(DOWN, "down", down, widths[s], widths[s + 1], down_lv[s + 1], context={
            **shared, "learnable_weights": learnable_weights, "norm": norms[s + 1], "mix_norm": mnorms[s + 1]})
            for s in range(S - 1)])
        if mid not in MIDS:
            raise ValueError(f"mid: expected one of {MIDS}, got {mid!r}")
        self.mid = LinearUnit(widths[-1], widths[-1], norms[-1]) if mid == "mlp" else GlobalMid(widths[-1], norms[-1])
        self.up = nn.ModuleList([nodes.build(UP, "up", up, widths[s + 1], widths[s], up_lv[s], context={
            **shared, "norm": norms[s], "mix_norm": mnorms[s]}) for s in range(S - 1)])
        self.dec = nn.ModuleList([stage(s, dec_blocks[s]) for s in range(S)])
        self.stage_k = [max(self.enc[s].k_max(), self.dec[s].k_max(),
                            self.down[s].k_max if s < S - 1 else 0) for s in range(S)]

    @property
    def out_channels(self) -> int:
        return self.widths[0]

    def forward(self, feat: torch.Tensor, pos: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
        S = len(self.widths)
        nbrs = Neighbourhood.query(pos, batch, self.stage_k[0], backend=self.knn_backend)
        x = self.enc[0](self.stem(feat), nbrs)
        skips, downs = [(x, nbrs)], []
        for s in range(1, S):
            x, down = self.down[s - 1](x, nbrs)
            nbrs = Neighbourhood.query(down.pos, down.batch, self.stage_k[s], backend=self.knn_backend)
            x = self.enc[s](x, nbrs)
            skips.append((x, nbrs))
            downs.append(down)
        x = self.mid(x, nbrs.batch) if isinstance(self.mid, GlobalMid) else self.mid(x)
        x = self.dec[S - 1](x, nbrs)
        for s in range(S - 2, -1, -1):
            skip, nbrs = skips[s]
            x = self.up[s](x, skip, downs[s], nbrs)
            x = self.dec[s](x, nbrs)
        return x
