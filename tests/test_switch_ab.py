"""benchmarks/switch_ab.py: the A/B of a class attribute runs, restores the attribute and refuses bad switches."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import switch_ab  # noqa: E402

from gmnn.models.neighbourhood import Neighbourhood  # noqa: E402


def test_block_ab_prints_both_settings_and_restores_the_attribute(capsys, monkeypatch):
    seen = []
    real = Neighbourhood.width

    def spy(self, k=None):
        seen.append(Neighbourhood.trim)
        return real(self, k)

    monkeypatch.setattr(Neighbourhood, "width", spy)
    switch_ab.main(["gmnn.models.neighbourhood:Neighbourhood.trim=true,false", "--block", "16,40,2", "--rounds", "1"])
    out = capsys.readouterr().out
    assert "A = True against B = False" in out
    assert "eval forward" in out and "training fwd + bwd" in out and "n = 4" in out
    assert set(seen) == {True, False}          # each call ran under its own setting
    assert Neighbourhood.trim is True          # and the class is left as it was


@pytest.mark.parametrize("bad", ["Neighbourhood.trim=true,false", "gmnn.models.neighbourhood:Neighbourhood.trim=true",
                                 "gmnn.models.neighbourhood:Neighbourhood.nothing=1,2"])
def test_bad_switches_are_refused(bad):
    with pytest.raises(SystemExit):
        switch_ab.parse_switch(bad)
