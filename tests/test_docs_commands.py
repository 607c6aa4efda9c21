"""Every `python train.py / evaluate.py / predict.py ...` (or `python -m gmnn train|evaluate|predict`,
`gmnn train ...`) command shown in the docs and the README composes: its config groups,
options and keys exist (nothing is run)."""

import re
import shlex
from pathlib import Path

import pytest

from gmnn.training.config import compose

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SCRIPTS = {"train.py": "train", "evaluate.py": "eval", "predict.py": "predict"}
COMMAND = re.compile(r"^\s*(?:\.venv/bin/)?(?:python (train|evaluate|predict)\.py|(?:python -m )?gmnn (train|evaluate|predict))"
                     r"(.*)$", re.M)


def _commands():
    for page in PAGES:
        for m in COMMAND.finditer(page.read_text()):
            args = m.group(3).split("#", 1)[0].strip()
            yield pytest.param(f"{m.group(1) or m.group(2)}.py", args, id=f"{page.name}: {m.group(0).strip()[:70]}")


def _overrides(args: str):
    """Hydra overrides of one command; a multirun (-m) sweep a,b,c becomes one list per value."""
    args = re.sub(r"<(\w+)>", r"\1", args)  # placeholders such as <day> stand for a user's value
    words = [w for w in shlex.split(args) if w not in ("-m", "--multirun")]
    runs = [[]]
    for w in words:
        key, _, value = w.partition("=")
        if "," in value and not value.startswith("["):
            runs = [r + [f"{key}={v}"] for r in runs for v in value.split(",")]
        else:
            runs = [r + [w] for r in runs]
    return runs


COMMANDS = list(_commands())


def test_docs_show_commands_of_every_script():
    shown = {c.values[0] for c in COMMANDS}
    assert shown == set(SCRIPTS), shown


@pytest.mark.parametrize("script,args", COMMANDS)
def test_documented_command_composes(script, args):
    for overrides in _overrides(args):
        cfg = compose(SCRIPTS[script], overrides)
        assert cfg is not None
