"""Panoptic quality of trained checkpoints per grouping radius, and identity switches
across the consecutive windows of the synthetic test streams (docs/models.md, "Instance heads").

    python benchmarks/instance_heads.py outputs/i29/offsets/checkpoints/best-*.ckpt --radius 0.01 0.02 0.04
    python benchmarks/instance_heads.py CKPT_A CKPT_B          # each at its own radius
    python benchmarks/instance_heads.py CKPT --radius 0.0175 --min-size 60 --track-radius 0.0175 \
        --data root=$GMNN_DATA/synthetic cache_dir=$GMNN_CACHE   # a checkpoint trained elsewhere

Per checkpoint and split (val, known, unknown; the data config stored in the checkpoint):
PQ and PQ_th (objects only) of the model's instances at each ``--radius`` (a model with an
instance head; the network runs once, only the grouping is repeated) and of the
class-only reference (pixel components of its object events). Then, at the model's own
radius (or ``--track-radius``), identity switches per split: the windows of each
sequence in time order, ids carried by :class:`gmnn.instances.IdTracker` as the
Segmenter does, switches counted by :func:`gmnn.instances.count_id_switches`, and the
rate per object per second of stream.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SPLITS = (("val", "val"), ("known", "test_known"), ("unknown", "test"))


@torch.inference_mode()
def outputs(model, ds):
    """Per window: (graph, predicted labels, raw instance output or None)."""
    from gmnn.evaluation.panoptic_eval import model_outputs
    from torch_geometric.data import Batch

    out = []
    for i in range(len(ds)):
        g = ds[i]
        b = Batch.from_data_list([g])
        logits, raw = model_outputs(model, b)
        out.append((b, logits.argmax(1), raw))
    return out


def pq(model, runs, components: bool = False):
    from gmnn.evaluation.panoptic_eval import component_ids, instance_ids
    from gmnn.panoptic import PanopticQuality

    m = PanopticQuality(2, class_agnostic=True, sync_on_compute=False)
    for b, pred, raw in runs:
        ids = component_ids(b, pred) if components else instance_ids(model, b, pred, raw)
        m.update(pred, ids, b.y, b.instance, b.batch)
    return m.compute()


def switches(model, runs):
    from gmnn.evaluation.panoptic_eval import instance_ids
    from gmnn.instances import IdTracker, count_id_switches

    seqs = defaultdict(list)
    for b, pred, raw in runs:
        seqs[b.sequence[0]].append((int(b.window_start_us[0]), b, pred, raw))
    total = {"switches": 0, "tracked": 0, "object_seconds": 0.0, "transitions": 0}
    for wins in seqs.values():
        wins.sort(key=lambda w: w[0])
        tracker, pairs = IdTracker(), []
        for _, b, pred, raw in wins:
            ids = instance_ids(model, b, pred, raw).numpy()
            pairs.append((b.instance.numpy(), tracker.assign(b.pix.numpy(), ids)))
        c = count_id_switches(pairs)
        seconds = len(wins) * float(wins[0][1].window_us[0]) / 1e6
        total["switches"] += c["switches"]
        total["tracked"] += c["tracked"]
        total["object_seconds"] += c["objects"] * seconds
        total["transitions"] += len(wins) - 1
    total["per_object_second"] = total["switches"] / max(total["object_seconds"], 1e-9)
    return total


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("ckpt", nargs="+")
    ap.add_argument("--radius", type=float, nargs="*", default=[], help="grouping radii to score (instance heads)")
    ap.add_argument("--min-size", type=int, default=None, help="the grouping's min_size (default: the model's)")
    ap.add_argument("--track-radius", type=float, default=None, help="radius for the id switches (default: the model's)")
    ap.add_argument("--data", nargs="*", default=[], metavar="KEY=VALUE",
                    help="override keys of the checkpoint's data config (its stored root and cache_dir are relative "
                         "to where it was trained)")
    args = ap.parse_args(argv)
    overrides = {}
    for item in args.data:
        key, sep, value = item.partition("=")
        if not sep or not key:
            ap.error(f"--data: expected KEY=VALUE, got {item!r}")
        overrides[key] = value

    from gmnn.evaluation.evaluate import build_datamodule
    from gmnn.training.checkpoint import load_model

    torch.set_num_threads(1)
    for path in args.ckpt:
        model, info = load_model(path, map_location="cpu")
        model.eval()
        unknown = sorted(set(overrides) - set(info["data_config"]))
        if unknown:
            raise SystemExit(f"--data: {path} has no data key {unknown[0]!r} (it has {', '.join(sorted(info['data_config']))})")
        dm = build_datamodule({**info["data_config"], **overrides}, stored_in=Path(path))
        dm.setup("test")
        head = getattr(model, "instance_head", None)
        own = None if head is None else head.radius
        if head is not None and args.min_size is not None:
            head.min_size = args.min_size
        print(f"== {path} (head: {None if head is None else type(head).__name__}, radius {own}, "
              f"min_size {getattr(head, 'min_size', None)})")
        for name, split in SPLITS:
            ds = dm.dataset(split)
            if not len(ds):
                continue
            runs = outputs(model, ds)
            cc = pq(model, runs, components=True)
            line = f"{name:8s} class-only PQ {cc['pq']:.1%} PQ_th {cc['pq_th']:.1%}"
            for r in (args.radius if head is not None else []):
                head.radius = r
                q = pq(model, runs)
                line += f" | r={r:g}: PQ {q['pq']:.1%} PQ_th {q['pq_th']:.1%}"
            if head is not None:
                head.radius = args.track_radius or own
                q = pq(model, runs)
                line += f" | own r={head.radius:g}: PQ {q['pq']:.1%} PQ_th {q['pq_th']:.1%} SQ {q['sq']:.1%} RQ {q['rq']:.1%}"
            s = switches(model, runs)
            line += (f" | id switches {s['switches']} over {s['transitions']} transitions, {s['tracked']} tracked, "
                     f"{s['per_object_second']:.2f} per object-second")
            print(line, flush=True)


if __name__ == "__main__":
    main()
