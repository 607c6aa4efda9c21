"""The package as a user installs it: a wheel built from this tree (``pip wheel --no-deps .``),
installed into a fresh virtual environment elsewhere, composes its packaged configs through
``python -m gmnn train`` from an unrelated folder (docs/overview.md, "Installing").

Offline: the wheel is built without build isolation (setuptools and wheel come from this
environment) and the fresh environment reaches this one's dependencies through a .pth
line, not through a download; gmnn itself comes only from the wheel.
"""

import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# builds a wheel and a virtual environment offline: about 15 s on 2 cores, so it runs by default


def _run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)
    assert r.returncode == 0, f"{cmd}: exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"  # a copy, so the build leaves nothing (build/, *.egg-info) in the tree
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "gmnn", src / "gmnn", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", ".", "-w", str(tmp / "dist")],
         cwd=src)
    wheel = next((tmp / "dist").glob("gmnn-*.whl"))
    env_dir = tmp / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    (site / "gmnn_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")  # torch, hydra, ... of this env
    _run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)])
    return wheel, py, tmp


def test_the_wheel_holds_the_configs(installed):
    wheel, _, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for cfg in ("train", "eval", "predict", "model/gmnn", "data/esd", "data/synthetic", "experiment/paper"):
        assert f"gmnn/conf/{cfg}.yaml" in names, cfg
    assert "gmnn/pretrained/gmnn_object_vs_background.ckpt" in names


def test_installed_gmnn_composes_from_any_folder(installed):
    _, py, tmp = installed
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir()
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp)}  # no PYTHONPATH: gmnn comes from the wheel alone
    where = _run([str(py), "-c", "import gmnn.training.config as c; print(c.__file__); print(c.CONFIG_DIR)"],
                 cwd=elsewhere, env=env).stdout.split()
    assert all(str(tmp / "venv") in w for w in where), where
    r = _run([str(py), "-m", "gmnn", "train", "--cfg", "job", "model=gmnn", "data=esd", "data.root=/data/ESD"],
             cwd=elsewhere, env=env)
    assert "_target_: gmnn.data.datamodule.EventDataModule" in r.stdout and "root: /data/ESD" in r.stdout
    assert "_target_: gmnn.models.GMNN" in r.stdout and "optimizer:" in r.stdout  # the packaged model config
    console = tmp / "venv" / "bin" / "gmnn"  # the console script of [project.scripts]
    r = _run([str(console), "evaluate", "--help"], cwd=elsewhere, env=env)
    assert "Configuration groups" in r.stdout
    assert not any(elsewhere.iterdir())  # --cfg and --help write no run folder
