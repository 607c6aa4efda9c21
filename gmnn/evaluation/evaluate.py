"""Evaluate trained checkpoints: metrics on known and unknown objects, per recording
condition, boundary analysis, model size and timing; then write one report.

* :func:`evaluate_model` runs one model over the data module's loaders and returns a
  :class:`RunResult` (numbers only, no files).
* :func:`evaluate_checkpoints` loads checkpoints, evaluates each and writes the report
  (:mod:`gmnn.evaluation.report`) comparing them side by side.
* :func:`evaluate` is the body of ``python evaluate.py`` (config ``conf/eval.yaml``).

Splits (:data:`DATA_SPLITS`): ``val`` = the validation split, which picked the checkpoint
(held-out ESD-1 sequences); ``known`` = ``test_known`` (other held-out ESD-1 sequences,
never used for selection: the known-object numbers); ``unknown`` = ``test`` (ESD-2's
unknown objects). The report says which split picked each checkpoint
(:func:`checkpoint_selection`).
"""

from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

import torch

from gmnn.evaluation.panoptic_eval import SplitPanoptic, model_outputs
from gmnn.training.checkpoint import run_dir_of
from gmnn.metrics import BOUNDARY_CLOSE_PX, BOUNDARY_PX, SegmentationMetrics, scalar_metrics

log = logging.getLogger(__name__)

# report split -> the loader method of a data module without ``dataloader(name)``
SPLITS = {"val": "val_dataloader", "known": "known_dataloader", "unknown": "test_dataloader"}
# report split -> EventDataModule.dataloader(name)
DATA_SPLITS = {"val": "val", "known": "test_known", "unknown": "test"}
FACTORS = ("n_objects", "lighting", "motion", "speed", "height_cm")
@dataclass
class RunResult:
    """Everything measured for one model (one column of the report)."""

    name: str
    variant: str
    checkpoint: Optional[str]
    num_parameters: int
    num_classes: int
    splits: Dict[str, Dict[str, Any]] = field(default_factory=dict)  # split -> overall / conditions
    timing: Optional[Dict[str, Any]] = None
    samples: List[Dict[str, Any]] = field(default_factory=list)  # a few windows for plots
    reference: bool = False  # the chance reference, not a trained model
    selected_on: Optional[Dict[str, Any]] = None  # how the checkpoint was picked (checkpoint_selection)


def merge_report_cfg(cfg: Optional[Mapping[str, Any]]) -> Dict[str, Any]:
    """``cfg`` over the report's defaults (:class:`gmnn.config.report.ReportConfig`), as a
    plain dict; an unknown key or a bad value raises :class:`gmnn.config.ConfigError`."""
    from gmnn.config.report import report_config

    return report_config(cfg)


def pick_device(spec: str = "auto") -> torch.device:
    if spec in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(spec)


def graph_conditions(batch) -> List[Dict[str, str]]:
    """One dict of recording conditions per graph of ``batch`` (empty dicts when unknown)."""
    n = int(getattr(batch, "num_graphs", 1))
    conds = getattr(batch, "conditions", None)
    if isinstance(conds, Mapping):
        out = [dict() for _ in range(n)]
        for key, vals in conds.items():
            vals = vals.tolist() if torch.is_tensor(vals) else vals
            if not isinstance(vals, (list, tuple)):
                vals = [vals] * n
            for i in range(min(n, len(vals))):
                out[i][key] = str(vals[i])
        return out
    names = getattr(batch, "condition", None)
    if names is not None:
        try:
            from gmnn.data.esd import parse_condition
        except ImportError:
            return [{} for _ in range(n)]
        names = [names] if isinstance(names, str) else list(names)
        return [{k: str(v) for k, v in parse_condition(s).items()} for s in names]
    return [{} for _ in range(n)]


def _new_metrics(num_classes: int, boundary: bool, boundary_px: float, matching: str = "none",
                 boundary_close_px: float = BOUNDARY_CLOSE_PX) -> SegmentationMetrics:
    # sync_on_compute=False: evaluation runs on one process (rank 0 after a DDP fit), so
    # compute() must not wait for the other ranks
    return SegmentationMetrics(num_classes, boundary=boundary, boundary_px=boundary_px, matching=matching,
                               boundary_close_px=boundary_close_px, sync_on_compute=False)


def _summary(result: Dict[str, Any]) -> Dict[str, Any]:
    s = scalar_metrics(result)
    s["iou"] = [None if v != v else float(v) for v in result["iou"].tolist()]
    s["confmat"] = result["confmat"].tolist()
    return s


def _sample(batch, g: int, pred: torch.Tensor, ids: Optional[torch.Tensor] = None) -> Dict[str, Any]:
    lo, hi = int(batch.ptr[g]), int(batch.ptr[g + 1])
    pix = getattr(batch, "pix", None)
    xy = pix[lo:hi].cpu().numpy() if pix is not None else batch.pos[lo:hi, :2].cpu().numpy()
    cond = getattr(batch, "condition", None)
    out = {
        "xy": xy,
        "is_pixels": pix is not None,
        "y": batch.y[lo:hi].cpu().numpy(),
        "pred": pred[lo:hi].cpu().numpy(),
        "title": str(cond[g]) if isinstance(cond, (list, tuple)) else "",
    }
    if ids is not None:  # the report's pictures colour instances too
        out["instance"] = batch.instance[lo:hi].cpu().numpy()
        out["pred_instance"] = ids[lo:hi].cpu().numpy()
    return out


@torch.inference_mode()
def evaluate_split(model, loader, num_classes: int, device, boundary_px: float = BOUNDARY_PX, max_batches: Optional[int] = None,
                   num_samples: int = 0, matching: str = "none", boundary_close_px: float = BOUNDARY_CLOSE_PX,
                   progress: bool = False, desc: str = "evaluating"):
    """Run ``model`` over ``loader``: overall metrics (with ``matching``, and as-is under
    ``overall_unmatched`` when matching), metrics per condition value, and up to
    ``num_samples`` windows (those with the most ground-truth object classes).
    ``progress``: a bar over the batches with events per second (on a terminal)."""
    from gmnn.progress import EventProgress

    overall = _new_metrics(num_classes, True, boundary_px, matching, boundary_close_px)
    unmatched = _new_metrics(num_classes, False, boundary_px) if matching != "none" else None
    per_cond: Dict[tuple, SegmentationMetrics] = defaultdict(lambda: _new_metrics(num_classes, False, boundary_px, matching))
    graphs_per_cond: Dict[tuple, int] = defaultdict(int)
    samples: List[tuple] = []
    n_graphs = 0
    total = len(loader) if hasattr(loader, "__len__") else None
    if max_batches is not None:
        total = int(max_batches) if total is None else min(total, int(max_batches))
    bar = EventProgress(total, desc, "batch", progress)
    panoptic = None  # created at the first batch that carries instance ids
    for i, batch in enumerate(loader):
        if max_batches is not None and i >= max_batches:
            break
        bar.step(0, int(batch.num_nodes))  # counted before the forward pass: the rate then includes it
        batch = batch.to(device)
        logits, raw = model_outputs(model, batch)
        if logits.ndim != 2 or logits.shape[0] != batch.y.shape[0] or logits.shape[1] != num_classes:
            raise ValueError(f"model returned logits of shape {tuple(logits.shape)}, expected [{batch.y.shape[0]}, {num_classes}]")
        pred = logits.argmax(dim=1).cpu()
        y = batch.y.cpu()
        b = batch.batch.cpu() if getattr(batch, "batch", None) is not None else torch.zeros_like(y)
        pix = batch.pix.cpu() if getattr(batch, "pix", None) is not None else None
        overall.update(pred, y, b, pix)
        if panoptic is None and getattr(batch, "instance", None) is not None:
            panoptic = SplitPanoptic(num_classes, matching != "none", getattr(model, "instance_head", None) is not None)
        ids = panoptic.update(model, batch, pred, raw, b) if panoptic is not None else None
        if unmatched is not None:
            unmatched.update(pred, y, b)
        conds = graph_conditions(batch)
        for factor in FACTORS:
            groups: Dict[str, List[int]] = defaultdict(list)
            for g, c in enumerate(conds):
                if factor in c:
                    groups[c[factor]].append(g)
            for value, gids in groups.items():
                mask = torch.isin(b, torch.tensor(gids))
                per_cond[(factor, value)].update(pred[mask], y[mask], b[mask])
                graphs_per_cond[(factor, value)] += len(gids)
        if num_samples:
            for g in range(int(getattr(batch, "num_graphs", 1))):
                yg = y[b == g]
                # most object classes, then most object events, then earliest
                key = (int(torch.unique(yg[yg > 0]).numel()), int((yg > 0).sum()), -(n_graphs + g))
                if len(samples) < num_samples or key > samples[-1][0]:
                    samples.append((key, _sample(batch, g, pred, ids)))
                    samples.sort(key=lambda s: s[0], reverse=True)
                    del samples[num_samples:]
        n_graphs += int(getattr(batch, "num_graphs", 1))
        bar.step(1)
    bar.close()
    if n_graphs == 0:
        raise ValueError("the data loader yielded no windows to evaluate")
    conditions: Dict[str, Dict[str, Any]] = defaultdict(dict)
    for (factor, value), m in sorted(per_cond.items()):
        s = scalar_metrics(m.compute())
        s["num_windows"] = graphs_per_cond[(factor, value)]
        conditions[factor][value] = s
    out = {"overall": _summary(overall.compute()), "matching": matching, "num_windows": n_graphs, "conditions": dict(conditions)}
    if unmatched is not None:
        out["overall_unmatched"] = _summary(unmatched.compute())
    if panoptic is not None:
        out["panoptic"] = panoptic.summary()
    return out, [s[1] for s in samples]


def _setup(datamodule, splits: Sequence[str]) -> None:
    """Let the data module build the datasets behind the evaluated splits."""
    setup = getattr(datamodule, "setup", None)
    if setup is None:
        return
    for stage in dict.fromkeys("validate" if s == "val" else "test" for s in splits):
        setup(stage)


def _loader(datamodule, split: str):
    named = getattr(datamodule, "dataloader", None)
    if callable(named):  # EventDataModule: one unshuffled loader per split name
        dataset = getattr(datamodule, "dataset", None)
        if callable(dataset) and len(dataset(DATA_SPLITS[split])) == 0:
            log.warning("the %r split (data split %r) has no windows; not scored", split, DATA_SPLITS[split])
            return None
        return named(DATA_SPLITS[split])
    fn = getattr(datamodule, SPLITS[split], None)
    if fn is None:
        return None
    try:
        return fn()
    except NotImplementedError:  # LightningDataModule's default for a missing loader
        return None


def timing_graphs(datamodule, n: int, splits: Sequence[str]) -> list:
    """The first ``n`` windows of the first split that has any (unknown objects first)."""
    for split in sorted(splits, key=lambda s: s != "unknown"):
        loader = _loader(datamodule, split)
        if loader is None:
            continue
        graphs = []
        for batch in loader:
            graphs.extend(batch.cpu().to_data_list())
            if len(graphs) >= n:
                return graphs[:n]
        if graphs:
            return graphs
    return []


def evaluate_model(model, datamodule, *, name: str, variant: str, checkpoint: Optional[str], num_classes: int, report_cfg: Optional[Mapping[str, Any]] = None) -> RunResult:
    """All numbers of one model on the report's splits (``report.splits``: val, known, unknown)."""
    rc = merge_report_cfg(report_cfg)
    device = pick_device(rc["device"])
    model = model.to(device).eval()
    _setup(datamodule, rc["splits"])
    res = RunResult(name=name, variant=variant, checkpoint=checkpoint, num_parameters=count_parameters(model), num_classes=num_classes)
    n_samples = int(rc["plots"]["num_windows"]) if rc["plots"]["enabled"] else 0
    for split in rc["splits"]:
        loader = _loader(datamodule, split)
        if loader is None:
            log.warning("data module gives no loader for the %r split (%s / dataloader(%r)); skipped",
                        split, SPLITS[split], DATA_SPLITS[split])
            continue
        res.splits[split], samples = evaluate_split(
            model, loader, num_classes, device, rc["boundary_px"], rc["max_batches"], n_samples, rc["matching"].get(split, "none"),
            rc["boundary_close_px"],
            progress=bool(rc["progress"]), desc=f"{name}: {split}",
        )
        for s in samples:
            s["split"] = split
        res.samples.extend(samples)
    if not res.splits:
        raise ValueError(f"data module {type(datamodule).__name__} gave no loader for the splits {rc['splits']}")
    t = rc["timing"]
    if t["enabled"]:
        graphs = timing_graphs(datamodule, int(t["num_graphs"]), rc["splits"])
        if graphs:
            from gmnn.evaluation.timing import time_model

            res.timing = time_model(model, graphs, device, int(t["batch_size"]), int(t["repeats"]), int(t["warmup"]))
    return res


def checkpoint_selection(path: Union[str, Path]) -> Optional[Dict[str, Any]]:
    """How the checkpoint at ``path`` was picked (``checkpoint_info(...)["selected_on"]``, see
    :func:`gmnn.training.checkpoint.selection`); None when no monitored callback chose it."""
    from gmnn.training.checkpoint import checkpoint_info, read_checkpoint

    return checkpoint_info(read_checkpoint(path), path)["selected_on"]


def count_parameters(model) -> int:
    try:
        from gmnn.models.summary import count_parameters as cp

        return int(cp(model))
    except ImportError:
        return int(sum(p.numel() for p in model.parameters()))


# -- checkpoints and files ------------------------------------------------------------------
def resolve_checkpoints(spec: Union[str, Path, Sequence[Union[str, Path]]]) -> List[Path]:
    """Checkpoint files from a path, a list of paths, or a folder (a run or a multirun
    sweep: in each ``checkpoints/`` folder found, its ``best*.ckpt`` else ``last.ckpt``);
    ``pretrained`` is the packaged model (:mod:`gmnn.pretrained`)."""
    from gmnn.pretrained import resolve_checkpoint

    if spec is None or spec == "" or spec == []:
        raise ValueError("ckpt: expected a checkpoint file, a list of them, or a run / multirun folder")
    items = [spec] if isinstance(spec, (str, Path)) else list(spec)
    out: List[Path] = []
    for item in items:
        p = resolve_checkpoint(Path(str(item)).expanduser())
        if not p.exists():
            from gmnn.atomic import missing

            raise FileNotFoundError(f"ckpt: {str(p)!r} {missing(p)}")
        if p.is_file():
            out.append(p)
            continue
        dirs = sorted({c.parent for c in p.rglob("*.ckpt")})
        if not dirs:
            raise FileNotFoundError(f"ckpt: no .ckpt files under {str(p)!r}")
        for d in dirs:
            best = sorted(d.glob("best*.ckpt"))
            out.append(best[-1] if best else (d / "last.ckpt" if (d / "last.ckpt").exists() else sorted(d.glob("*.ckpt"))[-1]))
    return out


def default_out_dir(ckpts: Sequence[Path]) -> Path:
    from gmnn.pretrained import pretrained_path

    # never into the installed package: the pretrained model's report goes under ./outputs
    package = pretrained_path().parent
    runs = [Path("outputs/pretrained") if c.resolve().parent == package else run_dir_of(c.resolve()) for c in ckpts]
    if len(runs) == 1:
        return runs[0] / "report"
    import os

    return Path(os.path.commonpath([str(r) for r in runs])) / "report"


def _names(ckpts: Sequence[Path], variants: Sequence[str]) -> List[str]:
    names = list(variants)
    if len(set(names)) < len(names):  # two runs of one variant: tell them apart by folder
        names = [f"{v} ({run_dir_of(c.resolve()).name})" for v, c in zip(variants, ckpts)]
    if len(set(names)) < len(names):
        names = [f"{n} #{i}" for i, n in enumerate(names)]
    return names


def build_datamodule(data_cfg: Mapping[str, Any], data_root: Optional[str] = None, stored_in: Optional[Path] = None):
    """The data module of ``data_cfg``: the user's config (Hydra builds it), or, with
    ``stored_in``, the config stored in that checkpoint, which only builds a registered
    data module (:func:`gmnn.training.checkpoint.build_stored`)."""
    from omegaconf import OmegaConf

    from gmnn.training.train import check_data_root, instantiate_clearly

    if not isinstance(data_cfg, Mapping) or "_target_" not in data_cfg:
        raise ValueError(f"data: expected a data config with '_target_' (give data=... or use a checkpoint that stores one), got {data_cfg!r}")
    if stored_in is not None:
        import gmnn.data.datamodule  # noqa: F401  (registers the built-in data module in DATA_MODULES)
        from gmnn.registry import DATA_MODULES
        from gmnn.training.checkpoint import build_stored, stored_class, stored_data_paths

        cfg = dict(data_cfg)
        if data_root is not None:
            cfg["root"] = str(data_root)  # the user's: read against the current folder, as typed
        # stored folders are read where training read them, wherever this runs (gmnn/data/paths.py)
        cfg = stored_data_paths(cfg, stored_in, keep=("root",) if data_root is not None else ())
        stored_class(cfg, DATA_MODULES, "data", stored_in)  # refused before the root is even looked at
        check_data_root(OmegaConf.create(cfg))
        dm = build_stored(cfg, DATA_MODULES, "data", stored_in)
        if hasattr(dm, "prepare_data"):
            dm.prepare_data()
        return dm
    cfg = OmegaConf.create(dict(data_cfg))
    if data_root is not None:
        cfg.root = str(data_root)
    check_data_root(cfg)
    dm = instantiate_clearly(cfg, "data", _convert_="all")
    if hasattr(dm, "prepare_data"):
        dm.prepare_data()
    return dm


def evaluate_checkpoints(
    ckpts: Sequence[Union[str, Path]],
    *,
    data_cfg: Optional[Mapping[str, Any]] = None,
    datamodule=None,
    data_root: Optional[str] = None,
    report_cfg: Optional[Mapping[str, Any]] = None,
    out_dir: Optional[Union[str, Path]] = None,
    names: Optional[Sequence[str]] = None,
    expected_variant: Optional[str] = None,
    plugins: Optional[Sequence[str]] = None,
) -> Dict[str, Any]:
    """Evaluate checkpoints and write one report comparing them.

    Data: ``datamodule`` if given, else one built from ``data_cfg``, else from the data
    config stored in each checkpoint (``data_root`` replaces its ``root``).
    Returns ``{"files": {...}, "summary": {...}, "results": [RunResult, ...]}``.
    """
    from gmnn.evaluation.report import summarize, write_report
    from gmnn.training.checkpoint import load_model

    paths = [Path(str(c)) for c in ckpts]
    rc = merge_report_cfg(report_cfg)
    loaded = [load_model(p, expected_variant=expected_variant, plugins=plugins) for p in paths]  # all errors before any work
    names = list(names) if names else _names(paths, [info["variant"] for _, info in loaded])
    shared_dm = datamodule if datamodule is not None else (build_datamodule(data_cfg, data_root) if data_cfg is not None else None)
    dm_cache: Dict[str, Any] = {}
    results = []
    for (model, info), name, path in zip(loaded, names, paths):
        dm = shared_dm
        if dm is None:
            key = repr(sorted((info["data_config"] or {}).items()))
            if key not in dm_cache:
                dm_cache[key] = build_datamodule(info["data_config"], data_root, stored_in=path)
            dm = dm_cache[key]
        n_data = getattr(dm, "num_classes", None)
        if n_data is not None and info["num_classes"] is not None and int(n_data) != int(info["num_classes"]):
            raise ValueError(
                f"checkpoint {str(path)!r} predicts {info['num_classes']} classes but the data has {n_data}; "
                f"evaluate it on data with the same class setup"
            )
        log.info("evaluating %s (%s)", name, path)
        res = evaluate_model(model, dm, name=name, variant=info["variant"], checkpoint=str(path), num_classes=int(info["num_classes"]), report_cfg=rc)
        res.selected_on = info["selected_on"]  # read with the checkpoint by load_model
        results.append(res)
    if rc["chance_reference"]:
        results += chance_references(results, [shared_dm] if shared_dm is not None else list(dm_cache.values()), rc)
    out = Path(str(out_dir)) if out_dir is not None else default_out_dir(paths)
    files = write_report(results, out, paper_reference=bool(rc["paper_reference"]), plots=bool(rc["plots"]["enabled"]))
    return {"files": files, "summary": summarize(results), "results": results}


def chance_references(results: Sequence[RunResult], datamodules: Sequence[Any], rc: Mapping[str, Any]) -> List[RunResult]:
    """One all-background :class:`RunResult` per data module the models were scored on
    (several only when checkpoints came with different data configs)."""
    from gmnn.evaluation.reference import REFERENCE_NAME, REFERENCE_VARIANT, ConstantPredictor

    cfg = {**rc, "timing": {**rc["timing"], "enabled": False}, "plots": {**rc["plots"], "enabled": False}}
    out = []
    for i, dm in enumerate(datamodules):
        c = int(getattr(dm, "num_classes", None) or results[0].num_classes)
        name = REFERENCE_NAME if len(datamodules) == 1 else f"{REFERENCE_NAME} {i + 1}"
        ref = evaluate_model(ConstantPredictor(c), dm, name=name, variant=REFERENCE_VARIANT, checkpoint=None,
                             num_classes=c, report_cfg=cfg)
        ref.reference = True
        out.append(ref)
    return out


def check_eval_config(cfg) -> List[Path]:
    """What can be wrong in an eval config, checked before anything is built: the keys
    (gmnn/config/: :class:`gmnn.config.sections.EvalConfig`), the plugins, and every checkpoint (readable, of the asked variant,
    of a registered model class, its weights fitting that model, its stored data config
    when no data= is given). Returns the checkpoint paths."""
    from omegaconf import OmegaConf

    from gmnn.registry import import_user_modules
    from gmnn.config import check
    from gmnn.training.checkpoint import check_stored_data_config, load_model

    check(cfg, "eval")
    plugins = list(cfg.get("plugins") or [])
    import_user_modules(plugins)
    ckpts = resolve_checkpoints(OmegaConf.to_container(cfg.ckpt, resolve=True) if OmegaConf.is_config(cfg.get("ckpt")) else cfg.get("ckpt"))
    for p in ckpts:
        # the whole load, weights included, as predict.py does: the same file gets the same verdict
        _, info = load_model(p, cfg.get("variant"), plugins=plugins)
        if cfg.get("data") is None:  # its data module is rebuilt from the stored config
            check_stored_data_config(info)
    return ckpts


def evaluate(cfg) -> Dict[str, Any]:
    """``python evaluate.py ckpt=... [data=...] [out_dir=...]`` (config ``conf/eval.yaml``)."""
    from omegaconf import OmegaConf

    ckpts = check_eval_config(cfg)
    data_cfg = OmegaConf.to_container(cfg.data, resolve=True) if cfg.get("data") is not None else None
    report_cfg = OmegaConf.to_container(cfg.report, resolve=True) if cfg.get("report") is not None else None
    ev = evaluate_checkpoints(
        ckpts,
        data_cfg=data_cfg,
        data_root=cfg.get("data_root"),
        report_cfg=report_cfg,
        out_dir=cfg.get("out_dir"),
        expected_variant=cfg.get("variant"),
        plugins=list(cfg.get("plugins") or []),
    )
    return {"files": ev["files"], "summary": ev["summary"]}


__all__ = [
    "RunResult",
    "evaluate",
    "check_eval_config",
    "evaluate_checkpoints",
    "evaluate_model",
    "evaluate_split",
    "chance_references",
    "checkpoint_selection",
    "resolve_checkpoints",
    "graph_conditions",
    "merge_report_cfg",
    "SPLITS",
    "DATA_SPLITS",
    "FACTORS",
]
