"""The 3-D HTML view in a real browser: headless Chromium opens a generated page, a
screenshot of its canvas holds points in each class's colour, and unticking a class in
the legend (a real mouse click) removes that colour from the canvas; the instance modes
(a click on their radio button) colour each predicted or true instance in its own colour,
and unticking an instance removes it.

Chromium is driven over its DevTools protocol on a pipe (``--remote-debugging-pipe``:
JSON messages ending in NUL on file descriptors 3 and 4), so nothing but the browser
is needed. Skipped, with the reason, where no Chromium/Chrome is installed (Debian:
``apt-get install chromium``; ``.ci/run`` installs it).
"""

import base64
import io
import json
import os
import select
import shutil
import subprocess
import time

import numpy as np
import pytest
from PIL import Image

from gmnn.viz import html_3d, palette
from gmnn.viz.colors import instance_rgb, to_hex
from test_viz import predicted_instances, scene  # noise with two square objects, classes 3 and 7, instances 1 and 2

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
BROWSER = next((shutil.which(b) for b in BROWSERS if shutil.which(b)), None)
pytestmark = pytest.mark.skipif(BROWSER is None, reason=f"no headless browser installed (looked for {', '.join(BROWSERS)}; "
                                "Debian: apt-get install chromium)")


class Chromium:
    """Headless Chromium with one page, commands sent over the DevTools pipe."""

    def __init__(self, url, profile, timeout=60.0):
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()
        fds = {3: to_browser_r, 4: from_browser_w}

        def child_fds():  # the protocol's fixed descriptors 3 (commands in) and 4 (replies out)
            for target, fd in fds.items():
                os.dup2(fd, target)

        self.proc = subprocess.Popen(
            [BROWSER, "--headless=new", "--no-sandbox", "--disable-gpu", "--remote-debugging-pipe",
             "--force-device-scale-factor=1", "--force-color-profile=srgb", "--hide-scrollbars",
             "--window-size=1200,800", "--no-first-run", "--disable-extensions", f"--user-data-dir={profile}", url],
            pass_fds=(3, 4), preexec_fn=child_fds, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        os.close(to_browser_r)
        os.close(from_browser_w)
        self.timeout, self._id, self._buf, self.session = timeout, 0, b"", None
        page = next(t for t in self.call("Target.getTargets")["targetInfos"] if t["type"] == "page")
        self.session = self.call("Target.attachToTarget", targetId=page["targetId"], flatten=True)["sessionId"]

    def call(self, method, **params):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if self.session and not method.startswith(("Target.", "Browser.")):
            msg["sessionId"] = self.session
        os.write(self._to_browser, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + self.timeout
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise RuntimeError(f"{method}: {reply['error']}")
                    return reply["result"]
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._from_browser], [], [], left)[0]:
                raise TimeoutError(f"Chromium did not answer {method} within {self.timeout} s")
            chunk = os.read(self._from_browser, 1 << 20)
            if not chunk:
                raise RuntimeError(f"Chromium exited: {self.proc.stderr.read().decode(errors='replace')[-2000:]}")
            self._buf += chunk

    def js(self, expression):
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def close(self):
        try:
            self.call("Browser.close")
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._to_browser)
        os.close(self._from_browser)


NEXT_FRAMES = "new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))"


def canvas_pixels(browser):
    """The canvas as drawn now (RGB array), not the legend's colour swatches beside it."""
    browser.js(NEXT_FRAMES)  # the page redraws in requestAnimationFrame
    box = browser.js("(() => { const r = document.getElementById('cv').getBoundingClientRect();"
                     " return [r.x, r.y, r.width, r.height]; })()")
    png = browser.call("Page.captureScreenshot", format="png",
                       clip={"x": box[0], "y": box[1], "width": box[2], "height": box[3], "scale": 1})["data"]
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(png))).convert("RGB")).astype(np.int16)


def colour_count(img, hex_colour, tol=2):
    rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)], dtype=np.int16)
    return int((np.abs(img - rgb).max(axis=2) <= tol).sum())


def click(browser, selector_js):
    """Click the element that the JavaScript expression ``selector_js`` finds, with the mouse."""
    x, y = browser.js(f"""(() => {{ const r = ({selector_js}).getBoundingClientRect();
        return [r.x + r.width / 2, r.y + r.height / 2]; }})()""")
    for kind in ("mousePressed", "mouseReleased"):
        browser.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)
    return browser.js(f"({selector_js}).checked")


def legend_box(prefix):
    return (f"[...document.querySelectorAll('#legend label')].find(l => l.textContent.startsWith('{prefix}'))"
            ".querySelector('input')")


def click_legend(browser, cls):
    """Click the legend checkbox of class ``cls`` with the mouse, as a person would."""
    return click(browser, legend_box(f"{cls}: "))


def legend_texts(browser):
    return browser.js("[...document.querySelectorAll('#legend label')].map(l => l.textContent)")


def test_html_view_draws_each_class_and_legend_toggles_remove_it(tmp_path):
    s = scene(6000)
    page = html_3d(s, path=tmp_path / "view.html", num_classes=8)
    colours = {c: to_hex(palette(8)[c]) for c in (0, 3, 7)}
    assert len(set(colours.values())) == 3
    browser = Chromium(page.resolve().as_uri(), tmp_path / "profile")
    try:
        deadline = time.monotonic() + 30
        while browser.js("document.querySelectorAll('#legend label').length") != 3:
            assert time.monotonic() < deadline, "the page never built its legend"
            time.sleep(0.1)
        before = canvas_pixels(browser)
        counts = {c: colour_count(before, h) for c, h in colours.items()}
        assert all(n > 200 for n in counts.values()), counts  # thousands of points of each class drawn
        assert click_legend(browser, 3) is False
        hidden3 = canvas_pixels(browser)
        assert colour_count(hidden3, colours[3]) == 0  # class 3 gone from the canvas
        assert colour_count(hidden3, colours[7]) > 200 and colour_count(hidden3, colours[0]) > 200
        assert click_legend(browser, 7) is False
        assert colour_count(canvas_pixels(browser), colours[7]) == 0
        assert click_legend(browser, 3) is True  # ticked again: drawn again
        assert colour_count(canvas_pixels(browser), colours[3]) > 200
    finally:
        browser.close()


def test_html_view_colours_instances_and_toggles_them(tmp_path):
    s = scene(6000)
    inst = predicted_instances(s)  # the left square split into ids 5 and 9, the right one 14
    page = html_3d(s, s.events["label"], path=tmp_path / "view.html", num_classes=8, instances=inst)
    ids = {k: to_hex(instance_rgb(k)) for k in (1, 2, 5, 9, 14)}
    classes = {c: to_hex(palette(8)[c]) for c in (3, 7)}
    assert len(set(ids.values()) | set(classes.values())) == 7
    browser = Chromium(page.resolve().as_uri(), tmp_path / "profile")
    try:
        deadline = time.monotonic() + 30
        while browser.js("document.querySelectorAll('#legend label').length") != 3:
            assert time.monotonic() < deadline, "the page never built its legend"
            time.sleep(0.1)
        by_class = canvas_pixels(browser)
        assert all(colour_count(by_class, h) > 200 for h in classes.values())
        assert all(colour_count(by_class, h) == 0 for h in ids.values())  # class mode: no instance colours
        assert click(browser, "document.querySelector('input[value=pinst]')") is True
        assert [t.split(" (")[0] for t in legend_texts(browser)] == ["no instance", "instance 5", "instance 9", "instance 14"]
        pinst = canvas_pixels(browser)
        assert all(colour_count(pinst, ids[k]) > 200 for k in (5, 9, 14)), {k: colour_count(pinst, ids[k]) for k in ids}
        assert all(colour_count(pinst, h) == 0 for h in classes.values())  # instance mode: no class colours
        assert click(browser, legend_box("instance 9 ")) is False
        hidden9 = canvas_pixels(browser)
        assert colour_count(hidden9, ids[9]) == 0 and colour_count(hidden9, ids[5]) > 200
        assert click(browser, "document.querySelector('input[value=tinst]')") is True
        tinst = canvas_pixels(browser)
        assert colour_count(tinst, ids[1]) > 200 and colour_count(tinst, ids[2]) > 200
        assert all(colour_count(tinst, ids[k]) == 0 for k in (5, 9, 14))
        # the class toggles are the classes' own: hiding instance 9 hid no class
        assert click(browser, "document.querySelector('input[value=pred]')") is True
        assert colour_count(canvas_pixels(browser), classes[3]) > 200
    finally:
        browser.close()
