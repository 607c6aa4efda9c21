"""A real GMNN, trained for two steps with the project's LightningModule and saved by
Lightning, predicts a synthetic recording through the API and the file path."""

import numpy as np
import pytest

from gmnn.data.formats import write_events_h5
from gmnn.inference import Segmenter
from gmnn.inference.recording import predict_file

DATA = {"source": "synthetic", "window_ms": 100, "stride_ms": None, "n_max": 512, "use_polarity": False,
        "class_agnostic": False}


def test_two_step_trained_gmnn_predicts(tmp_path):
    import lightning.pytorch as pl
    from torch_geometric.loader import DataLoader

    from gmnn.data.graphs import stream_to_graphs
    from gmnn.data.synthetic import generate_sequence
    from gmnn.training.module import SegmentationModule

    s = generate_sequence(0, n_objects=3, duration_s=0.3)
    graphs, _ = stream_to_graphs(s, window_us=100_000, n_max=512)
    model = {"_target_": "gmnn.models.GMNN", "num_classes": 16, "in_channels": 0, "widths": [8, 16, 16, 16, 16]}
    module = SegmentationModule(model, 16, data=DATA)
    trainer = pl.Trainer(max_steps=2, accelerator="cpu", logger=False, enable_checkpointing=False, limit_val_batches=0,
                         enable_progress_bar=False, enable_model_summary=False)
    trainer.fit(module, DataLoader(graphs, batch_size=2))
    ckpt = tmp_path / "gmnn.ckpt"
    trainer.save_checkpoint(ckpt)

    seg = Segmenter.from_checkpoint(ckpt, expected_variant="gmnn", stride_ms=50, batch_size=4)
    assert seg.n_max == 512 and seg.window_us == 100_000 and seg.info["global_step"] == 2
    full = seg.predict(s, return_scores=True)
    assert full.labels.shape == (len(s),) and full.labels.min() >= 0 and full.labels.max() < 16
    assert (full.window_start_us <= s.events["t"]).all() and (s.events["t"] < full.window_start_us + 100_000).all()
    probs = seg.predict_proba(s)
    np.testing.assert_allclose(probs.sum(1), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(probs.argmax(1), full.labels)
    np.testing.assert_array_equal(seg.predict(s), full.labels)  # deterministic in eval mode
    rec = write_events_h5(tmp_path / "seq.h5", s)
    r = predict_file(seg, rec, tmp_path / "seq.pred.npz", chunk_size=2000, progress=False, echo=None)
    z = np.load(r["output"])
    np.testing.assert_array_equal(z["pred"], full.labels)
    assert r["events"] == len(s) and r["realtime_factor"] > 0


@pytest.mark.slow
def test_train_py_checkpoint_through_predict_cli(tmp_path):
    """The whole path: train() from the Hydra config, then predict.py's run() with plots."""
    from gmnn.inference.cli import run
    from gmnn.training.config import compose
    from gmnn.commands.train import train

    ov = ["model=gmnn", "data=synthetic", f"data.root={tmp_path / 'data'}", f"data.cache_dir={tmp_path / 'cache'}",
          "data.synthetic.n_train=2", "data.synthetic.n_test=1", "data.synthetic.duration_s=0.2", "data.n_max=256",
          "data.batch_size=1", "data.progress=false", "data.cache_workers=0", "++model.widths=[8,16,16,16,16]",
          "trainer=fast", "trainer.max_epochs=1", "trainer.limit_train_batches=2", "trainer.limit_val_batches=1", "evaluate=false",
          f"output_dir={tmp_path / 'run'}"]
    result = train(compose("train", ov))
    rec = next((tmp_path / "data").rglob("left.mat"))
    [r] = run(compose("predict", [f"ckpt={result['last_checkpoint']}", f"input={rec.parent.parent}",
                                  f"output={tmp_path / 'pred.h5'}", "plots=true", "progress=false", "plot_frames=4"]))
    assert r["events"] > 0 and len(r["plots"]) == 3
