"""Small parts of the evaluation: checkpoint discovery, output folder, conditions per
graph, report options, timing."""

import pytest
from torch_geometric.data import Batch

from gmnn_training_stubs import TinyPointNet, make_graph
from gmnn.evaluation.evaluate import default_out_dir, graph_conditions, merge_report_cfg, resolve_checkpoints
from gmnn.evaluation.timing import time_model


def test_resolve_checkpoints_in_a_multirun_folder(tmp_path):
    for run, files in {"0_gmnn": ["best-003.ckpt", "last.ckpt"], "1_gtnn": ["last.ckpt"]}.items():
        d = tmp_path / "sweep" / run / "checkpoints"
        d.mkdir(parents=True)
        for f in files:
            (d / f).write_bytes(b"x")
    found = resolve_checkpoints(str(tmp_path / "sweep"))
    assert [p.relative_to(tmp_path / "sweep").as_posix() for p in found] == ["0_gmnn/checkpoints/best-003.ckpt", "1_gtnn/checkpoints/last.ckpt"]
    assert default_out_dir(found) == (tmp_path / "sweep" / "report").resolve()
    assert default_out_dir(found[:1]) == (tmp_path / "sweep" / "0_gmnn" / "report").resolve()
    assert resolve_checkpoints([found[1]]) == [found[1]]
    with pytest.raises(FileNotFoundError, match="does not exist"):
        resolve_checkpoints(str(tmp_path / "nope.ckpt"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no .ckpt files"):
        resolve_checkpoints(str(tmp_path / "empty"))


def test_graph_conditions_from_a_batch():
    batch = Batch.from_data_list([make_graph(0), make_graph(1), make_graph(2)])
    conds = graph_conditions(batch)
    assert [c["lighting"] for c in conds] == ["good", "low", "good"]
    assert [c["n_objects"] for c in conds] == ["2", "5", "2"]


def test_report_options_are_checked():
    rc = merge_report_cfg({"timing": {"batch_size": 8}, "matching": {"unknown": "none"}})
    assert rc["timing"]["batch_size"] == 8 and rc["timing"]["num_graphs"] == 40
    assert rc["matching"] == {"val": "none", "known": "none", "unknown": "none"}
    assert rc["splits"] == ["val", "known", "unknown"]
    with pytest.raises(ValueError, match="report.colour"):
        merge_report_cfg({"colour": "red"})
    with pytest.raises(ValueError, match=r"^report\.timing\.batchsize: unknown key; did you mean report\.timing\.batch_size\?$"):
        merge_report_cfg({"timing": {"batchsize": 8}})
    with pytest.raises(ValueError, match="report.matching.unknown"):
        merge_report_cfg({"matching": {"unknown": "greedy"}})
    with pytest.raises(ValueError, match="report.splits"):
        merge_report_cfg({"splits": ["train"]})


def test_timing_reports_per_graph_times():
    graphs = [make_graph(i, n=32) for i in range(5)]
    t = time_model(TinyPointNet(num_classes=3), graphs, "cpu", batch_size=2, repeats=2, warmup=1)
    assert t["num_graphs"] == 5 and t["batch_size"] == 2 and t["mean_events"] == 32
    assert t["sequential_ms"] > 0 and t["batched_ms_per_graph"] > 0 and t["sequential_ms_std"] >= 0
    with pytest.raises(ValueError, match="at least one graph"):
        time_model(TinyPointNet(), [], "cpu")
