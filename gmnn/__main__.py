"""Command-line entry point (also installed as ``gmnn``).

``python -m gmnn train|evaluate|predict [overrides]`` runs the Hydra apps of
:mod:`gmnn.commands` over the packaged configs, with Hydra's own flags
(``--cfg job``, ``-m``, ``--help``); ``python -m gmnn export`` makes the packaged model;
``python -m gmnn info`` reports versions and backends.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import List, Optional


def environment_info() -> dict:
    """Versions, available backends per operator kind, threads, devices."""
    import platform
    import shutil

    import torch

    from gmnn import __version__, _optional
    from gmnn.models.registries import ALL as MODEL_REGISTRIES
    from gmnn.ops import REGISTRIES
    from gmnn.training import registries as training

    try:  # importing the models and training's builders fills their registries
        import gmnn.models  # noqa: F401
        import gmnn.training.instance_losses  # noqa: F401
        import gmnn.training.losses  # noqa: F401
        import gmnn.training.object_losses  # noqa: F401
        import gmnn.training.optim  # noqa: F401
    except Exception as exc:  # a broken model module must not hide the rest
        models_error: Optional[str] = f"{type(exc).__name__}: {exc}"
    else:
        models_error = None
    REGISTRIES = {**REGISTRIES, **MODEL_REGISTRIES,
                  **{r.kind: r for r in (training.OPTIMIZERS, training.SCHEDULERS, training.LOSSES,
                                        training.INSTANCE_LOSSES, training.OBJECT_LOSSES)}}
    from importlib.metadata import PackageNotFoundError, version

    def _v(pkg: str) -> str:
        try:
            return version(pkg)
        except PackageNotFoundError:
            return "missing"

    info = {
        "gmnn": __version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "packages": {p: _v(p) for p in ("torch", "torch-geometric", "lightning", "hydra-core", "numpy", "numba")},
        "optional": _optional.report(),
        "torch_threads": torch.get_num_threads(),
        "torch_interop_threads": torch.get_num_interop_threads(),
        # what torch's libgomp read when it loaded (gmnn/__init__.py sets a default)
        "gomp_spincount": os.environ.get("GOMP_SPINCOUNT"),
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        # torch.compile's CPU backend (MixerBlock.compile_from) needs a C++ compiler; without one: eager
        "cpp_compiler": shutil.which("c++") or shutil.which("g++"),
        "backends": {
            kind: {"available": reg.names(), "unavailable": reg.unavailable()} for kind, reg in REGISTRIES.items()
        },
    }
    if models_error:
        info["models_error"] = models_error
    return info


def print_parameters(models: List[str]) -> None:
    """Per-stage parameter counts of the model configs ``models`` (default: all of conf/model/)."""
    from gmnn.models import build_model
    from gmnn.models.summary import format_breakdown
    from gmnn.training.config import CONFIG_DIR, compose

    for name in models or sorted(p.stem for p in (CONFIG_DIR / "model").glob("*.yaml")):
        model = build_model(compose("train", ["data=synthetic", f"model={name}"]).model)  # the 16 ESD classes
        print(f"## {name} ({type(model).__name__})")
        print(format_breakdown(model))
        print()


def _print_info(info: dict) -> None:
    print(f"gmnn {info['gmnn']}  python {info['python']}  ({info['platform']})")
    print("packages: " + ", ".join(f"{k} {v}" for k, v in info["packages"].items()))
    print("optional:")
    for k, v in info["optional"].items():
        print(f"  {k:14s} {v}")
    print(f"threads: torch {info['torch_threads']} (interop {info['torch_interop_threads']}, "
          f"GOMP_SPINCOUNT {info['gomp_spincount'] or 'libgomp default'}); cuda: {info['cuda'] or 'none'}")
    print(f"torch.compile: C++ compiler {info['cpp_compiler']}" if info["cpp_compiler"] else
          "torch.compile: no C++ compiler found, compiled blocks (MixerBlock.compile_from) run eager")
    print("registered parts:")
    for kind, b in info["backends"].items():
        line = f"  {kind:8s} " + (", ".join(b["available"]) or "(none)")
        if b["unavailable"]:
            line += "  | unavailable: " + ", ".join(sorted(b["unavailable"]))
        print(line)
    if "models_error" in info:
        print(f"warning: gmnn.models failed to import: {info['models_error']}")


def run_command(command: str, args: List[str]) -> None:
    """Run ``command`` (``train``, ``evaluate``, ``predict``) on ``args`` exactly as
    ``python -m gmnn.commands.<command> args`` would: Hydra reads ``sys.argv``, and
    Lightning's DDP launcher restarts the other ranks from ``__main__``'s module, which
    runpy makes the command's own for the call."""
    import runpy

    saved = sys.argv
    sys.argv = [f"gmnn {command}", *args]
    try:
        runpy.run_module(f"gmnn.commands.{command}", run_name="__main__", alter_sys=True)
    finally:
        sys.argv = saved


def main(argv: Optional[List[str]] = None) -> int:
    from gmnn.commands import COMMANDS

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in COMMANDS:  # Hydra parses the rest (overrides, --cfg, -m, --help)
        run_command(argv[0], argv[1:])
        return 0
    if argv and argv[0] == "export":  # its own argparse options (--ckpt, --out) and training overrides
        from gmnn.commands.export import main as export_main

        return export_main(argv[1:])
    parser = argparse.ArgumentParser(prog="gmnn", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, what in (("train", "fit a model, then evaluate it (config train; docs/training.md)"),
                       ("evaluate", "score checkpoints and write the report (config eval; docs/evaluation.md)"),
                       ("predict", "per-event labels of recordings (config predict; docs/predict.md)")):
        sub.add_parser(name, help=what + "; Hydra overrides and flags follow", add_help=False)
    sub.add_parser("export", help="make the packaged pretrained model (docs/predict.md); --help for its options",
                   add_help=False)
    p_params = sub.add_parser("params", help="parameters per stage of each model config (conf/model/)")
    p_params.add_argument("models", nargs="*", help="model config names (default: every one)")
    p_info = sub.add_parser("info", help="report versions, operator backends and threads")
    p_info.add_argument("--json", action="store_true", help="print JSON instead of text")
    args = parser.parse_args(argv)
    if args.command == "params":
        print_parameters(args.models)
        return 0
    if args.command == "info":
        info = environment_info()
        if args.json:
            print(json.dumps(info, indent=2))
        else:
            _print_info(info)
    return 0


if __name__ == "__main__":
    sys.exit(main())
