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


def test_numba_is_reported_as_a_dependency_not_an_optional_backend():
    # pyproject.toml requires numba (gmnn.ops' CPU kernels import it): one description everywhere
    from importlib.metadata import version

    info = environment_info()
    assert info["packages"]["numba"] == version("numba")
    assert "numba" not in info["optional"] and "numba" not in _optional.OPTIONAL
    assert "grid" in info["backends"]["knn"]["available"] and "grid" not in info["backends"]["knn"]["unavailable"]


def test_info_cli_json():
    out = subprocess.run([sys.executable, "-m", "gmnn", "info", "--json"], capture_output=True, text=True, check=True)
    data = json.loads(out.stdout)
    assert set(data["backends"]) == {"knn", "sampler", "inverse", "backbone", "head", "mixer", "scoring", "inter_set", "transition_down",
                                     "transition_up", "frame_encoder", "instance_head", "object_head", "optimizer", "scheduler", "loss",
                                     "instance_loss", "object_loss"}


def test_optional_require_names_the_package(monkeypatch):
    monkeypatch.setitem(_optional.OPTIONAL, "no_such_pkg_xyz", ("no-such-pkg-xyz", "a test"))
    with pytest.raises(ImportError, match=r"pip install no-such-pkg-xyz.*No module named"):
        _optional.require("no_such_pkg_xyz", "a test")


def _spincount(code: str, **env) -> str:
    clean = {k: v for k, v in __import__("os").environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    out = subprocess.run([sys.executable, "-c", code + "; import os; print(os.environ.get('GOMP_SPINCOUNT'))"],
                         capture_output=True, text=True, check=True, env={**clean, **env})
    return out.stdout.strip().splitlines()[-1]


def test_importing_gmnn_leaves_the_openmp_settings_to_libgomp_and_the_user():
    # a shorter spin (GOMP_SPINCOUNT=10000) set at import was 1.6-3x slower on some hours (docs/benchmarks.md)
    assert _spincount("import gmnn") == "None"
    assert _spincount("import gmnn", GOMP_SPINCOUNT="5") == "5"


def test_info_says_whether_torch_compile_has_a_compiler(capsys, monkeypatch):
    import shutil

    from gmnn import __main__ as cli

    info = environment_info()
    assert info["cpp_compiler"] == (shutil.which("c++") or shutil.which("g++"))
    cli._print_info({**info, "cpp_compiler": None})
    assert "no C++ compiler found, compiled blocks (MixerBlock.compile_from) run eager" in capsys.readouterr().out
