"""``python predict.py key=value ...``: the config checks and the call behind the entry point."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Mapping

from gmnn.plain import to_plain

PREDICT_KEYS = ("ckpt", "input", "output", "format", "overwrite", "device", "window_ms", "stride_ms", "n_max",
                "subsample", "batch_size", "rule", "chunk_size", "probs", "rescale", "sensor_size", "progress", "plots",
                "plots_dir", "plot_window", "plot_max_points", "plot_frames", "threads", "plugins")


def _plain(cfg) -> Dict[str, Any]:
    """The predict config as a plain dict (:func:`gmnn.plain.to_plain`), its keys checked."""
    out = {k: v for k, v in dict(to_plain(cfg, "config", strict=False)).items() if k != "hydra"}
    for key in ("ckpt", "input"):
        if out.get(key) in (None, "???", ""):
            raise ValueError(f"{key}: required; pass {key}=PATH (python predict.py ckpt=model.ckpt input=recording.h5)")
    unknown = sorted(set(out) - set(PREDICT_KEYS))
    if unknown:
        raise ValueError(f"config: unknown key(s) {unknown}; known: {', '.join(PREDICT_KEYS)}")
    return out


def _flag(cfg: Mapping[str, Any], key: str, default: bool = False) -> bool:
    v = cfg.get(key, default)
    if not isinstance(v, bool):
        raise ValueError(f"{key}: expected true or false, got {v!r}")
    return v


def run(cfg) -> List[Dict[str, Any]]:
    """Predict ``cfg.input`` with the checkpoint ``cfg.ckpt`` (keys of conf/predict.yaml)."""
    from gmnn.inference.recording import plan_outputs, predict_plan
    from gmnn.schema import check_config

    c = _plain(cfg)
    check_config(c, "predict")  # types and ranges of every key (gmnn/schema.py)
    overwrite, probs, rescale = _flag(c, "overwrite"), _flag(c, "probs"), _flag(c, "rescale")
    progress, plots = _flag(c, "progress", True), _flag(c, "plots")
    sensor = c.get("sensor_size")
    if sensor is not None and (not isinstance(sensor, (list, tuple)) or len(sensor) != 2):
        raise ValueError(f"sensor_size: expected [width, height], got {sensor!r}")
    chunk = c.get("chunk_size", 250_000)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 0:
        raise ValueError(f"chunk_size: expected a number of events >= 0 (0: read whole), got {chunk!r}")
    threads = c.get("threads")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads: expected a positive number of CPU threads or null, got {threads!r}")
    # files first: a wrong path or an existing output fails in a second, before torch loads
    plan = plan_outputs(c["input"], c.get("output"), c.get("format"), overwrite)
    from gmnn.inference.segmenter import Segmenter

    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    seg = Segmenter.from_checkpoint(c["ckpt"], device=c.get("device", "cpu"), window_ms=c.get("window_ms"),
                                    stride_ms=c.get("stride_ms"), n_max=c.get("n_max"), subsample=c.get("subsample"),
                                    batch_size=c.get("batch_size", 8), rule=c.get("rule", "latest"), rescale=rescale,
                                    plugins=list(c.get("plugins") or []))
    plots_dir = c.get("plots_dir")

    def plots_for(i: Path) -> Dict[str, Any]:
        return {"plots_dir": (Path(plots_dir) / i.stem if len(plan) > 1 else plots_dir) if plots_dir else None}

    return predict_plan(seg, plan, overwrite=overwrite, per_input=plots_for, chunk_size=chunk or None, probs=probs,
                        progress=progress, sensor_size=sensor, plots=plots, plot_window=c.get("plot_window"),
                        plot_max_points=c.get("plot_max_points", 50_000), plot_frames=c.get("plot_frames", 40))


__all__ = ["run", "PREDICT_KEYS"]
