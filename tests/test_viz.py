"""Tests of helpers.viz: overlays draw what they are given; a saved meshcat scene renders in a real browser."""

import shutil
import subprocess

import matplotlib
import numpy as np
import pytest
import trimesh

from helpers import viz
from helpers.core import geometry as g
from helpers.core import io

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run", "--enable-unsafe-swiftshader",
                  "--use-gl=angle", "--use-angle=swiftshader", "--window-size=640,480", "--virtual-time-budget=8000"]


def test_draw_keypoints_marks_hidden_ones_hollow():
    fig, ax = plt.subplots()
    viz.draw_keypoints(ax, [[10, 20], [30, 40], [50, 60]], visible=[1, 0, 1], names=["a", "b", "c"])
    filled, hollow = ax.collections
    assert filled.get_offsets().shape == (2, 2) and hollow.get_offsets().shape == (1, 2)
    assert np.allclose(hollow.get_offsets(), [[30, 40]])
    plt.close(fig)


def test_draw_axes_and_bbox():
    fig, ax = plt.subplots()
    viz.draw_bbox(ax, [5, 6, 7, 8])
    viz.draw_axes(ax, g.make_T(np.eye(3), [0, 0, 1.0]), K, length=0.1)
    assert len(ax.patches) == 1 and len(ax.lines) == 3
    # the x axis of an object 1 m in front, 0.1 m long, spans 60 px to the right
    assert np.allclose(ax.lines[0].get_xdata(), [320, 380])
    plt.close(fig)


def test_image_grid_rejects_empty():
    with pytest.raises(ValueError, match="images must not be empty"):
        viz.image_grid([])


def _scene_with_content(vis):
    viz.add_mesh(vis, "box", trimesh.creation.box((0.6, 0.6, 0.6)), color=(0.9, 0.1, 0.1))
    viz.add_frustum(vis, "cam", g.look_at([0.8, 0.8, 0.6], [0, 0, 0]), K, depth=0.3)
    viz.add_points(vis, "pts", np.random.default_rng(0).uniform(-0.3, 0.3, (50, 3)), size=0.05)
    viz.add_rays(vis, "rays", np.zeros((3, 3)), np.eye(3), length=0.5)
    viz.add_trajectory(vis, "traj", [g.look_at([1, 0, 0.5], [0, 0, 0]), g.look_at([0, 1, 0.5], [0, 0, 0])], K)


def test_save_html_is_standalone(tmp_path):
    vis = viz.new_scene()
    _scene_with_content(vis)
    p = viz.save_html(vis, tmp_path / "scene.html")
    html = p.read_text()
    assert "<html" in html.lower() and "http://" not in html.split("<script")[0]
    assert len(html) > 100_000  # the viewer's JavaScript is embedded, not fetched
    with pytest.raises(FileExistsError):
        viz.save_html(vis, p)


def _screenshot(html_path, png_path, profile):
    subprocess.run([CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--screenshot={png_path}",
                    html_path.as_uri()], check=True, timeout=120, capture_output=True)
    return io.read_image(png_path)


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium absent (apt-get install chromium; .ci/run does)")
def test_scene_renders_in_headless_chromium(tmp_path):
    vis = viz.new_scene()
    viz.save_html(vis, tmp_path / "empty.html")
    _scene_with_content(vis)
    viz.save_html(vis, tmp_path / "scene.html")
    empty = _screenshot(tmp_path / "empty.html", tmp_path / "empty.png", tmp_path / "p1").astype(int)
    drawn = _screenshot(tmp_path / "scene.html", tmp_path / "scene.png", tmp_path / "p2").astype(int)
    assert empty.shape == drawn.shape
    changed = np.abs(drawn - empty).max(axis=2) > 40
    # the red box alone covers thousands of pixels; an undrawn scene changes none
    assert changed.sum() > 2000, f"only {changed.sum()} pixels differ from the empty viewer"
    red = (drawn[..., 0] > 120) & (drawn[..., 1] < 80) & (drawn[..., 2] < 80)
    assert red.sum() > 500, "the red box is not visible"


# --------------------------------------------------------------------------- the click tool


def _session():
    """A ClickSession on two frames of a 64x48 image (the tests drive the tool the way ipympl does)."""
    from helpers.labeling import ClickSession

    return ClickSession([3, 7], [0, 2, 5], obj_id=1, image_size=(64, 48))


def _image(fid):
    return np.full((48, 64, 3), 40 * fid % 255, np.uint8)


class _Event:
    def __init__(self, tool, uv=None, canvas=None, button=1, key=None):
        x, y = viz.image_to_canvas(tool.ax, [uv])[0] if canvas is None else canvas
        self.x, self.y = x, tool.fig.bbox.height - y  # matplotlib's display coordinates (y up)
        self.button, self.key = button, key


@pytest.mark.parametrize("zoom", [None, (10.5, 30.5, 25.5, 5.5)])
@pytest.mark.parametrize("extent", [None, (0, 64, 48, 0)])
def test_canvas_to_image_inverts_image_to_canvas(zoom, extent):
    fig = plt.figure(figsize=(5, 4), dpi=80)
    ax = fig.add_axes([0.13, 0.07, 0.8, 0.8])
    ax.imshow(_image(1), extent=extent)
    if zoom is not None:
        ax.set_xlim(*zoom[:2])
        ax.set_ylim(*zoom[2:])
    uv = np.array([[0.0, 0.0], [12.25, 17.5], [63.0, 47.0], [-0.5, -0.5]])
    assert np.allclose(viz.canvas_to_image(ax, viz.image_to_canvas(ax, uv)), uv)
    plt.close(fig)


def test_canvas_to_image_half_pixel_and_margins():
    # 64 px shown on 128 figure px from x = 32, y = 16 (top): pixel (0, 0) covers canvas [32, 34] x [16, 18]
    fig = plt.figure(figsize=(2.0, 1.28), dpi=100)  # 200 x 128 figure px
    ax = fig.add_axes([32 / 200, 16 / 128, 128 / 200, 96 / 128])  # bottom margin 16 px, top margin 16 px
    ax.imshow(_image(1))
    assert np.allclose(viz.canvas_to_image(ax, [[32, 16], [33, 17], [160, 112]]), [[-0.5, -0.5], [0, 0], [63.5, 47.5]])
    assert np.allclose(viz.image_to_canvas(ax, [[10, 20]]), [[32 + 21, 16 + 41]])
    plt.close(fig)
    with pytest.raises(ValueError, match="the axes show no image"):
        viz.canvas_to_image(plt.figure().gca(), [[0, 0]])
    plt.close("all")


def test_click_tool_click_skip_undo_save(tmp_path):
    out = tmp_path / "clicks.json"
    tool = viz.ClickTool(_session(), _image, out, names=["tip", "b", "c", "d", "e", "end"])
    # every image pixel spans at least one screen pixel
    assert np.ptp(viz.image_to_canvas(tool.ax, [[0, 0], [1, 0]])[:, 0]) >= 1.0
    assert "frame 3: click keypoint 0 (tip)" in tool.ax.get_title()
    tool.on_key(_Event(tool, (0, 0), key="s"))
    assert "not saved: nothing to save" in tool.ax.get_title() and not out.exists()
    tool.on_click(_Event(tool, (10, 20)))
    tool.on_click(_Event(tool, (0, 0), button=3))  # keypoint 2 hidden
    tool.on_click(_Event(tool, (30, 5)))
    tool.on_click(_Event(tool, (1, 1)))  # frame 7 keypoint 0, taken back
    tool.on_key(_Event(tool, (0, 0), key="u"))
    assert tool.session.current == (7, 0)
    tool.on_click(_Event(tool, canvas=(2, 2)))  # in the figure's margin, outside the image
    assert "ignored: frame 7 keypoint 0: click" in tool.ax.get_title() and tool.session.current == (7, 0)
    tool.on_key(_Event(tool, (0, 0), key="s"))
    c = io.read_clicks(out)
    assert sorted(c.frames) == [3] and sorted(c.frames[3]) == [0, 5]
    assert np.allclose(c.frames[3][0], [10, 20]) and np.allclose(c.frames[3][5], [30, 5])
    tool.on_click(_Event(tool, (40, 41)))
    tool.on_key(_Event(tool, (0, 0), key="s"))  # a second save is refused ...
    assert "exists; press 'S'" in tool.ax.get_title() and 7 not in io.read_clicks(out).frames
    tool.on_key(_Event(tool, (0, 0), key="S"))  # ... unless asked
    assert np.allclose(io.read_clicks(out).frames[7][0], [40, 41]) and "saved 3 clicks" in tool.ax.get_title()
    plt.close(tool.fig)


def test_click_tool_ignores_clicks_when_done(tmp_path):
    tool = viz.ClickTool(_session(), _image, tmp_path / "c.json")
    for _ in range(6):
        tool.on_click(_Event(tool, (5, 5), button=3))
    assert tool.session.done and "press 's' to save" in tool.ax.get_title()
    tool.on_click(_Event(tool, (5, 5)))
    assert "every keypoint is done" in tool.ax.get_title()
    plt.close(tool.fig)
