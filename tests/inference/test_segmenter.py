"""The Python API: Segmenter.from_checkpoint, predict / predict_proba / stream, graphs as in
training, devices and sensor sizes."""

import numpy as np
import pytest
import torch

from gmnn_inference_stubs import TimeBinNet, TinySegNet, stream, tiny_checkpoint, write_checkpoint
from gmnn.data.graphs import events_to_graph, window_bounds
from gmnn.inference import Segmenter, resolve_device


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return tiny_checkpoint(tmp_path_factory.mktemp("ck") / "tiny.ckpt", num_classes=4, n_max=500, window_ms=80)


def test_from_checkpoint_takes_the_training_windows(ckpt):
    seg = Segmenter.from_checkpoint(ckpt)
    assert seg.window_us == 80_000 and seg.stride_us is None and seg.n_max == 500 and seg.num_classes == 4
    assert seg.sensor_size == (346, 260) and seg.class_names[1] == "mug" and not seg.model.training
    assert seg.info["variant"] == "tinysegnet"
    over = Segmenter.from_checkpoint(ckpt, window_ms=50, stride_ms=25, n_max=100, batch_size=2, rule="mean")
    assert (over.window_us, over.stride_us, over.n_max, over.batch_size, over.rule) == (50_000, 25_000, 100, 2, "mean")
    with pytest.raises(ValueError, match="stride_us.*exceeds"):
        Segmenter.from_checkpoint(ckpt, stride_ms=200)
    with pytest.raises(ValueError, match="window_ms: expected a positive number"):
        Segmenter.from_checkpoint(ckpt, window_ms=0)


def test_predict_labels_in_input_order_and_proba(ckpt):
    seg = Segmenter.from_checkpoint(ckpt, stride_ms=40)
    s = stream(20_000, 1_000_000, seed=1)
    labels = seg.predict(s)
    assert labels.shape == (20_000,) and labels.dtype == np.int16
    assert len(np.unique(labels)) >= 3  # the stub model is not constant
    full = seg.predict(s, return_scores=True)
    proba = seg.predict_proba(s)
    np.testing.assert_allclose(proba.sum(1), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(proba.argmax(1), labels)
    np.testing.assert_allclose(full.scores, proba.max(1), rtol=1e-6)
    # an unsorted structured array: windowed in (stable) time order, labels back in the caller's order
    perm = np.random.default_rng(0).permutation(20_000)
    shuffled = s.events[perm]
    order = np.argsort(shuffled["t"], kind="stable")
    want = np.empty(20_000, np.int16)
    want[order] = seg.predict(shuffled[order])
    got = seg.predict(shuffled)
    np.testing.assert_array_equal(got, want)
    # only events sharing a timestamp may swap places (and so graph membership)
    assert (got == labels[perm]).mean() > 0.99


def test_batching_does_not_change_results(ckpt):
    s = stream(8000, 800_000, seed=2)
    p1 = Segmenter.from_checkpoint(ckpt, batch_size=1).predict_proba(s)
    p8 = Segmenter.from_checkpoint(ckpt, batch_size=8).predict_proba(s)
    np.testing.assert_allclose(p1, p8, rtol=1e-4, atol=1e-5)


class Recorder(torch.nn.Module):
    """Returns uniform logits and keeps what it was given."""

    def __init__(self):
        super().__init__()
        self.seen = []

    def forward(self, batch):
        self.seen.append((batch.pos.clone(), batch.batch.clone(), None if "x" not in batch else batch.x.clone()))
        return torch.zeros(batch.pos.shape[0], 3)


@pytest.mark.parametrize("use_polarity", [False, True])
def test_graphs_are_built_as_in_training(use_polarity):
    rec = Recorder()
    seg = Segmenter(rec, 3, window_us=50_000, n_max=300, use_polarity=use_polarity, batch_size=3)
    s = stream(3000, 400_000, seed=3)
    seg.predict(s)
    wb = window_bounds(s.events["t"], 50_000)
    want = [events_to_graph(s.events[i0:i1], s.sensor_size, st, 50_000, 300, use_polarity) for st, _, i0, i1 in wb if i1 > i0]
    got_pos = torch.cat([p for p, _, _ in rec.seen])
    torch.testing.assert_close(got_pos, torch.cat([g.pos for g in want]), rtol=0, atol=0)
    assert [int(b.max()) + 1 for _, b, _ in rec.seen] == [3, 3, 2]  # 8 windows in groups of batch_size 3
    if use_polarity:
        torch.testing.assert_close(torch.cat([x for _, _, x in rec.seen]), torch.cat([g.x for g in want]))
    else:
        assert all(x is None for _, _, x in rec.seen)


def test_stream_yields_each_packet_once_in_order(ckpt):
    seg = Segmenter.from_checkpoint(ckpt, stride_ms=40, batch_size=1)
    s = stream(12_000, 1_200_000, seed=4)
    want = seg.predict(s)
    cuts = np.unique(np.r_[0, np.random.default_rng(1).integers(0, 12_000, 60), 12_000])
    packets = [s.events[a:b] for a, b in zip(cuts[:-1], cuts[1:])]
    pulled = []

    def source():  # records how far the source had been read when each result came out
        for i, p in enumerate(packets):
            pulled.append(i)
            yield p

    got, lag = [], []
    for i, (pkt, pred) in enumerate(seg.stream(source())):
        assert pkt is packets[i] or np.array_equal(pkt, packets[i])
        assert len(pred) == pkt.shape[0]
        got.append(pred.labels)
        lag.append(s.events["t"][cuts[len(pulled)] - 1] - pkt["t"][-1] if pkt.shape[0] else 0)
    assert len(got) == len(packets)
    np.testing.assert_array_equal(np.concatenate(got), want)
    # a packet's labels come out once the source is at most a window + stride + one packet further
    gap = np.diff(s.events["t"][cuts[:-1]]).max()
    assert max(lag[:-5]) <= 80_000 + 40_000 + 2 * gap


def test_sensor_size_mismatch_needs_rescale(ckpt):
    s = stream(3000, 300_000, sensor_size=(640, 480), seed=5)
    seg = Segmenter.from_checkpoint(ckpt)
    with pytest.raises(ValueError, match="recording is 640x480 but the model was trained on 346x260.*rescale=true"):
        seg.predict(s)
    labels = Segmenter.from_checkpoint(ckpt, rescale=True).predict(s)
    assert labels.shape == (3000,)
    # a structured array is taken to come from the model's sensor: pixels beyond it are an error
    with pytest.raises(ValueError, match="outside the sensor 346x260"):
        seg.predict(s.events)


def test_devices():
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match="device: expected cpu, cuda"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="device='cuda': CUDA is not available here"):
            resolve_device("cuda")


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_gpu_matches_cpu(ckpt):
    s = stream(20_000, 1_000_000, seed=6)
    cpu = Segmenter.from_checkpoint(ckpt).predict_proba(s)
    gpu_seg = Segmenter.from_checkpoint(ckpt, device="cuda")
    assert next(gpu_seg.model.parameters()).is_cuda
    np.testing.assert_allclose(gpu_seg.predict_proba(s), cpu, rtol=1e-3, atol=1e-4)


def test_model_with_wrong_output_is_reported(tmp_path):
    class Bad(torch.nn.Module):
        def forward(self, batch):
            return torch.zeros(batch.pos.shape[0], 2)

    seg = Segmenter(Bad(), 5, window_us=100_000)
    with pytest.raises(ValueError, match=r"model: returned logits of shape \(\d+, 2\); expected \[\d+, 5\]"):
        seg.predict(stream(100, 50_000).events)


def test_checkpoint_problems_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        Segmenter.from_checkpoint(tmp_path / "none.ckpt")
    ck = write_checkpoint(tmp_path / "tb.ckpt", TimeBinNet(6), "gmnn_inference_stubs.TimeBinNet", {"num_classes": 6}, 6)
    with pytest.raises(ValueError, match="holds a 'timebinnet' model, but a 'gmnn' model"):
        Segmenter.from_checkpoint(ck, expected_variant="gmnn")
    bad = write_checkpoint(tmp_path / "bad.ckpt", TinySegNet(3), "gmnn_inference_stubs.TinySegNet", {"num_classes": 4}, 4)
    with pytest.raises(ValueError, match="weights do not fit"):
        Segmenter.from_checkpoint(bad)


def test_stream_passes_empty_packets_and_aedat_like_fields(ckpt):
    seg = Segmenter.from_checkpoint(ckpt, batch_size=2)
    s = stream(3000, 400_000, seed=7)
    pkt = np.zeros(3000, dtype=[("t", "<i8"), ("x", "<i2"), ("y", "<i2"), ("on", "?")])  # what aedat yields
    pkt["t"], pkt["x"], pkt["y"], pkt["on"] = s.events["t"], s.events["x"], s.events["y"], s.events["p"] == 1
    packets = [pkt[:1000], pkt[:0], pkt[1000:2500], pkt[:0], pkt[2500:]]
    out = list(seg.stream(iter(packets)))
    assert [len(pred) for _, pred in out] == [1000, 0, 1500, 0, 500]
    want = seg.predict(s.events)
    np.testing.assert_array_equal(np.concatenate([pred.labels for _, pred in out]), want)


def test_stored_training_sensor_size_is_checked(tmp_path):
    # training records the recordings' sensor in the checkpoint; it wins over the data source's default
    path = tiny_checkpoint(tmp_path / "wide.ckpt", num_classes=4, source="synthetic")
    ck = torch.load(path, weights_only=True)
    ck["gmnn"]["sensor_size"] = [640, 480]
    torch.save(ck, path)
    seg = Segmenter.from_checkpoint(path)
    assert seg.sensor_size == (640, 480)
    assert seg.predict(stream(2000, 200_000, sensor_size=(640, 480), seed=6)).shape == (2000,)
    with pytest.raises(ValueError, match="recording is 346x260 but the model was trained on 640x480"):
        seg.predict(stream(2000, 200_000, seed=6))
