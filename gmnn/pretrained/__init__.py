"""The model shipped inside the package, and the checkpoint name that stands for it.

``Segmenter.from_checkpoint("pretrained")``, ``predict.py ckpt=pretrained`` and
``evaluate.py ckpt=pretrained`` resolve the name here to the packaged file and then
load it with the normal safe loader (:func:`gmnn.training.checkpoint.load_model`),
like any other checkpoint. The file is the default object-vs-background GMNN
(``python train.py``) in fp16, written by ``python -m gmnn export``
(docs/predict.md, docs/results.md).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Union

PRETRAINED_NAME = "pretrained"
PRETRAINED_FILE = "gmnn_object_vs_background.ckpt"
MAKE_COMMAND = "python -m gmnn export"


def pretrained_path() -> Path:
    """Where the packaged checkpoint lives (whether or not it has been made)."""
    return Path(__file__).resolve().parent / PRETRAINED_FILE


def resolve_checkpoint(spec: Union[str, os.PathLike]) -> Path:
    """``"pretrained"`` -> the packaged checkpoint; any other value -> ``Path(spec)``.

    An existing file or folder named ``pretrained`` in the working directory wins over
    the name (a path is never shadowed). Raises FileNotFoundError naming the command
    that makes the packaged file when it is missing (a source checkout before
    ``python -m gmnn export`` has run).
    """
    p = Path(spec)
    if str(spec) != PRETRAINED_NAME or p.exists():
        return p
    packaged = pretrained_path()
    if not packaged.is_file():
        raise FileNotFoundError(
            f"ckpt=pretrained: the packaged checkpoint {str(packaged)!r} is missing; make it with {MAKE_COMMAND}")
    return packaged


__all__ = ["PRETRAINED_NAME", "PRETRAINED_FILE", "MAKE_COMMAND", "pretrained_path", "resolve_checkpoint"]
