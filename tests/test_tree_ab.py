"""benchmarks/tree_ab.py: two source trees lock-stepped; the settings it applies and the inputs it refuses."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import tree_ab  # noqa: E402

from gmnn.models.neighbourhood import Neighbourhood  # noqa: E402


def test_settings_are_parsed_and_set(monkeypatch):
    monkeypatch.setattr(Neighbourhood, "trim", True)
    tree_ab.apply_settings(["gmnn.models.neighbourhood:Neighbourhood.trim=false"])
    assert Neighbourhood.trim is False
    from gmnn.models.mixers import CCMMixer

    monkeypatch.setattr(CCMMixer, "block_impl", CCMMixer.block_impl)
    tree_ab.apply_settings(["gmnn.models.mixers:CCMMixer.block_impl=ops"])
    assert CCMMixer.block_impl == "ops"


@pytest.mark.parametrize("bad", ["Neighbourhood.trim=false", "gmnn.models.neighbourhood:Neighbourhood.trim",
                                 "gmnn.models.neighbourhood:Neighbourhood.nothing=1"])
def test_bad_settings_are_refused(bad):
    with pytest.raises(SystemExit, match="--set-a / --set-b"):
        tree_ab.apply_settings([bad])


def test_trees_without_gmnn_are_refused(tmp_path):
    with pytest.raises(SystemExit, match="two source trees"):
        tree_ab.main([str(tmp_path), str(ROOT)])
    with pytest.raises(SystemExit, match="two source trees"):
        tree_ab.main([str(ROOT)])


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("GMNN_DATA"), reason="needs the generated default data ($GMNN_DATA)")
def test_one_tree_against_itself_pairs_every_call():
    # two workers on this tree, one training batch and the validation batches, one round after the warm-up
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "tree_ab.py"), str(ROOT), str(ROOT), "--rounds", "1",
                          "--train-batches", "1", "--threads", "1",
                          "--set-b", "gmnn.models.mixers:CCMMixer.block_impl=ops"],
                         cwd=ROOT, capture_output=True, text=True, timeout=1200, check=True).stdout
    assert "block_impl=ops" in out
    assert "train step wall" in out and "n = 1)" in out and "val step cpu" in out
