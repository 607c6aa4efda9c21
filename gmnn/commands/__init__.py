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


def quote_overrides(argv=None) -> None:
    """Quote the values Hydra's override lexer cannot read unquoted, in ``sys.argv`` (or
    ``argv``) in place: an unquoted non-ASCII path (``input=/data/ünï/réc.h5``) failed with a
    lexer error. Left as they are: flags, ASCII values, values already quoted, lists and
    dicts (``[...]``, ``{...}``), and values a quote could not wrap (holding both quote
    characters, or ending in a backslash, which would escape the closing quote)."""
    import sys

    args = sys.argv if argv is None else argv
    for i, arg in enumerate(args[1:], start=1):
        key, eq, value = arg.partition("=")
        if not eq or arg.startswith("-") or value.isascii() or value[0] in "'\"[{" or value.endswith("\\"):
            continue
        quote = "'" if "'" not in value else '"' if '"' not in value else None
        if quote is not None:
            args[i] = f"{key}={quote}{value}{quote}"


MAX_CHECKED_JOBS = 64  # a multirun's command-line sweep: the jobs checked before Hydra starts


def check_command_line(config_name: str, argv=None) -> None:
    """Compose the config the command line asks for, as ``@hydra.main`` will, and hold it
    against its dataclasses (:func:`gmnn.config.check`) and, for ``train``, the model's
    nodes (:func:`gmnn.models.check_model_config`), before Hydra makes any folder. Hydra
    reports its own composition errors (a misspelt key, a group option that does not exist)
    over several lines with exit status 1; here they become one
    :class:`gmnn.config.ConfigError` line. Left to Hydra: ``--help``, ``--info``, shell
    completion and a ``--config-dir``/``--config-path`` of the user's own."""
    import sys

    from hydra._internal.utils import get_args_parser

    from gmnn.config import check, composition_error
    from gmnn.training.config import compose

    args = get_args_parser().parse_args((sys.argv if argv is None else argv)[1:])
    if args.help or args.hydra_help or args.info or args.shell_completion or args.config_dir or args.config_path \
            or args.experimental_rerun:
        return
    name = args.config_name or config_name
    jobs = [list(args.overrides)]
    if args.multirun:
        from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
        from hydra.core.override_parser.overrides_parser import OverridesParser

        try:
            parsed = OverridesParser.create().parse_overrides(list(args.overrides))
        except Exception as exc:
            raise composition_error(exc, name) from None
        jobs = [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch][:MAX_CHECKED_JOBS]
    for overrides in jobs:
        try:
            cfg = compose(name, overrides)
        except Exception as exc:  # Hydra's, raised while composing: one of ours instead
            raise composition_error(exc, name) from None
        check(cfg, name)
        if name == "train":
            from gmnn.training.train import check_model_section

            check_model_section(cfg)


def checked_or_exit(config_name: str) -> None:
    """:func:`check_command_line`, a mistake printed as one line with exit status 2."""
    from gmnn.usage import USER_ERRORS, fail

    try:
        check_command_line(config_name)
    except USER_ERRORS as exc:
        fail(prog(), exc)
