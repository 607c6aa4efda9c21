"""``python predict.py key=value ...``: the config checks and the call behind the entry point."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List

from gmnn.config.predict import PredictConfig


def predict_config(cfg) -> PredictConfig:
    """The predict config (a composed one, or a plain dict of its keys) as a
    :class:`gmnn.config.predict.PredictConfig`: an unknown key or a bad value raises
    :class:`gmnn.config.ConfigError` naming it (and the nearest key)."""
    from omegaconf import OmegaConf

    from gmnn.config import check

    node = cfg if OmegaConf.is_config(cfg) else OmegaConf.create(dict(cfg))
    node = OmegaConf.masked_copy(node, [k for k in node if k != "hydra"])
    for key in ("ckpt", "input"):
        if key not in node or OmegaConf.is_missing(node, key) or node[key] in (None, ""):
            raise ValueError(f"{key}: required; pass {key}=PATH (python predict.py ckpt=model.ckpt input=recording.h5)")
    check(node, "predict")  # keys, types and ranges (gmnn/config/predict.py)
    merged = OmegaConf.merge(OmegaConf.structured(PredictConfig), node)
    return OmegaConf.to_object(merged)


def run(cfg) -> List[Dict[str, Any]]:
    """Predict ``cfg.input`` with the checkpoint ``cfg.ckpt`` (keys of conf/predict.yaml)."""
    from gmnn.inference.recording import plan_outputs, predict_plan

    c = predict_config(cfg)
    threads, plots_dir = c.threads, c.plots_dir
    # files first: a wrong path or an existing output fails in a second, before torch loads
    plan = plan_outputs(c.input, c.output, c.format, c.overwrite)
    from gmnn.inference.segmenter import Segmenter

    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    seg = Segmenter.from_checkpoint(c.ckpt, device=c.device, window_ms=c.window_ms, stride_ms=c.stride_ms, n_max=c.n_max,
                                    subsample=c.subsample, batch_size=c.batch_size, rule=c.rule, rescale=c.rescale,
                                    plugins=list(c.plugins))

    def plots_for(i: Path) -> Dict[str, Any]:
        return {"plots_dir": (Path(plots_dir) / i.stem if len(plan) > 1 else plots_dir) if plots_dir else None}

    return predict_plan(seg, plan, overwrite=c.overwrite, per_input=plots_for, chunk_size=c.chunk_size or None,
                        probs=c.probs, progress=c.progress, sensor_size=c.sensor_size, plots=c.plots,
                        plot_window=c.plot_window, plot_max_points=c.plot_max_points, plot_frames=c.plot_frames)


__all__ = ["run", "predict_config"]
