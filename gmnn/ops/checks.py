"""Argument checks shared by the operators: a clear ValueError naming the argument."""

from __future__ import annotations

from typing import Optional

import torch


def check_pos(name: str, pos: torch.Tensor) -> torch.Tensor:
    if not isinstance(pos, torch.Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor of shape [N, D], got {type(pos).__name__}")
    if pos.dim() != 2:
        raise ValueError(f"{name}: expected shape [N, D], got {tuple(pos.shape)}")
    if not pos.is_floating_point():
        raise ValueError(f"{name}: expected a floating-point tensor, got dtype {pos.dtype}")
    if pos.numel() and not bool(torch.isfinite(pos).all()):
        bad = int((~torch.isfinite(pos)).any(dim=1).sum())
        raise ValueError(f"{name}: {bad} row(s) hold non-finite values (NaN or inf); positions must be finite")
    return pos


def check_batch(name: str, batch: Optional[torch.Tensor], n: int, device=None) -> torch.Tensor:
    """Return a valid, sorted graph-index vector of length ``n`` (zeros when None)."""
    if batch is None:
        return torch.zeros(n, dtype=torch.long, device=device)
    if not isinstance(batch, torch.Tensor) or batch.dim() != 1:
        raise ValueError(f"{name}: expected a 1-D LongTensor of graph indices, got "
                         f"{type(batch).__name__} {tuple(getattr(batch, 'shape', ()))}")
    if batch.dtype not in (torch.int64, torch.int32):
        raise ValueError(f"{name}: expected an integer tensor, got dtype {batch.dtype}")
    if batch.numel() != n:
        raise ValueError(f"{name}: has {batch.numel()} entries but the positions have {n} rows")
    if n:
        if bool((batch < 0).any()):
            raise ValueError(f"{name}: graph indices must be >= 0")
        if bool((batch[1:] < batch[:-1]).any()):
            raise ValueError(f"{name}: must be sorted in non-decreasing order (as torch_geometric's Batch makes it)")
    return batch.long()


def check_k(k) -> int:
    if isinstance(k, bool) or not isinstance(k, int) or k <= 0:
        raise ValueError(f"k: expected a positive integer, got {k!r}")
    return k


def check_ratio(ratio) -> float:
    try:
        r = float(ratio)
    except (TypeError, ValueError):
        raise ValueError(f"ratio: expected a number in (0, 1], got {ratio!r}") from None
    if not (0.0 < r <= 1.0):
        raise ValueError(f"ratio: expected a number in (0, 1], got {ratio!r}")
    return r
