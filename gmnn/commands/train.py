"""The train command: fit the configured model, then evaluate it (``evaluate: true``).

``python -m gmnn train [overrides]`` (config ``train``, docs/training.md). Training
(:func:`gmnn.training.train.fit`) and evaluation
(:func:`gmnn.evaluation.evaluate.evaluate_checkpoints`) are layers that do not import each
other; this command chains them.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Dict, Optional

import hydra
from omegaconf import DictConfig, OmegaConf

import gmnn.config  # noqa: F401  (stores the typed configs in Hydra's ConfigStore before it composes)
from gmnn.commands import checked_or_exit, prog, quote_overrides
from gmnn.training.config import CONFIG_DIR
from gmnn.training.launchers import register

register()  # hydra/launcher=submitit_slurm with the project's defaults (before Hydra composes)


def train(cfg: DictConfig, out: Optional[Path] = None) -> Dict[str, Any]:
    """Fit (:func:`gmnn.training.train.fit`), then, unless ``evaluate: false``, score the
    report's splits (val, known = test_known, unknown) and write the report. Returns fit's
    dict plus, when evaluated, ``report`` (paths of the report files) and ``evaluation``
    (its numbers). ``out``: the folder :func:`gmnn.training.train.prepare_run` returned."""
    from gmnn.training.train import fit

    result, datamodule, is_global_zero = fit(cfg, out)
    if cfg.get("evaluate", True) and is_global_zero:
        from gmnn.evaluation.evaluate import evaluate_checkpoints

        best = result["best_checkpoint"]
        if not best:
            raise RuntimeError(f"training wrote no checkpoint under {Path(result['output_dir']) / 'checkpoints'}; "
                               "cannot evaluate (set evaluate=false)")
        report_cfg = OmegaConf.to_container(cfg.report, resolve=True) if cfg.get("report") else {}
        ev = evaluate_checkpoints([best], datamodule=datamodule, report_cfg=report_cfg,
                                  out_dir=Path(result["output_dir"]) / "report", names=[result["variant"]])
        result["report"] = ev["files"]
        result["evaluation"] = ev["summary"]
    return result


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def app(cfg: DictConfig) -> float:
    from gmnn.training.train import prepare_run
    from gmnn.usage import USER_ERRORS, fail

    try:
        out = prepare_run(cfg)  # config checks, plugins and the run folder: a mistake is one line, exit 2
    except USER_ERRORS as exc:
        fail(prog(), exc)
    from gmnn.training.module import NonFiniteLossError

    try:
        result = train(cfg, out=out)
    except NonFiniteLossError as exc:  # the run diverged: say where and why, without a traceback
        print(f"{prog()}: error: {exc}", file=sys.stderr)
        sys.exit(1)
    # the value a Hydra sweeper would optimise
    return float(result["metrics"].get("val/miou", float("nan")))


def main() -> None:
    """The command line: ``sys.argv`` made readable for Hydra (:func:`quote_overrides`) and its
    config checked (:func:`checked_or_exit`), then the app."""
    quote_overrides()
    checked_or_exit("train")  # the config composed and checked before Hydra starts: a mistake is one line, exit 2
    app()


if __name__ == "__main__":
    main()
