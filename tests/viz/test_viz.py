"""Pictures: PNG projections (prediction beside truth), GIF animation, self-contained 3-D HTML."""

import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from gmnn.data.events import EventStream, empty_events
from gmnn.viz import animate, class_names, html_3d, label_colors, legend_entries, palette, plot_window
from gmnn.viz.colors import BACKGROUND_RGB, UNLABELLED_RGB, instance_colors, instance_rgb, to_hex


def scene(n=6000, seed=0, labelled=True):
    """A background of noise with two square objects (classes 3 and 7, instances 1 and 2)
    drifting right."""
    rng = np.random.default_rng(seed)
    ev = empty_events(n)
    ev["t"] = np.sort(rng.integers(0, 200_000, n))
    lab = rng.choice([0, 3, 7], n, p=[0.4, 0.3, 0.3])
    drift = (ev["t"] / 200_000 * 40).astype(int)
    x = rng.integers(0, 346, n)
    y = rng.integers(0, 260, n)
    x[lab == 3] = 40 + drift[lab == 3] + rng.integers(0, 50, (lab == 3).sum())
    y[lab == 3] = 60 + rng.integers(0, 50, (lab == 3).sum())
    x[lab == 7] = 200 + drift[lab == 7] + rng.integers(0, 50, (lab == 7).sum())
    y[lab == 7] = 150 + rng.integers(0, 50, (lab == 7).sum())
    ev["x"], ev["y"], ev["p"] = x, y, rng.integers(0, 2, n)
    ev["label"] = lab if labelled else -1
    if labelled:
        ev["instance"] = np.select([lab == 3, lab == 7], [1, 2], 0)
    return EventStream(ev, (346, 260))


def predicted_instances(s):
    """A "model's" stream-stable ids: the left square split in two (ids 5, 9), the right one 14."""
    ev = s.events
    return np.select([(ev["label"] == 3) & (ev["y"] < 85), ev["label"] == 3, ev["label"] == 7], [5, 9, 14], 0)


NAMES = class_names(16)


def test_palette_and_names():
    pal = palette(16)
    assert pal.shape == (16, 3) and tuple(pal[0]) == BACKGROUND_RGB
    assert len({tuple(c) for c in pal}) == 16  # distinct colours
    cols = label_colors([-1, 0, 5], 16)
    assert tuple(cols[0]) == UNLABELLED_RGB and tuple(cols[1]) == BACKGROUND_RGB and tuple(cols[2]) == tuple(pal[5])
    assert NAMES[0] == "background" and NAMES[1] == "mug" and NAMES[15] == "banana"
    assert class_names(2) == {0: "background", 1: "object"}
    assert class_names(16, {"source": "esd"})[12] == "unknown object 2"
    entries = legend_entries(np.array([7, 0, -1, 7]), NAMES, 16)
    assert [e[0] for e in entries] == ["0: background", "7: cross block", "unlabelled"]


def test_instance_colours_stable_per_id_and_distinct():
    ids = np.arange(1, 41)
    cols = instance_colors(ids)
    assert len({to_hex(c) for c in cols}) == 40  # 40 ids, 40 colours
    d = np.abs(cols[:, None] - cols[None]).max(axis=2) + np.eye(40)
    assert d.min() > 0.03  # no two of them nearly equal
    step = np.abs(cols[1:] - cols[:-1]).max(axis=1)
    assert step.min() > 0.3  # consecutive ids (new objects of a stream) clearly apart
    # from the id alone: the same colour whatever else is in the picture, in any order
    assert np.array_equal(instance_colors([7, 3, 7])[[0, 2]], instance_colors([7, 7]))
    assert tuple(instance_colors([12, 1, 2])[0]) == instance_rgb(12)
    assert all(np.abs(np.array(instance_rgb(k)) - BACKGROUND_RGB).max() > 0.2 for k in ids)  # never background grey
    mixed = instance_colors([0, -1, 4])
    assert tuple(mixed[0]) == BACKGROUND_RGB and tuple(mixed[1]) == UNLABELLED_RGB and tuple(mixed[2]) == instance_rgb(4)
    assert instance_colors([]).shape == (0, 3)
    with pytest.raises(ValueError, match="instance_id: expected an id >= 1"):
        instance_rgb(0)


def test_plot_window_instance_rows(tmp_path):
    s = scene()
    pred, inst = s.events["label"].copy(), predicted_instances(s)
    fig = plot_window(s, pred, class_names=NAMES, num_classes=16, instances=inst)
    titles = [ax.get_title() for ax in fig.axes[::2]]
    assert titles == ["predicted: x–y", "predicted instances (3): x–y", "ground truth: x–y", "true instances (2): x–y"]
    # the class legend stays the classes' own
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["0: background", "3: book", "7: cross block"]
    out = plot_window(s, pred, path=tmp_path / "w.png", num_classes=16, instances=inst)
    img = Image.open(out)
    for k in (1, 2, 5, 9, 14):  # every predicted and every true instance drawn in its colour
        assert _colour_share(img, instance_rgb(k), tol=6) > 0.0005, k
    # truth shown without its instances, or no truth at all
    assert len(plot_window(s, pred, instances=inst, truth_instances=False).axes) == 6
    assert len(plot_window(s, pred, truth=False, instances=inst).axes) == 4
    # a Prediction brings its own ids
    from gmnn.inference.streaming import Prediction

    n = len(pred)
    p = Prediction(pred.astype(np.int16), np.ones(n, np.float32), np.zeros(n, np.int64), np.zeros(n, np.int64),
                   np.ones(n, bool), None, inst.astype(np.int32))
    assert [ax.get_title() for ax in plot_window(s, p).axes[::2]][1] == "predicted instances (3): x–y"
    # a window of the stream keeps the ids of its own events
    fig = plot_window(s, pred, instances=inst, t_range_us=(0, 20_000))
    assert fig.axes[2].get_title().startswith("predicted instances (")
    with pytest.raises(ValueError, match=r"instances: expected one label per event \(6000\)"):
        plot_window(s, pred, instances=inst[:10])


def test_animation_by_instance(tmp_path):
    s = scene(4000)
    inst = predicted_instances(s)
    out = animate(s, s.events["label"], path=tmp_path / "i.gif", num_frames=3, instances=inst)
    img = Image.open(out)
    img.seek(1)
    for k in (5, 9, 14):
        assert _colour_share(img, instance_rgb(k), tol=10) > 0.0005, k
    with pytest.raises(ValueError, match=r"instances: expected one id per event \(4000\)"):
        animate(s, path=tmp_path / "j.gif", instances=inst[:3])


def _colour_share(img, rgb, tol=12):
    a = np.asarray(img.convert("RGB")).astype(int)
    target = np.array([int(round(v * 255)) for v in rgb])
    return float((np.abs(a - target).max(axis=2) <= tol).mean())


def test_plot_window_png_prediction_beside_truth(tmp_path):
    s = scene()
    pred = s.events["label"].copy()
    pred[pred == 7] = 2  # the "model" confuses one object
    fig = plot_window(s, pred, class_names=NAMES, num_classes=16)
    assert len(fig.axes) == 4  # (prediction, truth) x (x–y, x–t)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["predicted: x–y", "predicted: x–t", "ground truth: x–y", "ground truth: x–t"]
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["0: background", "2: box", "3: book", "7: cross block"]
    out = plot_window(s, pred, path=tmp_path / "w.png", class_names=NAMES, num_classes=16)
    img = Image.open(out)
    assert img.format == "PNG" and img.size[0] > 800
    pal = palette(16)
    for c in (2, 3, 7):  # the class colours are really drawn
        assert _colour_share(img, pal[c]) > 0.001, c
    assert [p.name for p in tmp_path.iterdir()] == ["w.png"]
    # no prediction, unlabelled events: one row
    assert len(plot_window(scene(labelled=False)).axes) == 2
    # one window of the stream
    fig = plot_window(s, pred, t_range_us=(50_000, 100_000))
    assert "events" in fig._suptitle.get_text()
    n_in = int(((s.events["t"] >= 50_000) & (s.events["t"] < 100_000)).sum())
    assert fig._suptitle.get_text().startswith(f"{n_in} events")


def test_plot_window_bad_input(tmp_path):
    s = scene(100)
    with pytest.raises(ValueError, match=r"pred: expected one label per event \(100\)"):
        plot_window(s, np.zeros(5))
    with pytest.raises(ValueError, match="expected a file name ending in .png"):
        plot_window(s, path=tmp_path / "w.jpg")
    with pytest.raises(ValueError, match="t_range_us"):
        plot_window(s, t_range_us=(5, 5))


def test_animation_gif(tmp_path):
    s = scene(4000)
    out = animate(s, s.events["label"], path=tmp_path / "a.gif", num_frames=6, fps=5, class_names=NAMES)
    img = Image.open(out)
    assert img.format == "GIF" and img.n_frames == 6
    # the objects drift right: their colour's centre of mass moves between the first and last frame
    pal = palette(16)

    def centre(frame):
        img.seek(frame)
        a = np.asarray(img.convert("RGB")).astype(int)
        target = np.array([int(round(v * 255)) for v in pal[3]])
        cols = np.nonzero((np.abs(a - target).max(axis=2) <= 12).any(axis=0))[0]
        return cols.mean()

    assert centre(5) > centre(0) + 5
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]
    with pytest.raises(ValueError, match="num_frames"):
        animate(s, path=tmp_path / "b.gif", num_frames=0)
    with pytest.raises(ValueError, match="ending in .gif"):
        animate(s, path=tmp_path / "b.mp4")


# just enough of a browser for one frame of the viewer, counting what it draws
STUB_DOM = """
var calls = {fillRect: 0, stroke: 0, legend: 0};
function el() { return {style: {}, textContent: "", innerHTML: "", appendChild: function (c) {
  if (this.isLegend) { calls.legend++; } }, addEventListener: function () {}}; }
var ctx = {clearRect: function () {}, beginPath: function () {}, moveTo: function () {}, lineTo: function () {},
  stroke: function () { calls.stroke++; }, fillText: function () {}, fillRect: function () { calls.fillRect++; }};
var canvas = el(); canvas.width = 900; canvas.height = 650; canvas.getContext = function () { return ctx; };
var legendEl = el(); legendEl.isLegend = true;
var els = {"gmnn-data": {textContent: __DATA__}, cv: canvas, legend: legendEl};
var document = {getElementById: function (id) { return els[id] || (els[id] = el()); },
  createElement: function () { return el(); }, createTextNode: function () { return {}; },
  getElementsByName: function () { return []; }};
var frames = 0;
var window = {addEventListener: function () {}, requestAnimationFrame: function (f) { if (++frames < 3) { f(); } }};
"""


def _embedded(page):
    m = re.search(r'<script type="application/json" id="gmnn-data">(.*?)</script>', page, re.S)
    return json.loads(m.group(1))


def test_html_3d_is_self_contained(tmp_path):
    s = scene(6000)
    pred = s.events["label"].copy()
    pred[:100] = 5
    names = {**NAMES, 3: "book </script> & co"}  # must not break the page
    out = html_3d(s, pred, path=tmp_path / "v.html", max_points=2500, class_names=names, num_classes=16)
    page = out.read_text()
    assert "http://" not in page and "https://" not in page and "<script src" not in page and "<link" not in page
    assert page.count("</script>") == 2  # the JSON element and the viewer, nothing injected
    data = _embedded(page)
    assert len(data["x"]) == len(data["y"]) == len(data["t"]) == len(data["pred"]) == len(data["truth"]) == 2500
    assert data["n_total"] == 6000 and data["w"] == 346 and data["h"] == 260
    assert data["names"]["3"] == "book </script> & co" and data["names"]["1"] == "mug"
    assert max(data["t"]) <= 4095 and min(data["t"]) == 0
    assert set(data["truth"]) <= {0, 3, 7} and 5 in set(data["pred"])
    # a subsample of real events: every embedded (x, y, class) exists in the input
    have = set(zip(s.events["x"].tolist(), s.events["y"].tolist(), s.events["label"].tolist()))
    assert all((x, y, c) in have for x, y, c in zip(data["x"][:300], data["y"][:300], data["truth"][:300]))
    node = shutil.which("node")
    if node:  # the inline viewer runs: one frame in a stub DOM draws every shown point once
        js = re.findall(r"<script>(.*?)</script>", page, re.S)[0]
        (tmp_path / "viewer.js").write_text(STUB_DOM.replace("__DATA__", json.dumps(json.dumps(data))) + js
                                            + "\nconsole.log(JSON.stringify(calls));")
        r = subprocess.run([node, str(tmp_path / "viewer.js")], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        calls = json.loads(r.stdout.strip().splitlines()[-1])
        assert calls["fillRect"] == 2500 and calls["legend"] == len(set(data["pred"])) and calls["stroke"] == 1
    assert data["pred_inst"] is None and data["truth_inst"] is None  # no instance ids given: no instance modes
    inst = predicted_instances(s)
    data = _embedded(html_3d(s, pred, path=tmp_path / "i.html", max_points=2500, instances=inst).read_text())
    assert len(data["pred_inst"]) == len(data["truth_inst"]) == 2500
    assert set(data["pred_inst"]) == {0, 5, 9, 14} and set(data["truth_inst"]) == {0, 1, 2}
    assert data["inst_colors"] == {str(k): to_hex(instance_rgb(k) if k else BACKGROUND_RGB) for k in (0, 1, 2, 5, 9, 14)}
    have = set(zip(s.events["x"].tolist(), s.events["y"].tolist(), inst.tolist()))  # ids stay with their events
    assert all((x, y, k) in have for x, y, k in zip(data["x"][:300], data["y"][:300], data["pred_inst"][:300]))
    small = _embedded(html_3d(scene(50, labelled=False), path=tmp_path / "u.html").read_text())
    assert small["truth"] is None and set(small["pred"]) == {-1} and len(small["x"]) == 50
    with pytest.raises(ValueError, match="ending in .html"):
        html_3d(s, path=tmp_path / "v.txt")
    with pytest.raises(ValueError, match="max_points"):
        html_3d(s, path=tmp_path / "v2.html", max_points=0)


def test_report_windows_plot_has_instance_columns(tmp_path):
    from gmnn.evaluation.evaluate import RunResult
    from gmnn.evaluation.plots import plot_windows

    s = scene(3000)
    ev = s.events
    sample = {"xy": np.stack([ev["x"], ev["y"]], 1), "is_pixels": True, "y": (ev["label"] > 0).astype(int),
              "pred": (ev["label"] > 0).astype(int), "title": "w", "split": "known"}
    run = RunResult("gmnn", "gmnn", None, 1, 2, samples=[dict(sample)])
    img = Image.open(plot_windows(run, tmp_path / "plain.png"))
    assert img.size[0] < 1000 and _colour_share(img, instance_rgb(5), tol=6) == 0  # two columns, no instances
    sample.update(instance=ev["instance"], pred_instance=predicted_instances(s))
    run = RunResult("gmnn", "gmnn", None, 1, 2, samples=[sample])
    img = Image.open(plot_windows(run, tmp_path / "inst.png"))
    assert img.size[0] > 1500  # four columns: truth, prediction, true and predicted instances
    for k in (1, 2, 5, 9, 14):
        assert _colour_share(img, instance_rgb(k), tol=6) > 0.0005, k
