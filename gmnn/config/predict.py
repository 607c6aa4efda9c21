"""The ``predict`` config (:class:`PredictConfig`): ``python predict.py`` /
``python -m gmnn predict`` (docs/predict.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional

from omegaconf import MISSING

from gmnn.config.checks import MODULES, NONNEG_INT, POS_INT, STR, Spec, list_of, number, one_of, setting
from gmnn.config.data import SUBSAMPLE

THREADS = Spec(lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1, "a positive number of CPU threads")


@dataclass
class PredictConfig:
    ckpt: str = setting(MISSING, STR)  # a checkpoint written by train.py (pretrained: the packaged model)
    input: str = setting(MISSING, STR)  # a recording of any format read_events knows, an ESD condition folder, or a folder
    output: Optional[str] = setting(None, STR)  # null: <input stem>.pred.<format> beside the input (a folder: <folder>_pred/)
    format: Optional[str] = setting(None, STR)  # a registered prediction format (h5 | csv | npz); null: output's suffix, else h5
    overwrite: bool = False  # replace an existing output
    device: str = setting("cpu", STR)  # cpu | cuda | cuda:N | auto
    window_ms: Optional[float] = setting(None, number(0, lo_open=True))  # T; null: the checkpoint's data config
    stride_ms: Optional[float] = setting(None, number(0, lo_open=True))  # null: the checkpoint's (default T)
    n_max: Optional[int] = setting(None, POS_INT)  # graph nodes per window; null: the checkpoint's
    subsample: Optional[str] = setting(None, SUBSAMPLE)  # recent | uniform; null: the checkpoint's
    batch_size: int = setting(8, POS_INT)  # windows per forward pass
    rule: str = setting("latest", one_of("latest", "mean"))  # which window labels an event (docs/predict.md)
    chunk_size: int = setting(250_000, NONNEG_INT)  # events read per HDF5 slice (bounded memory); 0: read whole
    probs: bool = False  # also write the class probabilities of every event
    rescale: bool = False  # accept a recording from another sensor size (normalise by its own size)
    sensor_size: Optional[List[int]] = setting(None, list_of(POS_INT, length=2))  # [W, H] for files that do not say
    progress: bool = True  # tqdm bar with events per second
    threads: Optional[int] = setting(None, THREADS)  # torch CPU threads; null: torch's default. On a busy CPU, 1 is steadier
    plugins: List[str] = setting(factory=list, check=MODULES)  # a checkpoint's own plugin list is never imported unasked
    plots: bool = False  # also draw window_<k>.png, window_<k>_3d.html and stream.gif
    plots_dir: Optional[str] = setting(None, STR)  # null: <output stem>_plots/ beside the output
    plot_window: Optional[int] = setting(None, NONNEG_INT)  # window to draw; null: the middle one
    plot_max_points: int = setting(50_000, POS_INT)  # events in the 3-D view / the animation at most
    plot_frames: int = setting(40, POS_INT)  # frames of the animation


__all__ = ["PredictConfig"]
