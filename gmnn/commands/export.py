"""The export command: make the packaged pretrained model: train the default (or take a
checkpoint), keep the weights in fp16, write ``gmnn/pretrained/<file>`` atomically
(:func:`gmnn.training.export.export_checkpoint`).

    python -m gmnn export                         # train `python train.py`'s default, then export
    python -m gmnn export --ckpt outputs/.../checkpoints/best-029.ckpt
    python -m gmnn export --out /tmp/model.ckpt trainer.max_epochs=5   # overrides go to training
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

from gmnn.pretrained import pretrained_path
from gmnn.training.export import export_checkpoint


def train_default(run_dir: Path, overrides: Sequence[str] = ()) -> Dict[str, Any]:
    """``python train.py [overrides]`` in this process, writing into ``run_dir``."""
    from gmnn.commands.train import train
    from gmnn.training.config import compose

    return train(compose("train", [f"output_dir={run_dir}", *overrides]))


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gmnn export", description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", help="export this checkpoint instead of training the default")
    ap.add_argument("--out", help=f"where to write (default: the packaged {pretrained_path()})")
    ap.add_argument("--run-dir", help="the training run's folder (default: outputs/pretrained/<date>_<time>)")
    ap.add_argument("overrides", nargs="*", help="config overrides for training, as for train.py")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    note: Dict[str, Any] = {}
    if args.ckpt:
        if args.overrides:
            ap.error("overrides apply to training; with --ckpt nothing is trained")
        src = Path(args.ckpt)
    else:
        run_dir = Path(args.run_dir or f"outputs/pretrained/{time.strftime('%Y-%m-%d_%H-%M-%S')}")
        t0 = time.perf_counter()
        result = train_default(run_dir, args.overrides)
        minutes = (time.perf_counter() - t0) / 60
        src = Path(result["best_checkpoint"])
        note = {"overrides": list(args.overrides), "train_minutes": round(minutes, 1)}
        for split, s in (result.get("evaluation") or {}).get(result["variant"], {}).items():
            if isinstance(s, dict) and "miou" in s:
                note[f"{split}_miou"] = round(float(s["miou"]), 4)
        print(f"export: trained in {minutes:.1f} min; run folder {run_dir}")
    dst = export_checkpoint(src, args.out, note=note)
    print(f"export: wrote {dst} ({dst.stat().st_size / 1e6:.2f} MB, fp16) from {src}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
