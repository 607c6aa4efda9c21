"""The entry points, the top layer: ``train``, ``evaluate`` and ``predict``, each a Hydra
app over the packaged configs (``gmnn/conf``).

``python -m gmnn train|evaluate|predict [overrides]``, the ``gmnn`` console script and the
repository's ``train.py``, ``evaluate.py``, ``predict.py`` all run these ``main``
functions, so Hydra's own flags (``--cfg job``, ``-m``, ``--help``) work everywhere.
Each imports the config's ``plugins`` once, before anything is built.
"""

COMMANDS = ("train", "evaluate", "predict")


def prog() -> str:
    """The program's name in error lines: ``train.py`` when run as the repository's script,
    ``gmnn train`` when run as ``python -m gmnn train`` or the console script."""
    import sys
    from pathlib import Path

    here = Path(sys.argv[0]) if sys.argv and sys.argv[0] else Path("gmnn")
    if here.parent == Path(__file__).parent:  # python -m gmnn <command> runs gmnn/commands/<command>.py
        return f"gmnn {here.stem}"
    return here.name
