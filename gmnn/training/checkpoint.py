"""Read gmnn checkpoints safely and rebuild their models without the config files.

A checkpoint written by :class:`gmnn.training.module.SegmentationModule` holds only
tensors and primitive values, so it is read with ``torch.load(weights_only=True)``:
no code from the file runs. Its ``gmnn`` entry (or, failing that, Lightning's
``hyper_parameters``) carries the model config with ``_target_``, from which
:func:`load_model` builds the model again.

A checkpoint is data, never code (docs/reliability.md). So a stored config is not
handed to Hydra: :func:`build_stored` builds only a class registered in
:data:`gmnn.registry.MODELS` (or ``DATA_MODULES``), found among modules already
imported (nothing is imported on the file's say-so), with primitive keyword
arguments; a nested ``_target_``, ``_args_``/``_partial_``, an interpolation or an
object is refused. The plugin modules a checkpoint lists are imported only when the
caller names them (``plugins=``); otherwise the error says which module it needs.
"""

from __future__ import annotations

import logging
import os
import re
import sys
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import torch

from gmnn.atomic import missing

log = logging.getLogger(__name__)

PathLike = Union[str, os.PathLike]


def read_checkpoint(path: PathLike, map_location: Any = "cpu") -> Dict[str, Any]:
    """``torch.load(path, weights_only=True)`` with clear errors for missing/corrupt files."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"checkpoint {str(p)!r} {missing(p)}")
    if p.is_dir():
        raise IsADirectoryError(f"checkpoint {str(p)!r} is a directory, expected a .ckpt file")
    try:
        ckpt = torch.load(p, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types here (RuntimeError, UnpicklingError, IndexError, ...)
        raise ValueError(
            f"checkpoint {str(p)!r} is not a readable PyTorch checkpoint (corrupt, truncated, or it holds "
            f"objects that weights_only loading refuses): {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        ) from exc
    if not isinstance(ckpt, dict):
        raise ValueError(f"checkpoint {str(p)!r}: expected a dict, found a {type(ckpt).__name__}")
    return ckpt


def selection(ckpt: Mapping[str, Any], path: PathLike) -> Optional[Dict[str, Any]]:
    """How the checkpoint at ``path`` was picked: ``{"split", "monitor", "mode", "score", "epoch"}``
    from the state of the monitored ``ModelCheckpoint`` stored in it when that callback
    saved this very file (``best-*.ckpt``: split ``val`` for ``val/miou``); None when no
    monitored callback chose it (``last.ckpt``, an exported or foreign checkpoint)."""
    for key, state in (ckpt.get("callbacks") or {}).items():
        if not (isinstance(key, str) and key.startswith("ModelCheckpoint") and isinstance(state, Mapping)):
            continue
        monitor, best = state.get("monitor"), state.get("best_model_path")
        if not monitor or not best or Path(str(best)).name != Path(str(path)).name:
            continue
        score = state.get("best_model_score")
        mode = "min" if "'mode': 'min'" in key else "max"
        return {"split": str(monitor).split("/", 1)[0], "monitor": str(monitor), "mode": mode,
                "score": float(score) if score is not None else None, "epoch": ckpt.get("epoch")}
    return None


def checkpoint_info(ckpt: Dict[str, Any], path: PathLike = "<checkpoint>") -> Dict[str, Any]:
    """What a gmnn checkpoint says about itself: variant, model config, classes, data config,
    epoch, step, number of parameters. Raises ValueError for a checkpoint of something else."""
    meta = ckpt.get("gmnn")
    hp = ckpt.get("hyper_parameters") or {}
    if meta is None and not isinstance(hp.get("model"), dict):
        raise ValueError(
            f"checkpoint {str(path)!r} is not a gmnn checkpoint (no 'gmnn' entry and no model config in "
            f"'hyper_parameters'); keys found: {sorted(ckpt)}"
        )
    meta = dict(meta or {})
    model_cfg = meta.get("model_config", hp.get("model"))
    if not isinstance(model_cfg, dict) or "_target_" not in model_cfg:
        raise ValueError(f"checkpoint {str(path)!r}: its model config has no '_target_' to rebuild the model from")
    if "state_dict" not in ckpt:
        raise ValueError(f"checkpoint {str(path)!r}: no 'state_dict' (weights) inside")
    from gmnn.training.module import variant_of

    return {
        "path": str(path),
        "variant": meta.get("variant", hp.get("variant") or variant_of(model_cfg)),
        "model_config": model_cfg,
        "num_classes": meta.get("num_classes", hp.get("num_classes")),
        "data_config": meta.get("data_config", hp.get("data")),
        "sensor_size": meta.get("sensor_size"),
        "num_parameters": meta.get("num_parameters"),
        "gmnn_version": meta.get("gmnn_version"),
        "epoch": ckpt.get("epoch"),
        "global_step": ckpt.get("global_step"),
        "plugins": hp.get("plugins") or [],
        "hyper_parameters": hp,
        "selected_on": selection(ckpt, path),
    }


def check_variant(info: Dict[str, Any], expected: Optional[str]) -> None:
    if expected is not None and info["variant"] != expected:
        raise ValueError(
            f"checkpoint {info['path']!r} holds a {info['variant']!r} model, but a {expected!r} model was asked for "
            f"(pick the matching model=... or another checkpoint)"
        )


# Hydra's special keys that a stored config may carry: _convert_ (data configs say "all",
# which plain containers already are). Every other key starting with "_" is refused.
_IGNORED_KEYS = ("_convert_",)
_MODULE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def _registered_object(target: str, registry) -> Any:
    """The registered class that ``target`` ("pkg.mod.Class") names, looked up in modules
    already imported, by plain dictionary access (no import, no ``__getattr__``); else None."""
    allowed = {id(obj) for _, obj in registry.items()}
    parts = target.split(".")
    for i in range(len(parts) - 1, 0, -1):
        module = sys.modules.get(".".join(parts[:i]))
        if module is None:
            continue
        obj: Any = module
        for attr in parts[i:]:
            obj = vars(obj).get(attr) if hasattr(obj, "__dict__") else None
            if obj is None:
                break
        if obj is not None and id(obj) in allowed:
            return obj
    return None


def _check_stored_values(value: Any, where: str) -> None:
    """Primitives only, no nested ``_target_`` and no ``${...}`` interpolation."""
    if value is None or isinstance(value, (bool, int, float)):
        return
    if isinstance(value, str):
        if "${" in value:
            raise ValueError(f"{where}: holds the interpolation {value!r}; a stored config holds resolved values only")
        return
    if isinstance(value, Mapping):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: key {k!r} is not a string")
            if k.startswith("_") and k.endswith("_"):
                raise ValueError(f"{where}.{k}: a nested {k} is refused (a checkpoint may name one class, at the top "
                                 "of its config, and only a registered one)")
            _check_stored_values(v, f"{where}.{k}")
        return
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_stored_values(v, f"{where}[{i}]")
        return
    raise ValueError(f"{where}: holds a {type(value).__name__}; a stored config holds primitives "
                     "(dict/list/str/number/bool/None) only")


def stored_class(config: Any, registry, what: str, path: PathLike) -> Tuple[type, Dict[str, Any]]:
    """``(class, keyword arguments)`` of a config stored in checkpoint ``path``, checked as
    described in the module docstring; ``registry`` is the allow-list (MODELS, DATA_MODULES)."""
    from gmnn.registry import MODELS

    if not isinstance(config, Mapping) or not isinstance(config.get("_target_"), str):
        raise ValueError(f"checkpoint {str(path)!r}: its {what} config has no '_target_' to rebuild from")
    if registry is MODELS:  # the flat layout of older checkpoints -> nodes (gmnn.models.convert)
        from gmnn.models import upgrade_stored

        _check_stored_values({k: v for k, v in config.items() if not (k.startswith("_") and k.endswith("_"))},
                             f"checkpoint {str(path)!r}: {what} config")  # named as stored, before converting
        config = upgrade_stored(config)
    target = config["_target_"]
    kwargs = {}
    for key, value in config.items():
        if key == "_target_" or key in _IGNORED_KEYS:
            continue
        if key.startswith("_") and key.endswith("_"):
            raise ValueError(f"checkpoint {str(path)!r}: key {key!r} in its {what} config is refused (a stored "
                             "config gives keyword arguments only)")
        kwargs[key] = value
    _check_stored_values(kwargs, f"checkpoint {str(path)!r}: {what} config")
    cls = _registered_object(target, registry)
    if cls is None:
        known = ", ".join(f"{n} ({o.__module__}.{o.__qualname__})" for n, o in registry.items()) or "(none)"
        register = "gmnn.registry.MODELS" if registry is MODELS else "gmnn.registry.DATA_MODULES"
        raise ValueError(
            f"checkpoint {str(path)!r}: its {what} class {target!r} is not a registered {registry.kind}; a checkpoint "
            f"may build only these: {known}. A class of your own must be registered ({register}.register(name, cls)) "
            "in a plugin module that you name (plugins=[your.module])")
    return cls, kwargs


def _target_name(cls) -> str:
    from gmnn.models.variants import target_of

    return target_of(cls)


def build_stored(config: Any, registry, what: str, path: PathLike) -> Any:
    """Build the class a stored config names (see :func:`stored_class`)."""
    from gmnn.registry import MODELS
    from gmnn.config.errors import ConfigError

    cls, kwargs = stored_class(config, registry, what, path)
    try:
        if registry is MODELS:  # the one build path of a model config
            from gmnn.models import build_model

            return build_model({"_target_": _target_name(cls), **kwargs})
        return cls(**kwargs)
    except ConfigError as exc:  # a key or value of the stored config: one line naming it
        raise ConfigError(f"checkpoint {str(path)!r}: {exc}") from None
    except Exception as exc:
        raise ValueError(f"checkpoint {str(path)!r}: could not rebuild its {what} "
                         f"({cls.__module__}.{cls.__qualname__}) from its stored config: {type(exc).__name__}: {exc}") from exc


def check_stored_data_config(info: Mapping[str, Any]) -> None:
    """The data config a checkpoint stores, checked by the rules of :func:`stored_class`
    wherever it is used: ``evaluate.py`` rebuilds its data module from it, ``predict.py``
    takes its window settings; so both refuse the same file with the same message. A
    config without ``_target_`` (an exported or hand-made checkpoint) only needs
    primitive values and no Hydra keys; none stored passes."""
    path, dc = info.get("path"), info.get("data_config")
    if dc is None:
        return
    if not isinstance(dc, Mapping):
        raise ValueError(f"checkpoint {str(path)!r}: its data config is a {type(dc).__name__}, expected a mapping")
    if "_target_" not in dc:
        _check_stored_values(dict(dc), f"checkpoint {str(path)!r}: data config")
        return
    import gmnn.data.datamodule  # noqa: F401  (registers the built-in data module in DATA_MODULES)
    from gmnn.registry import DATA_MODULES

    stored_class(dc, DATA_MODULES, "data", path)


def run_dir_of(ckpt: PathLike) -> Path:
    """The training run's folder of a checkpoint (``<run>/checkpoints/x.ckpt`` -> ``<run>``)."""
    ckpt = Path(ckpt)
    return ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent


def training_folder(ckpt: PathLike) -> Optional[Path]:
    """The folder the training of ``ckpt`` ran in, as its run folder recorded it (Hydra's
    ``.hydra/hydra.yaml``, ``hydra.runtime.cwd``); None when it recorded none."""
    import yaml

    try:
        rec = yaml.safe_load((run_dir_of(ckpt) / ".hydra" / "hydra.yaml").read_text())
        cwd = rec["hydra"]["runtime"]["cwd"]
    except (OSError, ValueError, TypeError, KeyError, yaml.YAMLError):
        return None
    return Path(cwd) if isinstance(cwd, str) and Path(cwd).is_absolute() else None


def stored_data_paths(data_cfg: Mapping[str, Any], ckpt: PathLike, keep: Sequence[str] = ()) -> Dict[str, Any]:
    """``data_cfg`` (a checkpoint's stored data config) with its relative folders (``root``,
    ``cache_dir``; not those in ``keep``, which the user gave) read where its training read them.
    Training stores them absolute (:func:`gmnn.data.paths.absolute_paths`); a checkpoint
    written before that is read against the folder its run recorded (:func:`training_folder`),
    else against the current folder, with a warning naming the checkpoint."""
    from gmnn.data.paths import PATH_KEYS, absolute_paths, relative_paths

    keys = [k for k in PATH_KEYS if k not in keep]
    rel = relative_paths(data_cfg, keys)
    if not rel:
        return dict(data_cfg)
    base = training_folder(ckpt)
    if base is None:
        base = Path.cwd()
        log.warning("checkpoint %s stores relative data folders (%s) and its run recorded no training folder: "
                    "read against the current folder %s (pass data_root=... to choose the root)", ckpt,
                    ", ".join(f"{k}={v!r}" for k, v in rel.items()), base)
    return absolute_paths(data_cfg, base, keys)


def checkpoint_plugins(info: Mapping[str, Any]) -> List[str]:
    """The plugin modules a checkpoint lists (the run's ``plugins`` and the model config's)."""
    model_cfg = info.get("model_config") or {}
    listed = list(info.get("plugins") or []) + list(model_cfg.get("plugins") or [] if isinstance(model_cfg, Mapping) else [])
    for m in listed:
        if not isinstance(m, str) or not _MODULE_NAME.match(m):
            raise ValueError(f"checkpoint {info.get('path')!r}: plugin entry {m!r} is not a module name")
    return list(dict.fromkeys(listed))


def import_plugins(info: Mapping[str, Any], plugins: Optional[Iterable[str]] = None) -> None:
    """Import the modules the caller names; a module that the checkpoint needs is imported
    only if named (or already imported, which runs nothing), else a ValueError names it."""
    from gmnn.registry import import_user_modules

    named = [str(m) for m in (plugins or [])]
    import_user_modules(named)
    missing = [m for m in checkpoint_plugins(info) if m not in named and m not in sys.modules]
    if missing:
        listing = ", ".join(repr(m) for m in missing)
        raise ValueError(
            f"checkpoint {info.get('path')!r} needs the plugin module(s) {listing} (they register parts of its "
            f"model); a checkpoint's plugins are never imported on its own say-so. If you trust that code, name it: "
            f"plugins=[{','.join(missing)}] (predict.py / evaluate.py) or load_model(path, plugins={missing!r})")


def check_checkpoint(path: PathLike, expected_variant: Optional[str] = None, plugins: Optional[Sequence[str]] = None,
                     map_location: Any = "cpu") -> Tuple[Dict[str, Any], Dict[str, Any]]:
    """Everything :func:`load_model` checks before it builds anything: ``(checkpoint, info)``."""
    from gmnn.registry import MODELS

    ckpt = read_checkpoint(path, map_location=map_location)
    info = checkpoint_info(ckpt, path)
    check_variant(info, expected_variant)
    import gmnn.models  # noqa: F401  (registers the built-in variants)

    import_plugins(info, plugins)
    cls, kwargs = stored_class(info["model_config"], MODELS, "model", path)
    from gmnn.models import check_model_config
    from gmnn.config.errors import ConfigError

    try:  # every key and value of the stored model config, before anything is built or read further
        check_model_config({"_target_": _target_name(cls), **kwargs})
    except ConfigError as exc:
        raise ConfigError(f"checkpoint {str(path)!r}: {exc}") from None
    return ckpt, info


def non_finite_tensor(state_dict: Dict[str, Any]) -> Optional[str]:
    """The name of the first floating tensor holding NaN or inf, else None."""
    for name, value in state_dict.items():
        if isinstance(value, torch.Tensor) and value.is_floating_point() and not bool(torch.isfinite(value).all()):
            return name
    return None


def model_state(state_dict: Mapping[str, Any]) -> Dict[str, Any]:
    """The model's own tensors of a Lightning module's state dict (keys ``model.*``, prefix dropped)."""
    return {k[len("model."):]: v for k, v in state_dict.items() if k.startswith("model.")}


def load_model(
    path: PathLike,
    expected_variant: Optional[str] = None,
    map_location: Any = "cpu",
    strict: bool = True,
    plugins: Optional[Sequence[str]] = None,
) -> Tuple[torch.nn.Module, Dict[str, Any]]:
    """Rebuild the model stored in a checkpoint: ``(model in eval mode, info)``.

    ``expected_variant`` (e.g. ``"gmnn"``) makes a checkpoint of another variant an error.
    ``plugins`` names the modules to import first (the checkpoint's own list is not
    imported, see :func:`import_plugins`). Only a class registered in
    :data:`gmnn.registry.MODELS` is built (see :func:`build_stored`).
    """
    from gmnn.registry import MODELS

    ckpt, info = check_checkpoint(path, expected_variant, plugins, map_location)
    model = build_stored(info["model_config"], MODELS, "model", path)
    if not isinstance(model, torch.nn.Module):
        raise ValueError(f"checkpoint {str(path)!r}: its model class built a {type(model).__name__}, not a torch module")
    state = model_state(ckpt["state_dict"])
    bad = non_finite_tensor(state)
    if bad is not None:  # its scores would all be NaN and every label 0, silently
        raise ValueError(f"checkpoint {str(path)!r}: weight {bad!r} holds NaN or inf (the run that wrote it diverged); "
                         "use a checkpoint of an earlier epoch or retrain with a lower optimizer.lr")
    try:
        model.load_state_dict(state, strict=strict)
    except RuntimeError as exc:
        raise ValueError(f"checkpoint {str(path)!r}: its weights do not fit the {info['variant']!r} model it describes: {exc}") from exc
    model.eval()
    if info["num_parameters"] is None:
        info["num_parameters"] = int(sum(p.numel() for p in model.parameters()))
    return model, info


__all__ = ["read_checkpoint", "checkpoint_info", "check_variant", "check_checkpoint", "load_model", "build_stored", "stored_class",
           "checkpoint_plugins", "import_plugins", "non_finite_tensor", "check_stored_data_config",
           "run_dir_of", "training_folder", "stored_data_paths"]
