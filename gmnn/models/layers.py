"""Small building blocks shared by every variant: node normalisation, linear units."""

from __future__ import annotations

from typing import List

import torch
from torch import nn
from torch.nn import functional as F

NORMS = ("batch", "layer", "none")


class NodeBatchNorm(nn.BatchNorm1d):
    """BatchNorm1d over the nodes of a batch ([N, C]).

    In training mode a batch holding a single node has no variance to normalise
    by (``nn.BatchNorm1d`` raises); this one then normalises with the running
    statistics instead, as in eval mode, so graphs of one event still train.
    Eval mode uses the running statistics: outputs of one node never depend on
    the other nodes or graphs of the batch (batch-size-1 inference is exact).
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training and x.shape[0] <= 1:
            return nn.functional.batch_norm(x, self.running_mean, self.running_var, self.weight, self.bias,
                                            False, 0.0, self.eps)
        return super().forward(x)


def make_norm(kind: str, channels: int) -> nn.Module:
    """``batch`` (BatchNorm over nodes), ``layer`` (LayerNorm over channels) or ``none``."""
    if kind == "batch":
        return NodeBatchNorm(channels)
    if kind == "layer":
        return nn.LayerNorm(channels)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"norm: expected one of {NORMS}, got {kind!r}")


class EdgeNorm(nn.Module):
    """A node norm applied to per-edge features [..., C] (flattened to [E, C])."""

    def __init__(self, kind: str, channels: int):
        super().__init__()
        self.norm = make_norm(kind, channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x.reshape(-1, x.shape[-1])).view(x.shape)


def linear_norm(linear: nn.Linear, norm: nn.Module, x: torch.Tensor, repeat_last: int = 0) -> torch.Tensor:
    """``norm(linear(x))`` for a bias-free linear on few input channels (positions: 3).

    With a node batch norm the output's batch statistics follow from x's first two
    moments (mean W mu, variance diag(W S W^T), S x's [D, D] covariance), so the
    norm folds into the linear's weights: one product over the rows instead of the
    product, the norm and the norm's backward, each a slow pass over [E, 3] on CPU.
    The same function of x and of the parameters (gradients included); the running
    statistics are updated as ``nn.BatchNorm1d`` does. Other norms run as they are.

    ``repeat_last``: the batch statistics count every row of x's last column (x [..., m, D])
    that many times more, as if x went on with those copies (the padded slots that a map
    trimmed to :meth:`Neighbourhood.width` leaves out); the output covers x alone.
    """
    bn = norm.norm if isinstance(norm, EdgeNorm) else norm
    flat = x.reshape(-1, x.shape[-1])
    batch_stats = isinstance(bn, nn.BatchNorm1d) and (bn.training or not bn.track_running_stats)
    last = x[..., -1, :].reshape(-1, x.shape[-1]) if repeat_last and batch_stats else None
    e = flat.shape[0] + (0 if last is None else repeat_last * last.shape[0])
    if not isinstance(bn, nn.BatchNorm1d) or linear.bias is not None or (bn.training and e <= 1):
        if last is None:
            return norm(linear(x))
        y = norm(linear(torch.cat([flat, last.repeat(repeat_last, 1)])))
        return y[: flat.shape[0]].view(*x.shape[:-1], -1)
    w = linear.weight
    if batch_stats:
        # moments in float64: float32 sums over ~1e6 rows, less their mean, lose digits
        wide = flat.double()
        total, second = wide.sum(0), wide.t().mm(wide)
        if last is not None:
            extra = last.double()
            total, second = total + repeat_last * extra.sum(0), second + repeat_last * extra.t().mm(extra)
        mean = total / e
        cov = second / e - mean[:, None] * mean[None, :]
        w64 = w.double()
        mu = w64.mv(mean).to(w.dtype)
        var = ((w64 @ cov) * w64).sum(1).clamp_min(0).to(w.dtype)
        if bn.training and bn.track_running_stats:
            _update_running(bn, mu, var, e)
    else:
        mu, var = bn.running_mean, bn.running_var
    scale = torch.rsqrt(var + bn.eps)
    if bn.affine:
        scale = scale * bn.weight
    shift = -mu * scale
    if bn.affine:
        shift = shift + bn.bias
    return F.linear(x, w * scale[:, None], shift)


@torch.no_grad()
def _update_running(bn: nn.BatchNorm1d, mu: torch.Tensor, var: torch.Tensor, rows: int) -> None:
    """nn.BatchNorm1d's update: momentum (or the cumulative mean when momentum is None), unbiased variance."""
    bn.num_batches_tracked.add_(1)
    m = 1.0 / float(bn.num_batches_tracked) if bn.momentum is None else bn.momentum
    bn.running_mean.mul_(1 - m).add_(mu.detach(), alpha=m)
    bn.running_var.mul_(1 - m).add_(var.detach() * (rows / (rows - 1)), alpha=m)


class LinearUnit(nn.Sequential):
    """Linear -> norm -> ReLU (the channel-mixing unit of stems and transitions)."""

    def __init__(self, in_channels: int, out_channels: int, norm: str = "batch", act: bool = True):
        layers = [nn.Linear(in_channels, out_channels, bias=norm == "none"), make_norm(norm, out_channels)]
        if act:
            layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


def row_chunks(n: int, k: int, chunk_edges: int) -> List[slice]:
    """Row slices of about ``chunk_edges`` edges each for n rows of k neighbours (one slice
    when ``chunk_edges <= 0`` or everything fits): the inference path's cache-sized pieces."""
    if chunk_edges <= 0 or n * k <= chunk_edges:
        return [slice(0, n)]
    rows = max(1, chunk_edges // max(k, 1))
    return [slice(r, min(n, r + rows)) for r in range(0, n, rows)]


def check_channels(name: str, value, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return value


def heads_for(channels: int, share_planes: int) -> int:
    """Number of score heads: one score per group of ``share_planes`` channels."""
    check_channels("share_planes", share_planes)
    if channels % share_planes:
        raise ValueError(f"share_planes: {share_planes} must divide the width {channels}")
    return channels // share_planes
