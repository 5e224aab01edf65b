"""Clutter renders: other meshes standing around the object, recoloured at times, and a camera's exposure and
white balance (helpers.twin.clutter, the distractors and camera_effects of render_training_views)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

from helpers import twin
from helpers.core import io
from helpers.core.geometry import transform_points
from helpers.twin import clutter
from helpers.twin.cli import main_renders
from helpers.twin.training_views import random_setting, render_training_views


def write_mesh(path: Path, extents_mm=(60.0, 40.0, 90.0), rgb=(200, 30, 30), colors: bool = True) -> Path:
    """A box mesh (mm) with one vertex colour, or none, as a PLY."""
    m = trimesh.creation.box(extents=extents_mm)
    if colors:
        m.visual.vertex_colors = np.tile([*rgb, 255], (len(m.vertices), 1)).astype(np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    m.export(path)
    return path


@pytest.fixture()
def models(tmp_path):
    """A BOP-like models folder: the object's own file (obj 8) and three distractors."""
    folder = tmp_path / "models"
    write_mesh(folder / "obj_000008.ply", rgb=(20, 200, 20))
    write_mesh(folder / "obj_000001.ply", (70, 70, 70), (230, 200, 40))
    write_mesh(folder / "obj_000005.ply", (50, 90, 120), (40, 60, 220))
    write_mesh(folder / "obj_000009.ply", (80, 50, 60), (240, 240, 240))
    (folder / "models_info.json").write_text("{}")
    return folder


def test_distractor_files_leave_the_object_out(models):
    files = clutter.distractor_files(models, exclude=8)
    assert [f.name for f in files] == ["obj_000001.ply", "obj_000005.ply", "obj_000009.ply"]
    assert len(clutter.distractor_files([models / "obj_000008.ply", models], exclude=models / "obj_000008.ply")) == 3


def test_distractor_files_bad_input_is_named(tmp_path, models):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        clutter.distractor_files(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="empty"):
        clutter.distractor_files(tmp_path / "empty")
    with pytest.raises(ValueError, match="own"):
        clutter.distractor_files(models / "obj_000008.ply", exclude=8)


def test_distractors_stand_on_the_table_clear_of_the_object_and_board(models):
    files = tuple(str(f) for f in clutter.distractor_files(models, exclude=8))
    plain = twin.make_scene("flat", seed=3, n_frames=10)
    sc = twin.make_scene(replace(twin.SETTINGS["flat"], distractors=files), seed=3, n_frames=10)
    # the primitive strays and the object are those of the plain scene: the clutter has its own random stream
    assert len(sc.strays) == len(plain.strays) + len(files)
    for a, b in zip(plain.strays, sc.strays):
        np.testing.assert_array_equal(a.tris, b.tris)
        np.testing.assert_array_equal(a.centre, b.centre)
    np.testing.assert_array_equal(plain.T_marker_obj, sc.T_marker_obj)
    x0, x1, y0, y1 = sc.paper_rect()
    obj = transform_points(sc.T_marker_obj, sc.obj.mesh.vertices)
    olo, ohi = obj[:, :2].min(0), obj[:, :2].max(0)
    beside = 0
    for s in sc.strays[len(plain.strays):]:
        assert abs(s.tris[..., 2].max()) < 1e-9 and s.tris[..., 2].min() < -0.03  # on the table, rising up (-z)
        for t in np.linspace(0, 1, 7):  # the footprint wherever the slow loop and turn take it
            foot = transform_points(twin.stray_pose(s, t), s.tris.reshape(-1, 3))[:, :2]
            lo, hi = foot.min(0), foot.max(0)
            assert hi[0] < x0 or lo[0] > x1 or hi[1] < y0 or lo[1] > y1, "a distractor stands on the board"
            assert hi[0] < olo[0] or lo[0] > ohi[0] or hi[1] < olo[1] or lo[1] > ohi[1], "a distractor is in the object"
        gap = np.maximum(np.maximum(olo - hi, lo - ohi), 0).max()  # from the object's rectangle, m
        beside += gap < 0.06
        d = np.linalg.norm(s.centre - sc.target[:2])
        assert gap < 0.06 or clutter.RING_M[0] <= d <= clutter.RING_M[1]
    assert beside >= 1


def test_recolouring_turns_hue_or_lays_a_texture(models):
    tris, albedo, has_colors = clutter.load_distractor(str(models / "obj_000001.ply"))
    assert has_colors and albedo.shape == (12, 3) and tris.shape == (12, 3, 3)
    np.testing.assert_allclose(tris.reshape(-1, 3).mean(0), 0, atol=1e-12)  # about its centre, metres
    assert np.ptp(tris[..., 2]) == pytest.approx(0.07)
    seen = set()
    for seed in range(12):
        new = clutter.recoloured_albedo(albedo, tris, np.random.default_rng(seed))
        assert new.shape == albedo.shape and new.dtype == np.float32 and new.min() >= 0 and new.max() <= 1
        assert not np.allclose(new, albedo, atol=0.02)
        # a turn about the grey axis keeps r + g + b where nothing clips
        seen.add("hue" if np.allclose(new.sum(1), albedo.sum(1), atol=0.05) else "texture")
    assert seen == {"hue", "texture"}


def test_a_distractor_without_colors_is_grey_and_said(tmp_path, capsys):
    grey = write_mesh(tmp_path / "grey.ply", colors=False)
    sc = twin.make_scene(replace(twin.SETTINGS["flat"], distractors=(str(grey),), recolour=0.0), seed=1, n_frames=4)
    assert "grey.ply has no colors" in capsys.readouterr().out
    np.testing.assert_allclose(sc.strays[-1].albedo, 0.45)


def test_exposure_and_white_balance_scale_the_radiance():
    st = replace(twin.SETTINGS["flat"], noise=0.0, optics_blur=0.0)
    sc = twin.make_scene(st, seed=2, n_frames=10)
    T = twin.camera_trajectory(sc, [0])[0]
    base = twin.render_frame(sc, T, 0).rgb.astype(float)
    dark = twin.render_frame(replace(sc, setting=replace(st, exposure=0.5)), T, 0).rgb.astype(float)
    # gamma 2.2: half the radiance is 0.5 ** (1 / 2.2) = 0.73 of the level, where nothing clipped
    ok = (base > 40) & (base < 250)
    assert np.median(dark[ok] / base[ok]) == pytest.approx(0.5 ** (1 / 2.2), abs=0.02)
    warm = twin.render_frame(replace(sc, setting=replace(st, white_balance=(1.2, 1.0, 0.8))), T, 0).rgb.astype(float)
    ok = ok.all(axis=2) & (base.max(axis=2) < 200)
    assert np.median(warm[..., 0][ok] / base[..., 0][ok]) == pytest.approx(1.2 ** (1 / 2.2), abs=0.02)
    np.testing.assert_allclose(warm[..., 1][ok], base[..., 1][ok], atol=1)
    assert np.median(warm[..., 2][ok] / base[..., 2][ok]) == pytest.approx(0.8 ** (1 / 2.2), abs=0.02)


def test_random_setting_draws_clutter_and_camera_only_when_asked(models):
    files = [str(f) for f in clutter.distractor_files(models, exclude=8)]
    plain = random_setting(np.random.default_rng(5), "r")
    assert plain.distractors == () and plain.exposure == 1.0 and plain.white_balance == (1.0, 1.0, 1.0)
    rich = random_setting(np.random.default_rng(5), "r", files, camera_effects=True)
    # the draws of a plain setting come first and are kept
    assert replace(rich, distractors=(), recolour=0.0, exposure=1.0, white_balance=(1.0, 1.0, 1.0),
                   noise=plain.noise, optics_blur=plain.optics_blur, motion_blur=plain.motion_blur) == plain
    assert len(rich.distractors) == 3 and set(rich.distractors) <= set(files) and rich.recolour == 0.5
    assert 0.7 <= rich.exposure <= 1.4 and all(0.85 <= g <= 1.15 for g in rich.white_balance)
    assert 0.8 <= rich.noise <= 2.5 and 0.4 <= rich.optics_blur <= 1.4 and 0 <= rich.motion_blur <= 0.8 / (360 / 50)


def test_clutter_renders_label_only_what_shows_the_object(tmp_path, models):
    obj = twin.load_object(models / "obj_000008.ply")
    scenes = render_training_views(tmp_path / "renders", obj, n_videos=2, n_frames=6, seed=4, distractors=models,
                                   camera_effects=True)
    for s in scenes:
        tg = json.loads((s / "twin_gt.json").read_text())
        assert set(tg["distractors"]) <= {"obj_000001.ply", "obj_000005.ply", "obj_000009.ply"}
        assert 0.7 <= tg["camera_gains"]["exposure"] <= 1.4
        kp = io.read_scene_kpts(s / "scene_kpts.json")
        for fid, rows in kp.items():
            vis = rows[0]["keypoints"]
            mask = io.read_image(s / "mask_visib" / f"{fid:06d}_000000.png")[..., 0] > 0
            for u, v, seen in vis:
                if seen:  # a keypoint labelled visible shows the object at its pixel, not a distractor
                    assert mask[int(round(v)), int(round(u))]


def test_renders_cli_names_a_missing_distractor_source_and_writes_nothing(tmp_path, models):
    out = tmp_path / "out"
    with pytest.raises(FileNotFoundError, match="nowhere"):
        main_renders(["--mesh", str(models / "obj_000008.ply"), "--out", str(out), "--videos", "1", "--frames", "2",
                      "--distractors", str(tmp_path / "nowhere")])
    assert not out.exists()
