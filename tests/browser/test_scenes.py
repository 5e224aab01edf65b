"""The notebooks' meshcat scenes in the browser: notebook 03's rays and cameras, notebook 06's pose, and the
standalone HTML export (``viz.save_html``) opened from disk.

Each notebook runs in JupyterLab up to the cell that builds its scene; the scene's viewer (the meshcat server the
kernel started, ``vis.url()``) opens in a second tab. A scene draws when the pixels where its object projects
(the object's bounding box through the viewer's camera) change when that object is hidden: there the screenshot
is the object, not the background.
"""

from __future__ import annotations

import numpy as np
import pytest
from lab_driver import kernel, kernel_json, notebook_copy, open_notebook, run_all, screenshot, wait_for

SIZE = (1000, 700)  # the scene tab's window, CSS px

# The viewer is ``window.viewer`` (meshcat's index.html and its static export); ``arguments[0]`` is a path of the
# scene tree below /meshcat, e.g. ["model"]. Its object's bounding box, projected, in CSS px of the page.
_NODE = ("const v = window.viewer; if (!v || !v.scene_tree || !v.camera) return null;"
         "let n = v.scene_tree.children['meshcat'];"
         "for (const p of arguments[0]) { n = n && n.children[p]; } if (!n) return null;")
_BOX = _NODE + (
    "const T = MeshCat.THREE; const box = new T.Box3().setFromObject(n.object); if (box.isEmpty()) return null;"
    "const r = v.renderer.domElement.getBoundingClientRect(); let x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;"
    "for (const i of [0, 1, 2, 3, 4, 5, 6, 7]) {"
    "  const c = new T.Vector3(i & 1 ? box.max.x : box.min.x, i & 2 ? box.max.y : box.min.y,"
    "                          i & 4 ? box.max.z : box.min.z).project(v.camera);"
    "  const x = r.left + (c.x + 1) / 2 * r.width, y = r.top + (1 - c.y) / 2 * r.height;"
    "  x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y); }"
    "return [Math.max(x0, r.left), Math.max(y0, r.top), Math.min(x1, r.right), Math.min(y1, r.bottom)];")
# Point the camera at the whole scene (the objects below /meshcat), from the viewer's default direction.
_FRAME = _NODE + (
    "const T = MeshCat.THREE; const box = new T.Box3().setFromObject(n.object);"
    "const cam = v.camera, parent = cam.parent; const c = parent.worldToLocal(box.getCenter(new T.Vector3()));"
    "const radius = box.getSize(new T.Vector3()).length() / 2;"
    "const dir = cam.position.clone().sub(v.controls.target).normalize();"
    "const dist = radius / Math.sin(cam.fov * Math.PI / 360) * arguments[1];"
    "cam.position.copy(c.clone().add(dir.multiplyScalar(dist))); v.controls.target.copy(c); v.controls.update();"
    "cam.updateMatrixWorld(); v.render(); return true;")


def _render(driver):
    """Render the viewer now and wait two animation frames, so a screenshot shows the current scene."""
    driver.execute_async_script("const done = arguments[arguments.length - 1]; window.viewer.render();"
                                "requestAnimationFrame(() => requestAnimationFrame(() => done(true)));")


def _check_draws(driver, objects: dict[str, float], shot, frame: float = 1.1):
    """The scene in the current tab: every object loaded and drawn; saves a screenshot to ``shot``.

    ``objects`` maps a path below /meshcat ("model", "rays") to the least fraction of its projected box that it
    covers (a surface most of it; lines and wire frames a few per cent).
    """
    objects = {tuple(k.split("/")): v for k, v in objects.items()}
    wait_for(driver, "return window.viewer && window.MeshCat && window.viewer.renderer", 60, "the meshcat viewer")
    for path in objects:
        path = list(path)
        wait_for(driver, _BOX, 60, f"meshcat object /meshcat/{'/'.join(path)}", path)
    driver.execute_script(_FRAME, [], frame)
    _render(driver)
    with_objects = screenshot(driver, shot)
    for path, least in objects.items():
        path = list(path)
        x0, y0, x1, y1 = np.round(driver.execute_script(_BOX, path)).astype(int)
        assert x1 - x0 >= 10 and y1 - y0 >= 10, f"/meshcat/{'/'.join(path)} projects to {x0, y0, x1, y1}: off screen"
        driver.execute_script(_NODE + "n.object.visible = false;", path)
        _render(driver)
        background = screenshot(driver, shot.with_suffix(".background"))  # not a *.png: never a figure
        driver.execute_script(_NODE + "n.object.visible = true;", path)
        _render(driver)
        a = with_objects[y0:y1, x0:x1].astype(int)
        b = background[y0:y1, x0:x1].astype(int)
        drawn = np.abs(a - b).max(axis=2) > 24
        assert drawn.mean() > least, (f"/meshcat/{'/'.join(path)}: only {100 * drawn.mean():.1f} % of its region "
                                     f"{x0, y0, x1, y1} differs from the background")


def _open_scene(driver, url: str):
    """Open ``url`` in a new tab of SIZE; returns the handle of the tab to come back to."""
    back = driver.current_window_handle
    driver.switch_to.new_window("tab")
    driver.set_window_size(*SIZE)
    driver.get(url)
    return back


def _scene_in_lab(lab, browser, src: str, as_name: str, upto: str, timeout: float) -> str:
    notebook_copy(src, lab.root, upto=upto, as_name=as_name)
    open_notebook(browser, lab, as_name)
    run_all(browser, as_name, timeout=timeout)
    return kernel_json(browser, as_name, "vis.url()")


@pytest.fixture(scope="module")
def scene03(lab, browser):
    name = "03_scene.ipynb"
    return name, _scene_in_lab(lab, browser, "03_triangulate_and_label.ipynb", name, "meshcat scene at", 180)


def test_rays_and_cameras_scene_draws(scene03, browser, screenshots):
    name, url = scene03
    back = _open_scene(browser, url)
    try:
        _check_draws(browser, {"model": 0.05, "rays": 0.005, "cams": 0.005}, screenshots / "03_rays_and_cameras.png")
    finally:
        browser.close()
        browser.switch_to.window(back)


def test_standalone_html_export_draws(scene03, browser, lab, screenshots):
    name, _ = scene03
    out = lab.results / "scene03.html"
    kernel(browser, name, f"viz.save_html(vis, {str(out)!r})")
    assert out.stat().st_size > 10_000
    back = _open_scene(browser, out.as_uri())
    try:
        # offline: the page has no server; the scene is inside the file
        _check_draws(browser, {"model": 0.05, "rays": 0.005}, screenshots / "03_rays_and_cameras_html.png")
    finally:
        browser.close()
        browser.switch_to.window(back)


def test_pose_scene_draws(lab, browser, screenshots):
    name = "06_scene.ipynb"
    url = _scene_in_lab(lab, browser, "06_pnp_vs_horn.ipynb", name, 'print("meshcat:", vis.url())', 240)
    objects = {"gt": 0.05, "camera": 0.005} | ({"estimate": 0.05} if kernel_json(browser, name, "bool(res.ok)") else {})
    back = _open_scene(browser, url)
    try:
        _check_draws(browser, objects, screenshots / "06_pose_scene.png")
    finally:
        browser.close()
        browser.switch_to.window(back)
