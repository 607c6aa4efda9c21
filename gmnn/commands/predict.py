"""The predict command: per-event labels of recordings with a trained model.

``python -m gmnn predict ckpt=PATH input=REC [output=PATH] [format=h5|csv|npz]
[device=cpu|cuda|auto] ...`` (config ``predict``, docs/predict.md), over
:func:`gmnn.inference.cli.run`.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

import gmnn.config  # noqa: F401  (stores the typed configs in Hydra's ConfigStore before it composes)
from gmnn.commands import checked_or_exit, prog, quote_overrides
from gmnn.training.config import CONFIG_DIR


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="predict")
def app(cfg: DictConfig) -> None:
    from gmnn.inference.cli import run
    from gmnn.inference.recording import RecordingsFailed
    from gmnn.usage import USER_ERRORS, fail

    try:
        run(cfg)
    except RecordingsFailed as exc:  # a folder: the other recordings were predicted
        print(f"{prog()}: error: {exc}", file=sys.stderr)
        sys.exit(1)
    except USER_ERRORS as exc:
        # a mistake in the arguments or the files: say what, without a traceback
        fail(prog(), exc)


def main() -> None:
    """The command line: ``sys.argv`` made readable for Hydra (:func:`quote_overrides`) and its
    config checked (:func:`checked_or_exit`), then the app."""
    quote_overrides()
    checked_or_exit("predict")  # the config composed and checked before Hydra starts: a mistake is one line, exit 2
    app()


if __name__ == "__main__":
    main()
