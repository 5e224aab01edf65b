"""Tests of the synthetic twin: exact ground truth, formats, determinism, bad input."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from helpers import twin
from helpers.core import config, io
from helpers.core.geometry import R_z, T_from_rvec_tvec, invert_T, make_T, rotation_error_deg, transform_points
from helpers.twin.objects import texture_names

SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)


def detect(rgb: np.ndarray, pattern=(9, 6)):
    """OpenCV's corners (N, 2) of the board in an RGB image, refined to subpixel, or None."""
    g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    ok, c = cv2.findChessboardCorners(g, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    c = cv2.cornerSubPix(g, c.reshape(-1, 1, 2).astype(np.float32), (5, 5), (-1, -1), SUBPIX)
    return c.reshape(-1, 2)


def pnp_error(sc, corners, T_gt) -> tuple[float, float]:
    """(translation error mm, rotation error deg) of solvePnP on detected corners against T_cam_marker."""
    ok, r, t = cv2.solvePnP(sc.marker.object_points(), corners, sc.camera.K, sc.camera.dist,
                            flags=cv2.SOLVEPNP_ITERATIVE)
    assert ok
    T = T_from_rvec_tvec(r, t)
    return float(np.linalg.norm(T[:3, 3] - T_gt[:3, 3]) * 1000), rotation_error_deg(T[:3, :3], T_gt[:3, :3])


@pytest.fixture(scope="module")
def flat_scene():
    return twin.make_scene("flat", seed=101, n_frames=100)


@pytest.fixture(scope="module")
def rendered(flat_scene):
    ids = [0, 12, 30, 47, 66, 88]
    return [(i, T, twin.render_frame(flat_scene, T, i)) for i, T in zip(ids, twin.camera_trajectory(flat_scene, ids))]


# --------------------------------------------------------------------------- the object


def test_tool_mesh_size_faces_colors():
    m = twin.make_tool_mesh()
    assert 2000 <= len(m.faces) <= 8000
    length = m.bounds[1] - m.bounds[0]
    assert 0.20 <= length.max() <= 0.30
    alb = twin.face_albedo(m)
    assert alb.shape == (len(m.faces), 3)
    assert len(np.unique(np.round(alb, 3), axis=0)) >= 4  # several colored parts


def test_keypoints_on_surface_spread_and_deterministic():
    m = twin.make_tool_mesh()
    p1, n1 = twin.surface_keypoints(m, 20, seed=0)
    p2, _ = twin.surface_keypoints(m, 20, seed=0)
    np.testing.assert_array_equal(p1, p2)
    assert p1.shape == (20, 3)
    np.testing.assert_allclose(np.linalg.norm(n1, axis=1), 1.0, atol=1e-9)
    # on the surface: the distance to the nearest triangle is ~0
    for p in p1:
        q = trimesh.triangles.closest_point(m.triangles, np.tile(p, (len(m.triangles), 1)))
        assert np.sqrt(((q - p) ** 2).sum(1)).min() < 1e-7
    # farthest-point spread: no two keypoints closer than a fifth of the size
    d = np.linalg.norm(p1[:, None] - p1[None], axis=2) + np.eye(20)
    assert d.min() > 0.2 * (m.bounds[1] - m.bounds[0]).max() / 5


def test_committed_models_are_consistent():
    models = config.DATA_SAMPLES / "models"
    if not (models / "obj_000001.ply").is_file():
        pytest.skip(f"{models} absent (run `make samples`)")
    mesh = io.read_mesh(models / "obj_000001.ply")
    kp = io.read_keypoints(models / "obj_000001_keypoints.json")
    pp = io.read_keypoints(models / "obj_000001.pp")
    assert kp.names == [f"kp{i:02d}" for i in range(20)]
    np.testing.assert_allclose(kp.points, pp.points, atol=1e-8)
    info = io.read_models_info(models / "models_info.json")[1]
    ext = mesh.vertices.max(0) - mesh.vertices.min(0)
    np.testing.assert_allclose([info["size_x"], info["size_y"], info["size_z"]], ext, atol=1e-6)
    assert 0.2 < info["diameter"] < 0.32
    assert mesh.visual.kind == "vertex"


# --------------------------------------------------------------------------- exact ground truth


def test_board_found_and_pnp_reproduces_ground_truth(flat_scene, rendered):
    worst_t = worst_r = 0.0
    n = 0
    for i, T, fr in rendered:
        if not twin.board_visible(flat_scene, T, fr.info["casters"]):
            continue
        c = detect(fr.rgb)
        assert c is not None, f"frame {i}: board visible but not found"
        et, er = pnp_error(flat_scene, c, T)
        worst_t, worst_r = max(worst_t, et), max(worst_r, er)
        n += 1
    assert n >= 4
    assert worst_t < 1.0, f"solvePnP off by {worst_t:.3f} mm"
    assert worst_r < 0.1, f"solvePnP off by {worst_r:.4f} deg"


@pytest.mark.parametrize("scene", list(twin.SAMPLE_SCENES))
def test_exact_board_pose_in_every_sample_setting(scene):
    """Every quarter of each sample video: the board is found where flagged visible and PnP reproduces GT."""
    setting, seed = twin.SAMPLE_SCENES[scene]
    sc = twin.make_scene(setting, seed, 100)
    ids = [0, 25, 50, 75]
    n = 0
    for i, T in zip(ids, twin.camera_trajectory(sc, ids)):
        fr = twin.render_frame(sc, T, i)
        if not twin.board_visible(sc, T, fr.info["casters"]):
            continue
        c = detect(fr.rgb)
        assert c is not None, f"{scene} frame {i}: board visible but not found"
        et, er = pnp_error(sc, c, T)
        assert et < 1.0 and er < 0.1, f"{scene} frame {i}: solvePnP off by {et:.3f} mm, {er:.4f} deg"
        n += 1
    assert n >= 3


def _board_pose(roll_deg: float, dist: float = 0.5, tilt_deg: float = 20.0) -> np.ndarray:
    """T_cam_marker with the board facing the camera, turned ``roll_deg`` in the image, tilted a little."""
    sc = twin.DEFAULT_MARKER
    centre = np.array([(sc.inner_corners[0] - 1) * sc.square / 2, (sc.inner_corners[1] - 1) * sc.square / 2, 0])
    R = cv2.Rodrigues(np.array([np.radians(tilt_deg), 0, 0]))[0] @ R_z(np.radians(roll_deg))
    return make_T(R, np.array([0.0, 0.0, dist]) - R @ centre)


@pytest.mark.parametrize("roll", [0, 90, 180, 270, 135])
def test_corner_order_fixed_by_square_colors(roll):
    """OpenCV starts from corner (0, 0) in every orientation of the board; the other coloring flips it."""
    sc = twin.make_scene("calibration", seed=3, n_frames=10, with_object=False)
    T = _board_pose(roll)
    c = detect(twin.render_frame(sc, T, 0).rgb)
    assert c is not None
    et, er = pnp_error(sc, c, T)
    assert et < 1.0 and er < 0.1
    # the other coloring: the board is found but OpenCV reports the corners from the opposite end
    sc2 = replace(sc, first_square_black=False)
    c2 = detect(twin.render_frame(sc2, T, 0).rgb)
    assert c2 is not None
    uv0, _ = twin.lens_projection(transform_points(T, sc.marker.object_points()[:1]), sc.camera)
    assert np.linalg.norm(c[0] - uv0[0]) < 1.0
    assert np.linalg.norm(c2[0] - uv0[0]) > 50.0


def test_lens_distortion_is_in_the_images():
    """Near the image corner, detected corners fit the projection with the true dist to a fraction of a pixel,
    and the pinhole projection without it by pixels: the images are as captured."""
    sc = twin.make_scene("calibration", seed=7, n_frames=3, with_object=False)
    T = twin.calibration_poses(1, seed=7)[0]  # the board near the top-left corner
    c = detect(twin.render_frame(sc, T, 0).rgb)
    P = transform_points(T, sc.marker.object_points())
    with_d, _ = twin.lens_projection(P, sc.camera)
    K = sc.camera.K
    no_d = P[:, :2] / P[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    rms = lambda a: float(np.sqrt(((a - c) ** 2).sum(1).mean()))  # noqa: E731
    assert rms(with_d) < 0.15
    assert rms(no_d) > 3.0


def test_visible_keypoints_on_mask_and_depth(flat_scene, rendered):
    """Every visible keypoint projects onto the visible mask, and the stored depth there is its depth.

    The stored depth (uint16 mm) is that of the nearest pixel centre; it is carried to the keypoint's subpixel
    position along the keypoint's tangent plane (keypoints sit on flat patches), so the comparison is exact up
    to the millimetre rounding of the file format.
    """
    n_vis = 0
    worst = 0.0
    d_pix = twin.pixel_directions(flat_scene.camera)
    for i, _T, fr in rendered:
        lab = twin.frame_labels(flat_scene, fr)
        depth_mm = np.round(fr.depth * 1000.0)  # what the PNG holds
        P = transform_points(fr.T_cam_obj, flat_scene.obj.keypoints)
        n_c = flat_scene.obj.keypoint_normals @ fr.T_cam_obj[:3, :3].T
        for k, (u, v, vis) in enumerate(lab["keypoints"]):
            if not vis:
                continue
            n_vis += 1
            r, c = int(round(v)), int(round(u))
            assert fr.mask_visib[r, c], f"frame {i} keypoint {k} at ({u:.1f}, {v:.1f}) is off the visible mask"
            ray = d_pix[r * 640 + c].astype(np.float64)
            z_pix_plane = (n_c[k] @ P[k]) / (n_c[k] @ ray) * ray[2]  # the tangent plane's depth at that pixel
            z_est = depth_mm[r, c] / 1000.0 - z_pix_plane + P[k, 2]
            worst = max(worst, abs(z_est - P[k, 2]))
    assert n_vis >= 20
    assert worst < 1e-3, f"depth at a visible keypoint off by {worst * 1000:.2f} mm"


def test_masks_and_gt_info(flat_scene, rendered):
    for _i, T, fr in rendered:
        lab = twin.frame_labels(flat_scene, fr)
        info = lab["gt_info"]
        assert info["px_count_visib"] == fr.mask_visib.sum() <= info["px_count_all"] == fr.mask.sum()
        assert not (fr.mask_visib & ~fr.mask).any()
        assert (fr.depth[fr.mask_visib] > 0).all()
        x, y, w, h = info["bbox_visib"]
        ys, xs = np.nonzero(fr.mask_visib)
        assert (x, y, x + w - 1, y + h - 1) == (xs.min(), ys.min(), xs.max(), ys.max())
        bx, by, bw, bh = info["bbox_obj"]
        assert bx <= x + 1 and by <= y + 1 and bx + bw >= x + w - 1 and by + bh >= y + h - 1
        np.testing.assert_allclose(fr.T_cam_obj, T @ flat_scene.T_marker_obj)


def test_depth_of_the_table_is_exact(flat_scene, rendered):
    """A table pixel's depth equals the analytic ray-plane depth (the board lies on z = 0)."""
    i, T, fr = rendered[1]
    d = twin.pixel_directions(flat_scene.camera).astype(np.float64)
    Tmc = invert_T(T)
    dm = d @ Tmc[:3, :3].T
    t = -Tmc[2, 3] / dm[:, 2]
    z = (t * d[:, 2]).reshape(480, 640)
    no_mesh = ~np.isfinite(fr.info["casters"].first_hit(Tmc[:3, 3], dm.astype(np.float32)))
    sel = no_mesh.reshape(480, 640) & (fr.depth > 0)  # rays that meet only the table
    assert sel.mean() > 0.5
    assert np.abs(fr.depth[sel] - z[sel]).max() < 1e-5


# --------------------------------------------------------------------------- scene content


def test_frames_depend_only_on_seed_and_id(flat_scene):
    """Quick-mode frames equal the full video's: a frame rendered alone equals the same frame in a run."""
    T = twin.camera_trajectory(flat_scene, [36])[0]
    a = twin.render_frame(flat_scene, T, 36).rgb
    sc2 = twin.make_scene("flat", seed=101, n_frames=100)
    T2 = twin.camera_trajectory(sc2, [30, 36])[1]
    twin.render_frame(sc2, twin.camera_trajectory(sc2, [30])[0], 30)
    np.testing.assert_array_equal(T, T2)
    np.testing.assert_array_equal(a, twin.render_frame(sc2, T2, 36).rgb)
    other = twin.make_scene("flat", seed=5, n_frames=100)
    assert not np.allclose(twin.camera_trajectory(other, [36])[0], T)


def test_strays_move_between_frames(flat_scene):
    assert len(flat_scene.strays) >= 2
    s = flat_scene.strays[0]
    p0, p1 = twin.stray_pose(s, 0.0), twin.stray_pose(s, 0.3)
    assert np.linalg.norm(p0[:3, 3] - p1[:3, 3]) > 0.005
    x0, x1, y0, y1 = flat_scene.paper_rect()
    for s in flat_scene.strays:
        for t in np.linspace(0, 1, 21):
            c = twin.stray_pose(s, t)[:3, 3]
            assert not (x0 < c[0] < x1 and y0 < c[1] < y1), "a stray walked onto the board"


def test_cast_shadows_darken_the_table():
    st = replace(twin.SETTINGS["calibration"], name="shadow", noise=0.0, n_strays=0, table="felt",
                 light=twin.Light(0.0, 45.0, 1.0, (1, 1, 1), 0.2))
    sc = twin.make_scene(st, seed=0, n_frames=10)
    T = twin.camera_trajectory(sc, [0])[0]
    fr = twin.render_frame(sc, T, 0)
    casters = fr.info["casters"]
    # table pixels far from the sheet, shadowed or lit by the object
    d = twin.pixel_directions(sc.camera).astype(np.float64)
    Tmc = invert_T(T)
    dm = d @ Tmc[:3, :3].T
    t = -Tmc[2, 3] / dm[:, 2]
    P = Tmc[:3, 3] + t[:, None] * dm
    x0, x1, y0, y1 = sc.paper_rect()
    tab = ((~fr.mask) & (fr.depth > 0)).ravel() & ~((P[:, 0] > x0 - 0.01) & (P[:, 0] < x1 + 0.01)
                                                     & (P[:, 1] > y0 - 0.01) & (P[:, 1] < y1 + 0.01))
    idx = np.flatnonzero(tab)
    Pq = P[idx].copy()
    Pq[:, 2] = -2e-5
    L = sc.light.direction()
    shadowed = casters.occluded(Pq, np.broadcast_to(L, Pq.shape))
    assert shadowed.sum() > 200
    grey = fr.rgb.reshape(-1, 3).mean(1)[idx]
    assert grey[shadowed].mean() < 0.8 * grey[~shadowed].mean()


def test_settings_differ_in_pose_light_and_table():
    scenes = {n: twin.make_scene(n, seed=1, n_frames=10) for n in ("flat", "standing", "side", "bg1", "bg2")}
    dirs = [s.light.direction() for s in scenes.values()]
    assert min(np.linalg.norm(a - b) for i, a in enumerate(dirs) for b in dirs[i + 1:]) > 0.05
    zs = {n: s.T_marker_obj[:3, 2] for n, s in scenes.items()}  # the tool's axis in the marker frame
    assert abs(zs["standing"][2]) > 0.99 and abs(zs["flat"][2]) < 0.01 and abs(zs["side"][2]) < 0.01
    train = {twin.SETTINGS[n].table for n in ("flat", "standing", "side")} | {
        twin.SETTINGS[n].surround for n in ("flat", "standing", "side")}
    for n in ("bg1", "bg2"):
        assert twin.SETTINGS[n].table not in train and twin.SETTINGS[n].surround not in train
    # the object rests on the table beside the sheet, never on it
    for s in scenes.values():
        v = transform_points(s.T_marker_obj, s.obj.mesh.vertices)
        assert abs(v[:, 2].max()) < 1e-9
        x0, x1, y0, y1 = s.paper_rect()
        assert v[:, 1].max() < y0


def test_test_videos_are_held_out():
    """The test videos: one per capture setting, the setting's pose, light and orbit, seeds used by no other video,
    and table/surround textures that are procedural, used by no other setting, and none of the photos the other
    videos or the compositing stage use."""
    from helpers.compositing import SKIMAGE_PHOTOS

    test = {n: v for n, v in twin.SAMPLE_SCENES.items() if n.startswith("test_")}
    others = {n: v for n, v in twin.SAMPLE_SCENES.items() if not n.startswith("test_")}
    assert sorted(test) == ["test_bg1", "test_bg2", "test_flat", "test_side", "test_standing"]
    seeds = [seed for _, seed in twin.SAMPLE_SCENES.values()] + [twin.CALIBRATION_SEED]
    assert len(set(seeds)) == len(seeds) and all(seed >= 9201 for _, seed in test.values())
    used_elsewhere = {t for n, st in twin.SETTINGS.items() if not n.startswith("test_")
                      for t in (st.table, st.surround)}
    held = set()
    for name, (setting, _) in test.items():
        st = twin.SETTINGS[setting]
        base = twin.SETTINGS[name.removeprefix("test_")]
        assert replace(st, name=base.name, table=base.table, surround=base.surround) == base
        held |= {st.table, st.surround}
    assert held <= set(twin.HELD_OUT_TEXTURES) and len(held) == 2 * len(test)
    assert not held & used_elsewhere and all(n.startswith("heldout_") for n in held)
    assert not held & {Path(p).stem for p in SKIMAGE_PHOTOS}
    assert {twin.SETTINGS[s].table for s, _ in others.values()}.isdisjoint(twin.HELD_OUT_TEXTURES)
    # and in pixels: no held-out texture resembles any photo the compositing stage or the other videos use
    import skimage.data

    folder = Path(skimage.data.__file__).parent
    photos = [cv2.imread(str(folder / n), cv2.IMREAD_GRAYSCALE) for n in SKIMAGE_PHOTOS if (folder / n).is_file()]
    photos += [twin.scene_texture(t, None).mean(-1) for t in used_elsewhere]

    def unit(img):
        g = cv2.resize(np.asarray(img, np.float32), (128, 128), interpolation=cv2.INTER_AREA).ravel()
        g = g - g.mean()
        return g / (np.linalg.norm(g) + 1e-9)

    refs = np.stack([unit(p) for p in photos])
    for name in held:
        tex = twin.load_texture(name)
        assert tex.shape == (512, 512, 3) and tex.dtype == np.float32 and 0 <= tex.min() and tex.max() <= 1
        np.testing.assert_array_equal(tex, twin.held_out_texture(name))  # seeded by its name
        assert np.abs(refs @ unit(tex.mean(-1))).max() < 0.5, name
    with pytest.raises(ValueError, match="unknown held-out texture"):
        twin.held_out_texture("coffee")


def test_the_lookalike_setting_dresses_the_table_in_the_object_s_palette():
    obj = twin.committed_object()
    palette = twin.object_palette(obj)
    assert palette.shape == (3, 3)
    # the tool's yellow and its dark grey (linear RGB) are among them
    assert any(c[0] > 0.5 and c[2] < 0.2 for c in palette) and any(c.max() < 0.2 for c in palette)
    st, tune = twin.SETTINGS["test_lookalike"], twin.SETTINGS["tune_lookalike"]
    assert {st.table, st.surround} | {tune.table, tune.surround} == set(twin.LOOKALIKE_TEXTURES)
    assert {st.table, st.surround}.isdisjoint({tune.table, tune.surround})  # tuning and test share no texture
    assert set(twin.LOOKALIKE_TEXTURES).isdisjoint(texture_names())  # never a training texture
    assert replace(st, name="flat", table="wood", surround="coffee") == twin.SETTINGS["flat"]
    for name in twin.LOOKALIKE_TEXTURES:
        tex = twin.scene_texture(name, obj)
        assert tex.shape == (512, 512, 3) and tex.dtype == np.float32
        # every texel is a palette colour, shaded by noise of 6 % (std)
        dist = np.linalg.norm(tex[:, :, None] - palette[None, None], axis=-1)
        nearest = dist.argmin(-1)
        relative = dist.min(-1) / np.linalg.norm(palette, axis=1)[nearest]
        assert np.quantile(relative, 0.99) < 0.2, name
        shares = np.bincount(nearest.ravel(), minlength=3) / nearest.size
        assert shares.min() > 0.05, (name, shares)  # all its colours show
        np.testing.assert_array_equal(tex, twin.lookalike_texture(name, palette))  # the same on every run
    with pytest.raises(ValueError, match="unknown look-alike texture 'coffee'"):
        twin.lookalike_texture("coffee", palette)
    sc = twin.make_scene("test_lookalike", seed=1, n_frames=2)
    frame = twin.render_frame(sc, twin.camera_trajectory(sc, [0])[0], 0)
    assert frame.rgb.shape == (480, 640, 3)


def test_training_lookalike_renders_wear_the_palette_in_patterns_no_tuning_or_test_video_shows():
    """``renders --lookalikes P`` dresses tables and surroundings in training-only look-alike textures; a plain
    setting's draws stay as they were, and a probability outside [0, 1] is refused, naming it."""
    from helpers.twin.cli import main_renders
    from helpers.twin.training_views import random_setting

    palette = twin.object_palette(twin.committed_object())
    train = set(twin.TRAINING_LOOKALIKE_TEXTURES)
    assert train.isdisjoint(twin.LOOKALIKE_TEXTURES) and train.isdisjoint(texture_names())
    for name in sorted(train):
        tex = twin.lookalike_texture(name, palette)
        dist = np.linalg.norm(tex[:, :, None] - palette[None, None], axis=-1)
        relative = dist.min(-1) / np.linalg.norm(palette, axis=1)[dist.argmin(-1)]
        assert np.quantile(relative, 0.99) < 0.2, name  # palette colours, shaded
        assert np.bincount(dist.argmin(-1).ravel(), minlength=3).min() / dist[..., 0].size > 0.05, name
        np.testing.assert_array_equal(tex, twin.lookalike_texture(name, palette))
    plain = random_setting(np.random.default_rng(5), "r")
    assert random_setting(np.random.default_rng(5), "r", lookalikes=0.0) == plain
    dressed = random_setting(np.random.default_rng(5), "r", lookalikes=1.0)
    assert {dressed.table, dressed.surround} <= train
    assert replace(dressed, table=plain.table, surround=plain.surround) == plain  # the rest as drawn before
    draws = [random_setting(np.random.default_rng(s), "r", lookalikes=0.5) for s in range(40)]
    assert 10 < sum(d.table in train for d in draws) < 30
    with pytest.raises(ValueError, match=r"lookalikes must be a probability in \[0, 1\]; got 1.5"):
        random_setting(np.random.default_rng(5), "r", lookalikes=1.5)
    with pytest.raises(ValueError, match=r"--lookalikes must be a probability in \[0, 1\]; got -0.1"):
        main_renders(["--mesh", str(config.DATA_SAMPLES / "models" / "obj_000001.ply"), "--out", "unused",
                      "--lookalikes", "-0.1"])


def test_orbit_keeps_board_and_object_in_view():
    for name, seed in twin.SAMPLE_SCENES.values():
        sc = twin.make_scene(name, seed, 100)
        poses = twin.camera_trajectory(sc)
        vis = [twin.board_visible(sc, T) for T in poses]
        assert np.mean(vis) > 0.7, f"{name}: board in view in only {np.mean(vis):.0%} of frames"
        for T in poses[::10]:
            uv, ok = twin.lens_projection(transform_points(T @ sc.T_marker_obj, sc.obj.mesh.vertices[::7]), sc.camera)
            assert ok.all()
            size = (uv.max(0) - uv.min(0)).max()
            assert 100 < size < 400
            dist = np.linalg.norm(invert_T(T)[:3, 3] - sc.target)
            assert 0.5 < dist < 1.0


def test_motion_blur_changes_pixels_not_labels(flat_scene):
    blurred = replace(flat_scene, setting=replace(flat_scene.setting, motion_blur=2.0))
    T = twin.camera_trajectory(flat_scene, [20])[0]
    a, b = twin.render_frame(flat_scene, T, 20), twin.render_frame(blurred, T, 20)
    assert np.abs(a.rgb.astype(int) - b.rgb.astype(int)).mean() > 0.5
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_array_equal(a.depth, b.depth)


def test_sensor_noise_present():
    st = replace(twin.SETTINGS["calibration"], name="n")
    sc = twin.make_scene(st, seed=0, n_frames=10, with_object=False)
    T = _board_pose(0)
    a = twin.render_frame(sc, T, 0).rgb.astype(int)
    b = twin.render_frame(replace(sc, setting=replace(st, noise=0.0)), T, 0).rgb.astype(int)
    diff = a - b
    assert 0.8 < diff.std() < 4.0


# --------------------------------------------------------------------------- calibration set


def test_calibration_poses_cover_the_image():
    cam = twin.DEFAULT_CAMERA
    poses = twin.calibration_poses(10, seed=7)
    uv = np.concatenate([twin.lens_projection(transform_points(T, twin.DEFAULT_MARKER.object_points()), cam)[0]
                         for T in poses])
    assert uv[:, 0].min() < 60 and uv[:, 0].max() > 580 and uv[:, 1].min() < 60 and uv[:, 1].max() > 420
    # corners near all four image corners
    for cu, cv in ((0, 0), (640, 0), (0, 480), (640, 480)):
        assert np.hypot(uv[:, 0] - cu, uv[:, 1] - cv).min() < 150
    np.testing.assert_array_equal(poses[3], twin.calibration_poses(5, seed=7)[3])


def test_render_calibration_files(tmp_path):
    out = twin.render_calibration(tmp_path / "cal", n=4, seed=7, ids=[0, 2])
    assert sorted(p.name for p in out.glob("*.png")) == ["000000.png", "000002.png"]
    intr = io.read_intrinsics(out / "intrinsics_gt.yml")
    np.testing.assert_allclose(intr.K, twin.DEFAULT_CAMERA.K)
    np.testing.assert_allclose(intr.dist, twin.DEFAULT_CAMERA.dist)
    assert (intr.width, intr.height) == (640, 480)
    assert io.read_marker(out / "marker.json").inner_corners == (9, 6)
    cams = io.read_scene_camera(out / "camera_gt.json")
    img = io.read_image(out / "000002.png")
    c = detect(img)
    assert c is not None
    sc = twin.make_scene("calibration", 7, 4, with_object=False)
    et, er = pnp_error(sc, c, cams[2].T_cam_marker)
    assert et < 1.0 and er < 0.1


# --------------------------------------------------------------------------- files, CLI, samples


def test_render_scene_writes_the_bop_layout(tmp_path):
    out = twin.render_scene(tmp_path / "s", "standing", seed=4, n_frames=50, frame_ids=[0, 25])
    sc = io.BopScene(out)
    assert sc.frame_ids == [0, 25]
    assert sc.marker.inner_corners == (9, 6) and abs(sc.marker.square - 0.025) < 1e-12
    tg = json.loads((out / "twin_gt.json").read_text())
    T_mo = np.asarray(tg["T_marker_obj"])
    for fid in sc.frame_ids:
        cam = sc.cameras[fid]
        assert "board_visible" in cam.extra and str(fid) in tg["frames"]
        np.testing.assert_allclose(cam.K, twin.DEFAULT_CAMERA.K)
        np.testing.assert_allclose(cam.dist, twin.DEFAULT_CAMERA.dist)
        np.testing.assert_allclose(sc.gt[fid][0].T_cam_obj, cam.T_cam_marker @ T_mo, atol=2e-6)
        assert sc.gt[fid][0].obj_id == 1
        kp = sc.kpts[fid][0]["keypoints"]
        assert kp.shape == (20, 3)
        raw = cv2.imread(str(sc.depth_path(fid)), cv2.IMREAD_ANYDEPTH)
        assert raw.dtype == np.uint16 and raw.shape == (480, 640)
        assert sc.rgb(fid).shape == (480, 640, 3)
        m = sc.mask(fid, 0, visible=True)
        assert m.sum() == sc.gt_info[fid][0]["px_count_visib"]
        for u, v, vis in kp:
            if vis:
                assert m[int(round(v)), int(round(u))]
    with pytest.raises(FileExistsError):
        twin.render_scene(out, "standing", seed=4, n_frames=50, frame_ids=[0])
    # the scene can be rebuilt from twin_gt.json: its trajectory is the ground truth of scene_camera.json
    rebuilt = twin.load_twin_scene(out)
    for fid, T in zip(sc.frame_ids, twin.camera_trajectory(rebuilt, sc.frame_ids)):
        np.testing.assert_allclose(T, sc.cameras[fid].T_cam_marker, atol=1e-8)


def test_frames_without_the_board_are_kept_and_flagged(tmp_path):
    sc = twin.make_scene("bg2", 202, 100)
    flags = [twin.board_visible(sc, T) for T in twin.camera_trajectory(sc)]
    off = [i for i, f in enumerate(flags) if not f]
    assert off, "expected some frames of val_bg2 where the board leaves the image"
    out = twin.render_scene(tmp_path / "v", "bg2", 202, 100, frame_ids=[off[0], 50])
    scene = io.BopScene(out)
    assert scene.frame_ids == sorted([off[0], 50])
    assert scene.cameras[off[0]].extra["board_visible"] is False
    tg = json.loads((out / "twin_gt.json").read_text())
    assert tg["frames"][str(off[0])]["board_visible"] is False
    assert scene.rgb(off[0]).shape == (480, 640, 3)


def test_cli_twin(tmp_path):
    rc = twin.main(["--out", str(tmp_path / "v"), "--frames", "2", "--seed", "3", "--setting", "side"])
    assert rc == 0
    assert (tmp_path / "v" / "rgb" / "000001.png").is_file()
    assert (tmp_path / "v" / "models" / "obj_000001.ply").is_file()
    a = io.read_image(tmp_path / "v" / "rgb" / "000001.png")
    twin.main(["--out", str(tmp_path / "w"), "--frames", "2", "--seed", "3", "--setting", "side"])
    np.testing.assert_array_equal(a, io.read_image(tmp_path / "w" / "rgb" / "000001.png"))


def test_backgrounds_folder(tmp_path):
    bg = tmp_path / "photos"
    bg.mkdir()
    rng = np.random.default_rng(0)
    for k in range(2):
        io.write_image(bg / f"p{k}.png", rng.integers(0, 255, (64, 80, 3), dtype=np.uint8))
    sc = twin.make_scene("flat", seed=1, n_frames=10, backgrounds=bg)
    shapes = {sc.table_texture.shape, sc.surround_texture.shape}
    assert shapes == {(64, 80, 3)}
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no photos here")
    with pytest.raises(ValueError, match="empty.*no images"):
        twin.make_scene("flat", seed=1, backgrounds=tmp_path / "empty")


def test_bad_input(tmp_path):
    with pytest.raises(ValueError, match="'sideways'"):
        twin.make_scene("sideways")
    with pytest.raises(ValueError, match="n_frames"):
        twin.make_scene("flat", n_frames=0)
    with pytest.raises(ValueError, match="n_frames"):
        twin.render_scene(tmp_path / "x", n_frames=-3)
    with pytest.raises(ValueError, match="--frames"):
        twin.main(["--out", str(tmp_path / "y"), "--frames", "0"])
    with pytest.raises(ValueError, match="'nope'"):
        twin.main(["--out", str(tmp_path / "y"), "--setting", "nope"])
    bad = tmp_path / "broken.ply"
    bad.write_text("ply\nthis is not a mesh\n")
    with pytest.raises(ValueError, match="broken.ply"):
        twin.load_object(bad)
    with pytest.raises(FileNotFoundError, match="missing.obj"):
        twin.load_object(tmp_path / "missing.obj")
    with pytest.raises(ValueError, match="unknown texture 'plaid'"):
        twin.load_texture("plaid")
    with pytest.raises(ValueError, match="frame ids"):
        twin.render_scene(tmp_path / "z", n_frames=5, frame_ids=[7])


def test_loading_keypoints_recovers_their_surface_normals(tmp_path):
    """Keypoints read back from a models folder get the normals of the faces they lie on, those that farthest-
    point sampling gave them (or a neighbouring facet's, within 0.01 deg: keypoints sit on flat patches)."""
    obj = twin.default_object()
    twin.write_model_files(tmp_path, obj)
    back = twin.load_object(tmp_path / "obj_000001.ply", tmp_path / "obj_000001_keypoints.json")
    np.testing.assert_allclose(back.keypoints, obj.keypoints, atol=1e-6)
    cos = np.einsum("ij,ij->i", back.keypoint_normals, obj.keypoint_normals)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01
    assert back.names == obj.names and back.obj_id == 1


def _bop_model(folder: Path, obj_id: int) -> Path:
    """A small BOP model file obj_{obj_id:06d}.ply (mm) and its keypoints, from the procedural tool."""
    obj = replace(twin.committed_object(), obj_id=obj_id)
    twin.write_model_files(folder, obj)
    return folder / f"obj_{obj_id:06d}.ply"


def test_obj_id_comes_from_the_bop_file_name(tmp_path):
    ply = _bop_model(tmp_path / "models", 8)
    kp = tmp_path / "models" / "obj_000008_keypoints.json"
    assert twin.obj_id_from_name(ply) == 8 and twin.obj_id_from_name("tool.ply") is None
    assert twin.load_object(ply, kp).obj_id == 8
    assert twin.load_object(ply, kp, obj_id=8).obj_id == 8
    with pytest.raises(ValueError, match="obj_id 3 contradicts the model file name obj_000008.ply"):
        twin.load_object(ply, kp, obj_id=3)
    other = tmp_path / "tool.ply"
    other.write_bytes(ply.read_bytes())
    assert twin.load_object(other, kp).obj_id == 1
    assert twin.load_object(other, kp, obj_id=4).obj_id == 4


def test_cli_twin_writes_the_obj_id_of_a_bop_mesh(tmp_path):
    """``--mesh obj_000008.ply`` renders object 8 (scene_gt, scene_kpts, twin_gt, models/), so training with
    ``--obj-id 8`` finds the frames; an explicit ``--obj-id`` that contradicts the file name is refused."""
    ply = _bop_model(tmp_path / "models", 8)
    kp = str(tmp_path / "models" / "obj_000008_keypoints.json")
    out = tmp_path / "v"
    assert twin.main(["--out", str(out), "--frames", "1", "--mesh", str(ply), "--keypoints", kp]) == 0
    scene = io.BopScene(out)
    assert [g.obj_id for g in scene.gt[0]] == [8]
    assert scene.kpts[0][0]["obj_id"] == 8
    assert json.loads((out / "twin_gt.json").read_text())["obj_id"] == 8
    assert (out / "models" / "obj_000008.ply").is_file()
    with pytest.raises(ValueError, match="--obj-id 3 contradicts the mesh file name obj_000008.ply"):
        twin.main(["--out", str(tmp_path / "w"), "--frames", "1", "--mesh", str(ply), "--obj-id", "3"])
    with pytest.raises(ValueError, match="--obj-id"):
        twin.main(["--out", str(tmp_path / "w"), "--frames", "1", "--obj-id", "0"])
    assert not (tmp_path / "w").exists()


def test_other_meshes_replace_the_tool(tmp_path):
    path = config.SHARED_DATA / "lmo_scene2_dev" / "models" / "obj_000005.ply"
    if not path.is_file():
        pytest.skip(f"{path} absent")
    obj = twin.load_object(path, obj_id=5)
    assert obj.keypoints.shape == (20, 3)
    sc = twin.make_scene("side", seed=2, n_frames=20, obj=obj)
    T = twin.camera_trajectory(sc, [5])[0]
    fr = twin.render_frame(sc, T, 5)
    lab = twin.frame_labels(sc, fr)
    assert fr.mask_visib.sum() > 1000
    for u, v, vis in lab["keypoints"]:
        if vis:
            assert fr.mask_visib[int(round(v)), int(round(u))]
    c = detect(fr.rgb)
    if twin.board_visible(sc, T, fr.info["casters"]):
        assert c is not None


def test_render_samples_noop_and_swap(tmp_path, monkeypatch):
    plan = {"format": 1, "renderer": twin.RENDER_VERSION, "mode": "test",
            "calibration": {"seed": 7, "n": 3, "ids": [0]},
            "scenes": {"train_a": {"setting": "flat", "seed": 101, "n_frames": 300, "frame_ids": [18]}}}
    out = tmp_path / "gen"
    twin.render_samples(out, plan=plan, progress=False)
    manifest = json.loads((out / ".complete").read_text())
    assert manifest["scenes"]["train_a"]["frame_ids"] == [18]
    stamp = (out / "train_a" / "rgb" / "000018.png").stat().st_mtime_ns
    twin.render_samples(out, plan=plan, progress=False)  # matches: a no-op
    assert (out / "train_a" / "rgb" / "000018.png").stat().st_mtime_ns == stamp
    plan2 = json.loads(json.dumps(plan))
    plan2["scenes"]["train_a"]["frame_ids"] = [18, 36]
    twin.render_samples(out, plan=plan2, progress=False)
    assert (out / "train_a" / "rgb" / "000036.png").is_file()
    # a video added to the plan is rendered; the unchanged ones are kept as they are (the same files)
    kept = (out / "train_a" / "rgb" / "000036.png").stat()
    plan3 = json.loads(json.dumps(plan2))
    plan3["scenes"]["test_flat"] = {"setting": "test_flat", "seed": 9201, "n_frames": 40, "frame_ids": [0]}
    twin.render_samples(out, plan=plan3, progress=False)
    assert (out / "test_flat" / "rgb" / "000000.png").is_file()
    now = (out / "train_a" / "rgb" / "000036.png").stat()
    assert (now.st_ino, now.st_mtime_ns) == (kept.st_ino, kept.st_mtime_ns)
    assert json.loads((out / ".complete").read_text())["scenes"] == plan3["scenes"]
    left = sorted(p.name for p in tmp_path.iterdir() if p.is_dir())
    assert left == ["gen"], f"temporary folders left behind: {left}"
    # quick frames equal the same frames of the samples (when they are rendered)
    full = config.DATA_SAMPLES / "generated" / "full" / "train_a" / "rgb" / "000018.png"
    if full.is_file() and (full.parent.parent.parent / ".complete").is_file():
        m = json.loads((full.parent.parent.parent / ".complete").read_text())
        if m.get("renderer") == twin.RENDER_VERSION and m.get("model") == manifest.get("model"):
            np.testing.assert_array_equal(io.read_image(full), io.read_image(out / "train_a" / "rgb" / "000018.png"))


def test_sample_plan_quick_is_a_subset_of_full():
    q, f = twin.sample_plan(True), twin.sample_plan(False)
    assert list(q["scenes"]) == list(f["scenes"]) == list(twin.SAMPLE_SCENES)
    for name in twin.SAMPLE_SCENES:
        assert set(q["scenes"][name]["frame_ids"]) < set(f["scenes"][name]["frame_ids"])
        assert q["scenes"][name]["n_frames"] == f["scenes"][name]["n_frames"]
    assert len(f["scenes"]["train_a"]["frame_ids"]) == 300  # the paper's videos: 300 frames on average
    assert len(f["scenes"]["val_bg1"]["frame_ids"]) == 100
    for name in ("test_flat", "test_side", "test_standing", "test_bg1", "test_bg2"):
        assert len(f["scenes"][name]["frame_ids"]) == 40 and len(q["scenes"][name]["frame_ids"]) == 4
    assert 12 <= len(q["scenes"]["train_a"]["frame_ids"]) <= 20
    assert 10 <= len(q["scenes"]["val_bg1"]["frame_ids"]) <= 14
    # both modes calibrate from all 15 views: fewer leave fx uncertain by ~0.1 % (1.5 mm at the board)
    assert q["calibration"]["ids"] == f["calibration"]["ids"] == list(range(15))


def test_generated_samples_follow_the_contract():
    root = config.GENERATED
    if not (root / ".complete").is_file():
        pytest.skip(f"{root} not rendered (run `make samples`)")
    m = json.loads((root / ".complete").read_text())
    for name, p in m["scenes"].items():
        sc = io.BopScene(root / name)
        assert sc.frame_ids == p["frame_ids"]
        assert (root / name / "twin_gt.json").is_file()
        rebuilt = twin.load_twin_scene(root / name)
        T = twin.camera_trajectory(rebuilt, sc.frame_ids[:2])
        np.testing.assert_allclose(T[1], sc.cameras[sc.frame_ids[1]].T_cam_marker, atol=1e-8)
    cal = sorted(Path(root / "calibration").glob("*.png"))
    assert len(cal) == len(m["calibration"]["ids"])
    assert (root / "calibration" / "intrinsics_gt.yml").is_file()


@pytest.mark.parametrize("cycles", [1.5, 10.5])
def test_orbit_swings_its_elevation_as_often_as_set(cycles):
    """The camera's elevation above the table (seen from the orbit's centre) crosses the middle of the orbit's
    range twice per swing: 3 times for 1.5 swings, 21 for 10.5 (counted with a 4 deg hysteresis band)."""
    st = replace(twin.SETTINGS["flat"], orbit_elevation_cycles=cycles, orbit_elevation_deg=(42.0, 68.0))
    sc = twin.make_scene(st, seed=101, n_frames=300)
    eyes = np.array([invert_T(T)[:3, 3] for T in twin.camera_trajectory(sc)]) - sc.target
    el = np.degrees(np.arcsin(-eyes[:, 2] / np.linalg.norm(eyes, axis=1)))  # marker z points into the table
    assert 40.0 < el.min() < 46.0 and 64.0 < el.max() < 70.0
    side = np.where(el > 57.0, 1, np.where(el < 53.0, -1, 0))
    side = side[side != 0]
    assert int(np.count_nonzero(np.diff(side))) == int(2 * cycles)
