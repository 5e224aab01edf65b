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
