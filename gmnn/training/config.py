"""Where the Hydra config tree lives, and composing it without ``@hydra.main``.

The tree ships inside the package, ``gmnn/conf/`` (the repository's top-level ``conf`` is
a link to it, the user's view), so an installed wheel has its configs wherever it is run
from; ``GMNN_CONFIG_DIR`` points elsewhere.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Optional, Sequence

CONFIG_DIR = Path(os.environ.get("GMNN_CONFIG_DIR") or Path(__file__).resolve().parents[1] / "conf")

_RUN_ID = uuid.uuid4().hex[:6]


def run_id() -> str:
    """A random tag fixed for this process: the ``${run_id:}`` of conf/train.yaml's run
    folders, so two runs started in the same second get folders of their own."""
    return _RUN_ID


def _register_resolvers() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("run_id"):
        OmegaConf.register_new_resolver("run_id", run_id)


_register_resolvers()


def compose(config_name: str = "train", overrides: Sequence[str] = (), config_dir: Optional[Path] = None, return_hydra_config: bool = False):
    """The config ``config_name`` with ``overrides`` (Hydra's compose API), e.g.
    ``compose("train", ["model=gmnn", "output_dir=/tmp/run"])``. Clears Hydra's global
    state before and after, so it can be called repeatedly."""
    from hydra import compose as _compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    import gmnn.config  # noqa: F401  (stores the typed configs in Hydra's ConfigStore)
    from gmnn.training.launchers import register

    register()  # hydra/launcher=submitit_slurm with the project's defaults
    d = Path(config_dir or CONFIG_DIR)
    if not (d / f"{config_name}.yaml").is_file():
        raise FileNotFoundError(f"config {config_name!r}: no {config_name}.yaml in {str(d)!r} (set GMNN_CONFIG_DIR)")
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(d), version_base="1.3"):
            return _compose(config_name=config_name, overrides=list(overrides), return_hydra_config=return_hydra_config)
    finally:
        GlobalHydra.instance().clear()


__all__ = ["CONFIG_DIR", "compose", "run_id"]
