import json
import subprocess
import sys

import pytest

from gmnn import _optional
from gmnn.__main__ import environment_info


def test_info_reports_backends_and_threads():
    info = environment_info()
    assert info["torch_threads"] >= 1
    knn = info["backends"]["knn"]
    assert "torch" in knn["available"]
    # every optional package is either available with a version or missing with a reason
    for name, text in info["optional"].items():
        assert text == _optional.version(name) or text.startswith("missing (")


def test_info_cli_json():
    out = subprocess.run([sys.executable, "-m", "gmnn", "info", "--json"], capture_output=True, text=True, check=True)
    data = json.loads(out.stdout)
    assert set(data["backends"]) == {"knn", "sampler", "inverse", "mixer", "scoring", "inter_set", "transition_down",
                                     "transition_up", "frame_encoder", "optimizer", "scheduler", "loss"}


def test_optional_require_names_the_package(monkeypatch):
    monkeypatch.setitem(_optional.OPTIONAL, "no_such_pkg_xyz", ("no-such-pkg-xyz", "a test"))
    with pytest.raises(ImportError, match=r"pip install no-such-pkg-xyz.*No module named"):
        _optional.require("no_such_pkg_xyz", "a test")
