"""Notebook 03's click tool in JupyterLab with ipympl, clicked with real mouse events.

The test runs the notebook's cells up to the tool (``%matplotlib widget``, ``INTERACTIVE = True``, the click
file under a temporary results folder), aims at chosen image pixels through the figure's transform
(``viz.image_to_canvas``), left-clicks them, right-clicks a hidden keypoint, undoes a wrong click with ``u``,
saves with ``s``, resizes the window and goes on; then the click file must hold the pixels aimed at, and
``python -m helpers label`` must accept it.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from lab_driver import kernel_json, notebook_copy, open_notebook, run_all, screenshot, wait_for

from helpers.core import io
from helpers.core.config import DATA_SAMPLES

NB = "03_triangulate_and_label.ipynb"
CANVAS = ("const c = document.querySelectorAll('.jupyter-matplotlib-canvas-div canvas');"
          "if (c.length < 2) return null; const top = c[c.length - 1];"
          "const r = top.getBoundingClientRect();")


@pytest.fixture(scope="module")
def tool(lab, browser):
    notebook_copy(NB, lab.root, upto="INTERACTIVE = False",
                  replace={"INTERACTIVE = False": "%matplotlib widget\nINTERACTIVE = True"})
    open_notebook(browser, lab, NB)
    run_all(browser, NB, timeout=120)
    wait_for(browser, CANVAS + "return r.width > 100", 30, "the ipympl canvas")
    return browser


def _state(driver):
    return kernel_json(driver, NB, "{'current': session.current, 'title': tool.ax.get_title(), "
                       "'n': sum(len(v) for v in session.clicks.values())}")


def _until(driver, test, what, timeout=20):
    deadline = time.time() + timeout
    while True:
        s = _state(driver)
        if test(s):
            return s
        if time.time() > deadline:
            raise TimeoutError(f"timed out waiting for {what}; the tool says {s}")
        time.sleep(0.1)


class Mouse:
    """Real pointer input at image pixels: image -> canvas (the figure's transform) -> viewport CSS px.

    The browser reports whole CSS pixels; ipympl subtracts the canvas's (fractional) corner, multiplies by the
    device pixel ratio, and matplotlib keeps the whole display pixel (``int``) of the result. ``aim`` picks the
    viewport pixel whose display pixel is the one nearest the target, and says which canvas position the tool sees.
    """

    def __init__(self, driver):
        self.driver = driver

    def _canvas_rect(self):
        d = self.driver
        d.execute_script(CANVAS + "if (r.top < 0 || r.left < 0 || r.bottom > window.innerHeight "
                         "|| r.right > window.innerWidth) top.scrollIntoView({block: 'center', inline: 'center'});")
        reads = []
        for _ in range(100):  # the page settles after a redraw (ipympl, the notebook's scroll): wait until still
            now = d.execute_script(CANVAS + "return [r.left, r.top, r.width];")
            if now is None:
                raise AssertionError("the ipympl canvas is gone from the page")
            reads.append(now)
            if len(reads) >= 6 and all(r == now for r in reads[-6:]):
                break
            time.sleep(0.05)
        left, top = reads[-1][:2]
        # ipympl scales the offset from the canvas's corner by the device pixel ratio (not canvas width / figure
        # width: the canvas is the figure's width cut to whole pixels, 819 CSS px for 8.2 in at 100 dpi)
        css_per_px = 1.0 / d.execute_script("return window.devicePixelRatio || 1;")
        fig_h = kernel_json(d, NB, "tool.fig.bbox.height")
        return left, top, css_per_px, fig_h

    def at_canvas(self, canvas_xy):
        """Viewport pixels (N, 2) for canvas positions, and the canvas positions the tool will see there."""
        left, top, css_per_px, fig_h = self._canvas_rect()
        c = np.asarray(canvas_xy, float).reshape(-1, 2)
        nx, ny = np.round(c[:, 0]), np.round(fig_h - c[:, 1])  # the display pixel wanted (y up)
        vx = np.ceil(left + nx * css_per_px - 1e-9)
        vy = np.floor(top + (fig_h - ny) * css_per_px + 1e-9)
        seen_x = np.floor((vx - left) / css_per_px + 1e-9)
        seen_y = fig_h - np.floor(fig_h - (vy - top) / css_per_px + 1e-9)
        return np.c_[vx, vy].astype(int), np.c_[seen_x, seen_y]

    def aim(self, uv):
        """Viewport pixels (N, 2) nearest image pixels ``uv`` (N, 2), and the canvas positions the tool sees."""
        canvas = kernel_json(self.driver, NB, f"viz.image_to_canvas(tool.ax, {np.asarray(uv).tolist()}).tolist()")
        return self.at_canvas(canvas)

    def hover(self, xy):
        from selenium.webdriver.common.actions.action_builder import ActionBuilder

        ab = ActionBuilder(self.driver)
        ab.pointer_action.move_to_location(int(xy[0]), int(xy[1]))
        ab.perform()

    def click_image(self, uv):
        """Move to the image pixel ``uv``, let the page settle (hover effects), aim again and click."""
        self.hover(self.aim([uv])[0][0])
        xy, seen = self.aim([uv])
        self.click(xy[0])
        return seen[0]

    def click(self, xy, right=False):
        from selenium.webdriver.common.actions.action_builder import ActionBuilder

        ab = ActionBuilder(self.driver)
        ab.pointer_action.move_to_location(int(xy[0]), int(xy[1]))
        ab.pointer_action.context_click() if right else ab.pointer_action.click()
        ab.perform()

    def key(self, k):
        from selenium.webdriver.common.action_chains import ActionChains

        ActionChains(self.driver).send_keys(k).perform()


def _click_frames(mouse, driver, frames, committed, kp_ids, hidden, aimed, hit):
    """Click every keypoint of ``frames``: the committed position rounded to a pixel, right click if hidden."""
    for f in frames:
        for k in kp_ids:
            uv = committed.frames[f].get(k)
            if uv is None or (f, k) in hidden:
                mouse.click(mouse.aim([[320, 240]])[0][0], right=True)
                continue
            target = np.round(uv)
            aimed[f, k], hit[f, k] = target, mouse.click_image(target)


def test_click_undo_skip_save_and_label(tool, lab, screenshots, tmp_path):
    driver, mouse = tool, Mouse(tool)
    out = lab.results / "clicks" / "train_a.json"
    committed = io.read_clicks(DATA_SAMPLES / "clicks" / "train_a.json")
    frames = sorted(committed.frames)
    kp_ids = sorted({k for v in committed.frames.values() for k in v})
    assert _state(driver)["current"] == [frames[0], kp_ids[0]]

    # 's' before any click: a message, no file
    xy, _ = mouse.aim([[320, 240]])
    mouse.click(xy[0], right=True)  # focus the canvas (a right click skips the first keypoint) ...
    mouse.key("u")  # ... and 'u' takes it back
    _until(driver, lambda s: s["n"] == 0 and s["current"] == [frames[0], kp_ids[0]], "the undo")
    mouse.key("s")
    s = _until(driver, lambda s: "nothing to save" in s["title"], "the empty-save message")
    assert not out.exists()

    # a click in the figure's margin, outside the image: ignored, said in the title
    left_edge = kernel_json(driver, NB, "viz.image_to_canvas(tool.ax, [[-0.5, 100]])[0].tolist()")
    mouse.click(mouse.at_canvas([[left_edge[0] - 5, left_edge[1]]])[0][0])
    s = _until(driver, lambda s: "ignored" in s["title"], "the outside-click message")
    assert s["n"] == 0 and "outside the 640x480 image" in s["title"]

    aimed, hit = {}, {}
    hidden = {(frames[0], kp_ids[2])}  # shown as hidden, whatever the committed file says
    # a wrong click, taken back with 'u'
    mouse.click_image([600, 30])
    _until(driver, lambda s: s["current"] == [frames[0], kp_ids[1]], "the wrong click")
    mouse.key("u")
    _until(driver, lambda s: s["current"] == [frames[0], kp_ids[0]], "the undo")
    _click_frames(mouse, driver, frames[:1], committed, kp_ids, hidden, aimed, hit)
    _click_frames(mouse, driver, frames[1:2], committed, kp_ids, hidden, aimed, hit)
    _until(driver, lambda s: s["current"] == [frames[2], kp_ids[0]], "two frames clicked")
    screenshot(driver, screenshots / "03_click_tool.png")

    # the window resized: the canvas moves, the clicks still land
    driver.set_window_size(960, 760)
    time.sleep(0.5)
    _click_frames(mouse, driver, frames[2:], committed, kp_ids, hidden, aimed, hit)
    s = _until(driver, lambda s: s["current"] is None, "all frames clicked")
    mouse.key("s")
    _until(driver, lambda s: "saved" in s["title"], "the save")
    saved = io.read_clicks(out)

    # the pixels aimed at, within 0.5 px (the mouse moves in whole CSS pixels; the tool shows 1.25 per image px)
    assert sorted(saved.frames) == frames
    for (f, k), target in aimed.items():
        assert np.abs(saved.frames[f][k] - target).max() <= 0.5, (f, k, saved.frames[f][k], target)
    got = np.array([saved.frames[f][k] for f, k in aimed])
    # and exactly where the mouse was: the canvas -> image chain is the one the browser and ipympl apply
    seen = np.array(list(hit.values())).tolist()
    expect = np.array(kernel_json(driver, NB, f"viz.canvas_to_image(tool.ax, {seen}).tolist()"))
    assert np.abs(got - expect).max() < 0.01
    for f, k in hidden:
        assert k not in saved.frames[f]
    assert {(f, k) for f in saved.frames for k in saved.frames[f]} == set(aimed)
    err = np.linalg.norm(got - np.array(list(aimed.values())), axis=1)
    print(f"{len(aimed)} clicks: distance to the aimed pixel centre max {err.max():.2f} px, mean {err.mean():.2f} px")

    # saving again over the file is refused; 'S' (shift+s) asks to replace it
    mouse.key("u")
    _until(driver, lambda s: s["current"] is not None, "the undo")
    mouse.key("s")
    _until(driver, lambda s: "exists; press 'S'" in s["title"], "the refusal to overwrite")
    assert io.read_clicks(out).n_clicks() == saved.n_clicks()
    mouse.key("S")
    _until(driver, lambda s: "saved" in s["title"], "the replacing save")
    assert io.read_clicks(out).n_clicks() == saved.n_clicks() - 1

    r = subprocess.run([sys.executable, "-m", "helpers", "label", str(lab.results / "poses" / "train_a"), "--clicks",
                        str(out), "--keypoints", str(DATA_SAMPLES / "models" / "obj_000001_keypoints.json"),
                        "--mesh", str(DATA_SAMPLES / "models" / "obj_000001.ply"), "--out", str(tmp_path / "labels"),
                        "--mc-samples", "5"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "labels" / "scene_gt.json").is_file()
