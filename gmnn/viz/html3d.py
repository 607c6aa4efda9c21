"""An interactive 3-D (x, y, t) view of events as ONE self-contained HTML file.

No network and no libraries: the data are embedded as JSON and a small inline script
draws them on a 2-D canvas (orthographic projection, drag to rotate, wheel to zoom,
per-class or per-instance toggles, colouring by predicted or true class or, where instance
ids are given, by predicted or true instance: one colour per id,
:func:`gmnn.viz.colors.instance_rgb`). At most ``max_points`` events are
embedded (an even, seeded random subsample, kept in time order).
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Mapping, Optional

import numpy as np

from gmnn.data.events import UNLABELLED
from gmnn.viz.colors import BACKGROUND_RGB, instance_rgb, palette, to_hex, UNLABELLED_RGB
from gmnn.viz.images import prepare, prepare_instances

T_STEPS = 4095  # timestamps are embedded as integers 0..T_STEPS over the shown span

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ margin: 0; font: 13px sans-serif; background: #fff; color: #222; }}
#bar {{ padding: 6px 10px; border-bottom: 1px solid #ddd; }}
#wrap {{ display: flex; }}
#legend {{ padding: 8px 12px; min-width: 180px; max-height: 80vh; overflow-y: auto; }}
#legend label {{ display: block; white-space: nowrap; }}
.sw {{ display: inline-block; width: 11px; height: 11px; margin: 0 5px -1px 2px; border-radius: 2px; }}
canvas {{ cursor: grab; }}
</style></head>
<body>
<div id="bar"><b>{title}</b> &mdash; <span id="info"></span><br>
<label><input type="radio" name="mode" value="pred" checked> predicted</label>
<label id="truthbox"><input type="radio" name="mode" value="truth"> ground truth</label>
<label id="pinstbox"><input type="radio" name="mode" value="pinst"> predicted instances</label>
<label id="tinstbox"><input type="radio" name="mode" value="tinst"> true instances</label>
&nbsp; point size <input id="size" type="range" min="1" max="6" value="2">
&nbsp; <button id="reset">reset view</button> &nbsp; drag: rotate, wheel: zoom</div>
<div id="wrap"><canvas id="cv" width="900" height="650"></canvas><div id="legend"></div></div>
<script type="application/json" id="gmnn-data">{data}</script>
<script>
{script}
</script>
</body></html>
"""

_SCRIPT = r"""
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("gmnn-data").textContent);
  var n = D.x.length, cv = document.getElementById("cv"), ctx = cv.getContext("2d");
  var s = Math.max(D.w, D.h), X = new Float32Array(n), Y = new Float32Array(n), Z = new Float32Array(n);
  for (var i = 0; i < n; i++) {
    X[i] = (D.x[i] / D.w - 0.5) * 2 * D.w / s;
    Y[i] = (D.y[i] / D.h - 0.5) * 2 * D.h / s;
    Z[i] = (D.t[i] / D.tsteps - 0.5) * 2;
  }
  var LAB = { pred: D.pred, truth: D.truth, pinst: D.pred_inst, tinst: D.truth_inst }, mode = "pred", hidden = {};
  ["truth", "pinst", "tinst"].forEach(function (m) {
    if (LAB[m] === null) { document.getElementById(m + "box").style.display = "none"; }
  });
  function isInst() { return mode === "pinst" || mode === "tinst"; }
  function key(c) { return (isInst() ? "i" : "c") + c; }  // classes and instances toggle apart
  document.getElementById("info").textContent = n + " of " + D.n_total + " events shown, " +
      D.w + " x " + D.h + " px, " + (D.span_us / 1000).toFixed(1) + " ms";
  var yaw = -0.6, pitch = 0.35, zoom = 1.0, size = 2, dirty = true;
  function groups(lab) {  // indices per class or id, background / no instance (0) and unlabelled first, objects on top
    var g = {};
    if (lab === null) { return []; }
    for (var i = 0; i < n; i++) { var c = lab[i]; (g[c] = g[c] || []).push(i); }
    var keys = Object.keys(g).map(Number).sort(function (a, b) { return (a > 0) - (b > 0) || a - b; });
    return keys.map(function (k) { return [k, g[k]]; });
  }
  var G = {};
  Object.keys(LAB).forEach(function (m) { G[m] = groups(LAB[m]); });
  function colour(c) { return (isInst() ? D.inst_colors : D.colors)[String(c)] || D.unlabelled; }
  function name(c) {
    if (isInst()) { return c < 0 ? "unlabelled" : (c === 0 ? "no instance" : "instance " + c); }
    return c < 0 ? "unlabelled" : (D.names[String(c)] || ("class " + c));
  }
  function legend() {
    var el = document.getElementById("legend"); el.innerHTML = "";
    G[mode].forEach(function (kv) {
      var c = kv[0], lab = document.createElement("label"), box = document.createElement("input");
      box.type = "checkbox"; box.checked = !hidden[key(c)];
      box.onchange = function () { hidden[key(c)] = !box.checked; dirty = true; };
      var sw = document.createElement("span"); sw.className = "sw"; sw.style.background = colour(c);
      lab.appendChild(box); lab.appendChild(sw);
      var text = isInst() ? name(c) : (c >= 0 ? c + ": " : "") + name(c);
      lab.appendChild(document.createTextNode(text + " (" + kv[1].length + ")"));
      el.appendChild(lab);
    });
  }
  function project(x, y, z) {  // rotate about the vertical axis (yaw), then tilt (pitch)
    var cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    var x1 = cy * x + sy * z, z1 = -sy * x + cy * z;
    var y2 = cp * y - sp * z1;
    var k = 0.36 * Math.min(cv.width, cv.height) * zoom;
    return [cv.width / 2 + k * x1, cv.height / 2 + k * y2];
  }
  function axes() {
    var a = D.w / s, b = D.h / s, P = [];
    for (var i = 0; i < 8; i++) { P.push(project(i & 1 ? a : -a, i & 2 ? b : -b, i & 4 ? 1 : -1)); }
    ctx.strokeStyle = "#999"; ctx.lineWidth = 1; ctx.beginPath();
    [[0,1],[2,3],[4,5],[6,7],[0,2],[1,3],[4,6],[5,7],[0,4],[1,5],[2,6],[3,7]].forEach(function (e) {
      ctx.moveTo(P[e[0]][0], P[e[0]][1]); ctx.lineTo(P[e[1]][0], P[e[1]][1]);
    });
    ctx.stroke(); ctx.fillStyle = "#444"; ctx.font = "12px sans-serif";
    var px = project(a * 1.12, -b, -1), py = project(-a, b * 1.12, -1), pt = project(-a, -b, 1.12);
    ctx.fillText("x", px[0], px[1]); ctx.fillText("y", py[0], py[1]); ctx.fillText("t", pt[0], pt[1]);
  }
  function draw() {
    if (!dirty) { return; }
    dirty = false;
    ctx.clearRect(0, 0, cv.width, cv.height);
    axes();
    var r = size, h = r / 2;
    G[mode].forEach(function (kv) {
      if (hidden[key(kv[0])]) { return; }
      ctx.fillStyle = colour(kv[0]);
      var idx = kv[1];
      for (var j = 0; j < idx.length; j++) {
        var i = idx[j], p = project(X[i], Y[i], Z[i]);
        ctx.fillRect(p[0] - h, p[1] - h, r, r);
      }
    });
  }
  function loop() { draw(); window.requestAnimationFrame(loop); }
  var drag = null;
  cv.addEventListener("mousedown", function (e) { drag = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", function () { drag = null; });
  window.addEventListener("mousemove", function (e) {
    if (!drag) { return; }
    yaw += (e.clientX - drag[0]) * 0.01;
    pitch = Math.max(-1.57, Math.min(1.57, pitch + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY]; dirty = true;
  });
  cv.addEventListener("wheel", function (e) {
    e.preventDefault(); zoom = Math.max(0.2, Math.min(8, zoom * (e.deltaY < 0 ? 1.1 : 1 / 1.1))); dirty = true;
  }, { passive: false });
  document.getElementById("size").oninput = function (e) { size = Number(e.target.value); dirty = true; };
  document.getElementById("reset").onclick = function () { yaw = -0.6; pitch = 0.35; zoom = 1; dirty = true; };
  Array.prototype.forEach.call(document.getElementsByName("mode"), function (el) {
    el.onchange = function () { mode = el.value; legend(); dirty = true; };
  });
  legend();
  loop();
})();
"""


def _json_for_html(obj) -> str:
    # a "</" inside the JSON would end the <script> element early
    return json.dumps(obj, separators=(",", ":")).replace("</", "<\\/")


def _instance_hex(*ids) -> dict:
    """Colour per instance id present (0: the background grey)."""
    present = sorted({int(v) for a in ids if a is not None for v in np.unique(a) if v >= 0})
    return {str(k): to_hex(instance_rgb(k) if k > 0 else BACKGROUND_RGB) for k in present}


def html_3d(events, labels=None, sensor_size=None, path="events_3d.html", *, truth=None,
            max_points: int = 50_000, num_classes: Optional[int] = None,
            class_names: Optional[Mapping[int, str]] = None, title: str = "gmnn: events by class",
            t_range_us=None, seed: int = 0, overwrite: bool = True, instances=None, truth_instances=None) -> Path:
    """Write a self-contained interactive 3-D view of ``events`` in (x, y, t).

    ``labels``: predicted class per event (default: the events' labels); ``truth``: true
    classes (default: the events' labels when ``labels`` is given and they exist; False:
    none); ``instances`` / ``truth_instances``: predicted / true instance id per event, each
    a colouring mode of the page (``instances`` default to a Prediction's own ids,
    ``truth_instances`` to the events' instance column where predicted ids are given and
    ``truth`` is not False; False: none). At most ``max_points`` events are embedded.
    Returns ``path``.
    """
    from gmnn.data.formats import atomic_output

    if isinstance(max_points, bool) or int(max_points) < 1:
        raise ValueError(f"max_points: expected a positive integer, got {max_points!r}")
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"{path}: expected a file name ending in .html, got {path.suffix or '(no suffix)'!r}")
    inst, t_inst = prepare_instances(events, labels, instances, truth_instances, sensor_size, t_range_us)
    if truth is False and truth_instances is None:
        t_inst = None
    ev, pred, tru, (w, h) = prepare(events, labels, truth, sensor_size, t_range_us)
    if pred is None:  # colour by the events' own labels
        pred, tru = tru, None
    n_total = int(ev.shape[0])
    if n_total == 0:
        raise ValueError("events: nothing to show (no events)")
    if pred is None:
        pred = np.full(n_total, UNLABELLED, np.int64)
    if n_total > max_points:
        idx = np.sort(np.random.default_rng(seed).choice(n_total, size=int(max_points), replace=False))
    else:
        idx = np.arange(n_total)
    ev, pred = ev[idx], pred[idx]
    tru, inst, t_inst = (None if a is None else a[idx] for a in (tru, inst, t_inst))
    t = ev["t"].astype(np.int64)
    t_lo, span = int(t.min()), max(1, int(t.max() - t.min()))
    tq = np.rint((t - t_lo) * (T_STEPS / span)).astype(np.int64)
    used = np.concatenate([pred, tru]) if tru is not None else pred
    nc = int(num_classes or max(1, int(used.max()) + 1))
    pal = palette(max(nc, int(used.max()) + 1))
    names = {str(k): str(v) for k, v in (class_names or {}).items()}
    data = {
        "w": int(w), "h": int(h), "tsteps": T_STEPS, "span_us": span, "t0_us": t_lo, "n_total": n_total,
        "x": ev["x"].astype(int).tolist(), "y": ev["y"].astype(int).tolist(), "t": tq.tolist(),
        "pred": pred.astype(int).tolist(), "truth": None if tru is None else tru.astype(int).tolist(),
        "names": names, "colors": {str(c): to_hex(pal[c]) for c in range(pal.shape[0])},
        "unlabelled": to_hex(UNLABELLED_RGB),
        "pred_inst": None if inst is None else inst.astype(int).tolist(),
        "truth_inst": None if t_inst is None else t_inst.astype(int).tolist(),
        "inst_colors": _instance_hex(inst, t_inst),
    }
    page = _PAGE.format(title=html.escape(title), data=_json_for_html(data), script=_SCRIPT)
    with atomic_output(path, overwrite=overwrite) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return path


__all__ = ["html_3d", "T_STEPS"]
