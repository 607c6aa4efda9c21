"""A short real run: each model variant trains a few steps on tiny synthetic data,
evaluates on the val, known (test_known) and unknown splits and writes the report; evaluate.py's function
then re-evaluates the checkpoints from their stored configs, side by side."""

import csv
import json

import pytest
import torch

from gmnn.evaluation.reference import REFERENCE_NAME
from gmnn.training.config import compose
from gmnn.commands.train import train


def tiny_overrides(tmp, variant, run_name, extras=True):
    """Tiny synthetic data, narrow model, 2 training steps; ``extras=False`` skips the
    report's timing and plots (kept for one variant only, to save time)."""
    return [
        f"model={variant}",
        "data=synthetic",
        f"data.root={tmp / 'data'}",
        f"data.cache_dir={tmp / 'cache'}",
        "data.synthetic.n_train=3",  # one sequence each for train, val and test_known
        "data.synthetic.n_test=1",
        "data.synthetic.duration_s=0.2",
        "data.n_max=256",
        "data.batch_size=1",
        "data.eval_batch_size=2",
        "data.progress=false",
        "data.cache_workers=0",
        "++model.widths=[8,16,16,16,16]",
        "trainer=fast",
        "trainer.max_epochs=1",  # data=synthetic brings recipe/synthetic.yaml's epoch count, which outranks the trainer group
        "trainer.limit_train_batches=2",
        "trainer.limit_val_batches=1",
        "report.max_batches=1",
        "report.timing.num_graphs=2",
        "report.timing.batch_size=2",
        "report.timing.repeats=1",
        "report.plots.num_windows=1",
        f"output_dir={tmp / run_name}",
        f"report.timing.enabled={extras}",
        f"report.plots.enabled={extras}",
    ]


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("e2e")
    runs = {}
    for variant in ("gmnn", "pointmixer", "gtnn"):
        runs[variant] = train(compose("train", tiny_overrides(tmp, variant, f"run_{variant}", extras=variant == "gmnn")))
    return tmp, runs


def test_train_writes_checkpoints_logs_config_and_report(tiny_runs):
    tmp, runs = tiny_runs
    for variant, r in runs.items():
        out = tmp / f"run_{variant}"
        assert r["variant"] == variant and r["global_step"] == 2
        assert (out / "config.yaml").is_file() and (out / "checkpoints" / "last.ckpt").is_file()
        rows = list(csv.DictReader(open(next((out / "csv").rglob("metrics.csv")))))
        assert any(row.get("train/loss_step") for row in rows) and any(row.get("val/miou") for row in rows)
        for key in ("markdown", "table1", "table2", "table3", "table4", "boundary", "json"):
            assert r["report"][key].startswith(str(out / "report")), key
        md = open(r["report"]["markdown"]).read()
        assert "GMNN (paper, ESD)" in md and "Table IV" in md
    gmnn = runs["gmnn"]
    assert {"plot:windows_gmnn", "plot:conditions_known", "plot:confusion_gmnn_unknown"} <= set(gmnn["report"])
    timing = list(csv.DictReader(open(gmnn["report"]["table4"])))
    ours = [t for t in timing if t["source"] == "ours"]
    assert len(ours) == 1 and float(ours[0]["sequential_ms"]) > 0 and float(ours[0]["batched_ms_per_graph"]) > 0
    for variant, r in runs.items():
        ev = r["evaluation"][variant]
        assert set(ev) >= {"val", "known", "unknown", "parameters"}
        for split in ("val", "known", "unknown"):
            assert 0.0 <= ev[split]["miou"] <= 1.0 and 0.0 <= ev[split]["acc"] <= 1.0
        ck = torch.load(r["last_checkpoint"], weights_only=True)
        params = sum(p.numel() for p in ck["state_dict"].values() if p.dtype.is_floating_point)
        assert ev["parameters"] > 0 and ev["parameters"] <= params
        assert ck["gmnn"]["sensor_size"] == [346, 260]  # the training recordings' sensor, for prediction's check
    # inverse_frequency class weights come from the whole training split, not its first batch
    from hydra.utils import instantiate

    from gmnn.training.losses import SegmentationLoss

    dm = instantiate(compose("train", tiny_overrides(tmp, "gmnn", "run_gmnn")).data, _convert_="all")
    dm.setup("fit")
    expected = SegmentationLoss(16, class_weights="inverse_frequency")
    expected.set_weights_from_counts(dm.class_histogram("train"))
    ck = torch.load(gmnn["last_checkpoint"], weights_only=True)["state_dict"]
    assert torch.allclose(ck["criterion.weight"], expected.weight) and bool(ck["criterion.weights_frozen"])


def test_report_scores_val_known_unknown_apart_and_names_the_picking_split(tiny_runs):
    _, runs = tiny_runs
    data = json.load(open(runs["gmnn"]["report"]["json"]))[0]
    assert set(data["splits"]) == {"val", "known", "unknown"}
    # best-*.ckpt was picked on the val split by val/miou, and the report says so
    assert runs["gmnn"]["best_checkpoint"].split("/")[-1].startswith("best-")
    sel = data["selected_on"]
    assert sel["split"] == "val" and sel["monitor"] == "val/miou" and sel["mode"] == "max" and sel["epoch"] == 0
    assert sel["score"] == pytest.approx(runs["gmnn"]["metrics"]["val/miou"])
    md = open(runs["gmnn"]["report"]["markdown"]).read()
    assert "`val` (max val/miou" in md and "Validation split (picked the checkpoint" in md
    # val and known are scored on different windows (different sequences)
    assert data["splits"]["val"]["overall"]["confmat"] != data["splits"]["known"]["overall"]["confmat"]


def test_unknown_split_holds_unknown_classes(tiny_runs):
    _, runs = tiny_runs
    data = json.load(open(runs["gmnn"]["report"]["json"]))[0]
    cm_unknown = torch.tensor(data["splits"]["unknown"]["overall"]["confmat"])
    cm_known = torch.tensor(data["splits"]["known"]["overall"]["confmat"])
    # ESD-2 objects are offset to 11-15; the known split has only background and 1-10
    assert cm_unknown[1:11].sum() == 0 and cm_unknown[11:].sum() > 0
    assert cm_known[11:].sum() == 0 and cm_known[1:11].sum() > 0


def test_evaluate_compares_runs_side_by_side(tiny_runs):
    from gmnn.evaluation import evaluate

    tmp, runs = tiny_runs
    ckpts = ",".join(runs[v]["last_checkpoint"] for v in ("gmnn", "pointmixer", "gtnn"))
    cfg = compose("eval", [f"ckpt=[{ckpts}]", f"out_dir={tmp / 'compare'}", "report.max_batches=1",
                           "report.timing.enabled=false", "report.plots.enabled=false"])
    result = evaluate(cfg)
    assert set(result["summary"]) == {"gmnn", "pointmixer", "gtnn", REFERENCE_NAME}
    rows = list(csv.DictReader(open(result["files"]["table2"])))
    ours = {(r["model"], r["split"]) for r in rows if r["source"] == "ours" and r["matching"] == ("hungarian" if r["split"] == "unknown" else "none")}
    assert ours == {(v, s) for v in ("gmnn", "pointmixer", "gtnn", REFERENCE_NAME) for s in ("val", "known", "unknown")}
    sizes = {r["model"]: int(r["parameters"]) for r in csv.DictReader(open(result["files"]["table3"]))}
    assert sizes["GMNN"] == 3_900_000 and sizes["gmnn"] == runs["gmnn"]["evaluation"]["gmnn"]["parameters"]
    assert REFERENCE_NAME not in sizes and REFERENCE_NAME not in open(result["files"]["boundary"]).read()
    # the chance reference is scored on the very events the models were: OA = background share, Acc = 0
    metrics = {d["name"]: d for d in json.load(open(result["files"]["json"]))}
    assert metrics[REFERENCE_NAME]["reference"] and not metrics["gmnn"]["reference"]
    assert metrics["gmnn"]["selected_on"] is None  # last.ckpt: not picked by a monitored metric
    for split in ("known", "unknown"):
        cm = torch.tensor(metrics["gmnn"]["splits"][split]["overall_unmatched" if split == "unknown" else "overall"]["confmat"])
        ref = result["summary"][REFERENCE_NAME][split]
        assert ref["oa"] == pytest.approx(float(cm[0].sum() / cm.sum())) and 0 < ref["oa"] < 1
        assert ref["acc"] == 0.0 and ref["miou"] < ref["oa"]
    # the same checkpoint and data give the same numbers as the report written after training
    assert result["summary"]["gmnn"]["unknown"]["miou"] == pytest.approx(runs["gmnn"]["evaluation"]["gmnn"]["unknown"]["miou"])
    with pytest.raises(ValueError, match="but a 'gtnn' model was asked for"):
        evaluate(compose("eval", [f"ckpt={runs['gmnn']['last_checkpoint']}", "variant=gtnn", f"out_dir={tmp / 'x'}"]))


@pytest.mark.parametrize(
    "override, match",
    [
        ("++model.backbone.mixer.name=no_such_mixer", "unknown mixer 'no_such_mixer'"),
        ("data.source=no_such_source", r"data\.source: unknown data source .no_such_source.; registered data source names: esd, synthetic"),
    ],
)
def test_unregistered_names_fail_before_training(override, match, tmp_path):
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "file").write_text("x")  # an existing, non-empty data.root
    over = tiny_overrides(tmp_path, "gmnn", "run", extras=False) + [override, f"data.root={tmp_path / 'elsewhere'}"]
    with pytest.raises(ValueError, match=match):
        train(compose("train", over))
    assert not (tmp_path / "run" / "checkpoints").exists()
    assert not (tmp_path / "data").exists()  # nothing was generated either


def test_tensorboard_and_mlflow_loggers_record_the_run(tmp_path):
    mlruns = tmp_path / "mlruns"
    overrides = tiny_overrides(tmp_path, "gmnn", "run", extras=False) + [
        "logger=[csv,tensorboard,mlflow]", f"logger.mlflow.tracking_uri={mlruns.as_uri()}", "evaluate=false"]
    r = train(compose("train", overrides))
    assert r["global_step"] == 2
    assert list((tmp_path / "run" / "tensorboard").rglob("events.out.tfevents.*"))
    # MLflow's file store: mlruns/<experiment>/<run>/metrics/<key>, a key's "/" nesting folders
    logged = {p.relative_to(next(q for q in p.parents if q.name == "metrics")).as_posix()
              for p in mlruns.rglob("*") if p.is_file() and "metrics" in p.parts}
    assert {"train/loss_step", "val/miou"} <= logged
