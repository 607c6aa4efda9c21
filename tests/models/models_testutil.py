"""Helpers for the model tests: tiny configurations and random graphs."""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import OmegaConf
from torch_geometric.data import Batch, Data

TINY = dict(widths=[8, 16, 16, 32, 32], head_hidden=8)
CONF = Path(__file__).resolve().parents[2] / "conf"


def _model_file(name: str):
    """conf/model/<name>.yaml over the configs of its defaults list, as Hydra composes it."""
    node = OmegaConf.load(CONF / "model" / f"{name}.yaml")
    parents = [d for d in node.pop("defaults", []) if d != "_self_"]
    return OmegaConf.merge(*[_model_file(p) for p in parents], node)


def model_yaml(name: str, **over):
    """conf/model/<name>.yaml (over its defaults) with overrides merged in (not resolved)."""
    return OmegaConf.merge(_model_file(name), OmegaConf.create(over))


def graph(n: int, seed: int = 0, dtype=torch.float32, x_dim: int = 0) -> Data:
    g = torch.Generator().manual_seed(seed)
    d = Data(pos=torch.rand(n, 3, generator=g, dtype=torch.float64).to(dtype))
    if x_dim:
        d.x = torch.randn(n, x_dim, generator=g, dtype=torch.float64).to(dtype)
    return d


def batch_of(*sizes: int, seed: int = 0, dtype=torch.float32, x_dim: int = 0) -> Batch:
    return Batch.from_data_list([graph(n, seed + i, dtype, x_dim) for i, n in enumerate(sizes)])


def randomise_norms(model: torch.nn.Module, seed: int = 0) -> None:
    """Give BatchNorm layers non-trivial running statistics (eval mode then is not the identity)."""
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g, dtype=torch.float64) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g, dtype=torch.float64) + 0.5)
