"""The evaluate command: score checkpoints and write the report.

``python -m gmnn evaluate ckpt=... [data=...] [out_dir=...]`` (config ``eval``,
docs/evaluation.md).
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

import gmnn.config  # noqa: F401  (stores the typed configs in Hydra's ConfigStore before it composes)
from gmnn.commands import checked_or_exit, prog, quote_overrides
from gmnn.training.config import CONFIG_DIR


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="eval")
def app(cfg: DictConfig) -> None:
    from gmnn.evaluation.evaluate import check_eval_config, evaluate
    from gmnn.usage import USER_ERRORS, fail

    try:
        check_eval_config(cfg)  # keys, checkpoints and plugins: a mistake is one line, exit 2
    except USER_ERRORS as exc:
        fail(prog(), exc)
    result = evaluate(cfg)
    print(f"report: {result['files']['markdown']}")


def main() -> None:
    """The command line: ``sys.argv`` made readable for Hydra (:func:`quote_overrides`) and its
    config checked (:func:`checked_or_exit`), then the app."""
    quote_overrides()
    checked_or_exit("eval")  # the config composed and checked before Hydra starts: a mistake is one line, exit 2
    app()


if __name__ == "__main__":
    main()
