"""Tests of helpers.labeling: projection, visibility, masks, clicks -> labels, the report, COCO, the CLI.

Three kinds of data: numpy/trimesh-synthetic scenes built here (exact answers), the real LM-O frames in
../shared/data (skipped where absent) and the rendered twin in data_samples/generated (skipped until rendered).
"""

import json
import re

import numpy as np
import pytest
import trimesh

from helpers import labeling as L
from helpers.__main__ import main as cli
from helpers.core import config, io, masks
from helpers.core import geometry as g

K = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.05, 0.01, 0.0005, -0.0003, 0.0])
SIZE = (320, 240)
LMO = config.SHARED_DATA / "lmo_scene2_dev"
TWIN_COMPLETE = config.GENERATED / ".complete"


# --------------------------------------------------------------------------- a synthetic textured scene


def textured_box():
    """A 12 x 8 x 5 cm box, subdivided, each face a random color (texture for the appearance check)."""
    m = trimesh.creation.box(extents=(0.12, 0.08, 0.05))
    for _ in range(3):
        m = m.subdivide()
    rng = np.random.default_rng(5)
    m.visual.face_colors = np.c_[rng.integers(30, 255, (len(m.faces), 3)), np.full(len(m.faces), 255)]
    return m


def box_keypoints():
    c = np.array([[x, y, z] for x in (-0.06, 0.06) for y in (-0.04, 0.04) for z in (-0.025, 0.025)])
    extra = np.array([[0.0, 0.0, 0.025], [0.0, 0.0, -0.025], [0.06, 0.0, 0.0], [0.0, 0.04, 0.0]])
    pts = np.vstack([c, extra])
    return io.Keypoints(points=pts, names=[f"k{i}" for i in range(len(pts))], obj_id=3)


T_MARKER_OBJ = g.make_T(g.R_from_rpy(0.1, -0.2, 0.7), [0.05, -0.03, 0.025])


def render_rgb(mesh, T_cam_obj, rng):
    """RGB (H, W, 3) uint8: the face colors where the box is, smooth noise elsewhere (ray casting)."""
    uu, vv = np.meshgrid(np.arange(SIZE[0], dtype=float), np.arange(SIZE[1], dtype=float))
    _, d = g.pixel_rays(np.c_[uu.ravel(), vv.ravel()], K, DIST)
    R, t = T_cam_obj[:3, :3], T_cam_obj[:3, 3]
    c = -R.T @ t
    tri, ray = mesh.ray.intersects_id(np.repeat(c[None], len(d), 0), d @ R, multiple_hits=False)[:2]
    bg = rng.integers(0, 255, (SIZE[1] // 8, SIZE[0] // 8, 3)).astype(np.uint8)
    img = np.kron(bg, np.ones((8, 8, 1), dtype=np.uint8)).reshape(-1, 3)
    img[ray] = mesh.visual.face_colors[tri, :3]
    return img.reshape(SIZE[1], SIZE[0], 3)


def make_scene(root, n=16, moved_from=None, with_rgb=True, no_pose=()):
    """A BOP scene: cameras on an arc around the marker, the box at T_MARKER_OBJ (or moved from a frame on)."""
    mesh = textured_box()
    cams, gt = {}, {}
    rng = np.random.default_rng(0)
    T_moved = g.make_T(g.R_z(0.5), [0.03, 0.02, 0.0]) @ T_MARKER_OBJ
    for f in range(n):
        a = np.radians(-80 + 160 * f / (n - 1))
        eye = np.array([0.45 * np.cos(a), 0.45 * np.sin(a), 0.3 + 0.05 * np.sin(3 * a)])
        T_cm = g.invert_T(g.look_at(eye, [0.0, 0.0, 0.0]))
        fid = 3 * f  # ids not contiguous
        T_mo = T_moved if moved_from is not None and f >= moved_from else T_MARKER_OBJ
        cams[fid] = io.Camera(K=K, T_cam_marker=None if fid in no_pose else T_cm, dist=DIST)
        gt[fid] = [io.GTInstance(3, T_cm @ T_mo)]
        if with_rgb:
            io.write_image(root / "rgb" / f"{fid:06d}.png", render_rgb(mesh, T_cm @ T_mo, rng))
    io.write_scene_camera(root / "scene_camera.json", cams)
    io.write_scene_gt(root / "scene_gt.json", gt)
    return io.BopScene(root), mesh


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    scene, mesh = make_scene(root)
    kp = box_keypoints()
    frames, ks = L.choose_click_frames(scene, kp, mesh, n_frames=5, n_keypoints=6, candidates=[0, 9, 18, 27, 36, 45])
    clicks = L.simulate_clicks(scene, kp, frames, ks, noise_px=1.0, seed=1)
    return scene, mesh, kp, clicks


# --------------------------------------------------------------------------- projection, visibility, masks


def test_propagate_matches_per_frame_projection():
    rng = np.random.default_rng(0)
    T_cm = np.stack([g.make_T(g.R_from_rpy(*rng.normal(0, 0.2, 3)), [0.0, 0.0, 1.0 + 0.2 * i]) for i in range(4)])
    T_mo = g.make_T(g.R_z(0.3), [0.02, -0.01, 0.03])
    P = rng.uniform(-0.2, 0.2, (50, 3))
    Ks = np.stack([K * [[1 + 0.1 * i, 1, 1], [1, 1, 1], [1, 1, 1]] for i in range(4)])
    for dist in (None, DIST, np.r_[DIST, 0.01, -0.002, 0.003]):
        uv, P_cam, T_co = L.propagate(T_mo, T_cm, P, Ks, L.stack_dists([dist] * 4))
        for f in range(4):
            np.testing.assert_allclose(T_co[f], T_cm[f] @ T_mo, atol=1e-12)
            np.testing.assert_allclose(uv[f], g.project_points(g.transform_points(T_co[f], P), Ks[f], dist), atol=1e-6)
    assert L.stack_dists([None, None]) is None and L.stack_dists([None, DIST]).shape == (2, 14)
    with pytest.raises(ValueError, match=r"must have shape \(N, 3\)"):
        L.propagate(T_mo, T_cm, P[:, :2], K)


def test_keypoint_visibility_self_and_scene_occlusion():
    mesh = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    caster = L.MeshCaster(mesh)
    T = g.make_T(np.eye(3), [0.0, 0.0, 0.5])  # camera looks along +z at the cube
    pts = np.array([[0, 0, -0.05], [0, 0, 0.05], [0.5, 0, 0]])  # near face, far face, off to the side
    uv = g.project_points(g.transform_points(T, pts), K)[None]
    vis = L.keypoint_visibility(caster, T[None], pts, uv, SIZE)
    np.testing.assert_array_equal(vis[0], [True, False, False])  # far face hidden, third outside the image
    wall = np.full((SIZE[1], SIZE[0]), 0.3, np.float32)  # something 0.3 m away hides everything
    vis = L.keypoint_visibility(caster, T[None], pts, uv, SIZE, depths={0: wall})
    np.testing.assert_array_equal(vis[0], [False, False, False])
    behind = np.full((SIZE[1], SIZE[0]), 0.9, np.float32)
    vis = L.keypoint_visibility(None, T[None], pts, uv, SIZE, depths={0: behind})
    np.testing.assert_array_equal(vis[0], [True, True, False])  # without the mesh: no self-occlusion


def test_rendered_silhouette_matches_the_convex_hull_of_a_box():
    mesh = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    caster = L.MeshCaster(mesh)
    T = g.make_T(g.R_from_rpy(0.4, 0.3, 0.2), [0.01, 0.0, 0.4])
    depth = L.render_object(caster, T, K, None, SIZE)
    full = depth > 0
    uv = g.project_points(g.transform_points(T, mesh.vertices), K)
    hull = masks.hull_mask(uv, SIZE)
    iou = (full & hull).sum() / (full | hull).sum()
    assert iou > 0.95, iou  # a box is convex: its silhouette is the hull of its vertices
    # The depth is that of the surface: the nearest vertex's depth bounds it from below.
    z = g.transform_points(T, mesh.vertices)[:, 2]
    assert depth[full].min() >= z.min() - 1e-6 and depth[full].max() <= z.max() + 1e-6
    assert not (L.render_object(caster, g.make_T(np.eye(3), [5.0, 0, 0.4]), K, None, SIZE) > 0).any()


# --------------------------------------------------------------------------- clicks -> labels on a synthetic scene


def test_synthetic_labels_are_accurate(synth):
    scene, mesh, kp, clicks = synth
    assert len(clicks.frames) == 5 and all(len(v) == 6 for v in clicks.frames.values())
    labels = L.label_scene_full(scene, clicks, kp, mesh, sigma_px=1.0)
    err = L.label_errors(labels, scene)
    assert np.median(err["px"]) < 1.0 and np.percentile(err["px"], 95) < 2.0
    dT = g.invert_T(T_MARKER_OBJ) @ labels.T_marker_obj
    # The pose error is what the first-order covariance predicts (1 px here is 1.5 mm at the object).
    idx, _, covs = labels.triangulation.stacked()
    cov6 = L.linear_pose_covariance(labels.T_marker_obj, kp.points[idx], covs)
    sig_deg, sig_mm = np.degrees(np.sqrt(np.trace(cov6[:3, :3]))), 1000 * np.sqrt(np.trace(cov6[3:, 3:]))
    assert g.rotation_error_deg(np.eye(3), dT[:3, :3]) < 3 * sig_deg < 3.0
    assert 1000 * np.linalg.norm(T_MARKER_OBJ[:3, :3].T @ (labels.T_marker_obj[:3, 3] - T_MARKER_OBJ[:3, 3])) < 2.0
    assert 1000 * np.linalg.norm(labels.T_marker_obj[:3, 3] - T_MARKER_OBJ[:3, 3]) < 3 * sig_mm
    assert labels.visible.shape == labels.keypoints.shape[:2] and 0.2 < labels.visible.mean() < 1.0
    # Noise-free clicks give the exact pose.
    exact = L.simulate_clicks(scene, kp, list(clicks.frames), list(next(iter(clicks.frames.values()))), 0.0)
    T0 = L.label_scene_full(scene, exact, kp, mesh).T_marker_obj
    np.testing.assert_allclose(T0, T_MARKER_OBJ, atol=1e-7)


def test_report_uncertainty_next_frame_and_loo(synth):
    scene, mesh, kp, clicks = synth
    labels = L.label_scene_full(scene, clicks, kp, mesh, sigma_px=1.0)
    rep = L.label_report(labels, scene, mesh, sigma_px=1.0, marker_sigma_deg=0.0, marker_sigma_mm=0.0, n_mc=40)
    json.dumps(rep)  # serialisable as it stands
    assert rep["horn"]["consistent"] and not rep["flagged"]["object_moved"]
    assert not rep["flagged"]["clicked_frame_inconsistent"]
    assert all(v["testable"] for v in rep["leave_one_out"].values())
    # Monte Carlo and the first-order propagation agree on the label spread (click noise only).
    idx, _, covs = labels.triangulation.stacked()
    cov6 = L.linear_pose_covariance(labels.T_marker_obj, kp.points[idx], covs)
    lin = L.pixel_sigma_linear(labels.T_cam_marker, K, labels.T_marker_obj, kp.points, cov6)
    mc = np.array([rep["frames"][str(f)]["predicted_sigma_px"] for f in labels.frame_ids])
    assert 0.6 < np.median(mc) / np.median(lin) < 1.6
    # The predicted spread is the right size for the actual error (a calibrated report).
    err = L.label_errors(labels, scene)
    assert 0.3 < np.sqrt(np.mean(err["px"] ** 2)) / np.median(mc) < 3.0
    nxt = rep["next_frame"]
    assert nxt["frame"] not in clicks.frames and nxt["ranking"][0]["reduction_px"] > 0
    # Adding the recommended frame does reduce the predicted uncertainty.
    more = io.Clicks(clicks.obj_id, dict(clicks.frames))
    extra = L.simulate_clicks(scene, kp, [nxt["frame"]], sorted(idx), 1.0, seed=9)
    more.frames[nxt["frame"]] = extra.frames[nxt["frame"]]
    lab2 = L.label_scene_full(scene, more, kp, mesh, sigma_px=1.0)
    mc2 = L.monte_carlo_uncertainty(lab2, scene.cameras, 1.0, 0.0, 0.0, n_samples=40)
    assert np.mean(mc2["sigma_px"]) < np.mean(mc)


def test_write_labels_bop_layout_and_overwrite(synth, tmp_path):
    scene, mesh, kp, clicks = synth
    labels = L.label_scene_full(scene, clicks, kp, mesh, sigma_px=1.0)
    rep = L.label_report(labels, scene, mesh, n_mc=10, check_appearance=False)
    out = tmp_path / "labels"
    L.write_labels_full(labels, scene, out, mesh, report=rep, names=kp.names)
    s = io.BopScene(out)
    assert s.frame_ids == labels.frame_ids.tolist() and (out / "rgb").is_symlink()
    f0 = s.frame_ids[0]
    np.testing.assert_allclose(s.gt[f0][0].T_cam_obj, labels.T_cam_obj[0], atol=1e-6)
    np.testing.assert_allclose(s.cameras[f0].T_cam_marker, scene.cameras[f0].T_cam_marker, atol=1e-6)
    np.testing.assert_allclose(s.kpts[f0][0]["keypoints"][:, :2], labels.keypoints[0], atol=1e-6)
    full, visib = s.mask(f0), s.mask(f0, visible=True)
    hull = io.read_image(out / "mask_hull" / f"{f0:06d}_000000.png", color=False) > 127
    assert full.sum() > 500 and (visib == full).all()  # no depth: nothing hides the object
    assert (full & hull).sum() / full.sum() > 0.97  # the silhouette lies inside the hull
    info = s.gt_info[f0][0]
    assert info["px_count_all"] == full.sum() and info["visib_fract"] == 1.0 and info["label_flags"] == []
    x, y, w, h = info["bbox_obj"]
    ys, xs = np.nonzero(full)
    assert abs(xs.min() - x) <= 1.5 and abs(xs.max() - (x + w)) <= 1.5 and abs(ys.max() - (y + h)) <= 1.5
    with pytest.raises(FileExistsError, match="labels exist"):
        L.write_labels_full(labels, scene, out, mesh, report=rep)
    L.write_labels_full(labels, scene, out, mesh, report=rep, overwrite=True)


def test_the_paper_labels_are_the_label_step_without_its_extras(synth, tmp_path):
    scene, mesh, kp, clicks = synth
    paper = L.label_scene(scene, clicks, kp, mesh)
    full = L.label_scene_full(scene, clicks, kp, L.MeshCaster(mesh), refine=False, occlusion=False)
    for name in ("T_marker_obj", "frame_ids", "T_cam_obj", "keypoints", "visible", "bbox_obj"):
        np.testing.assert_array_equal(getattr(paper, name), getattr(full, name), err_msg=name)
    assert paper.triangulation is None and not paper.refined
    L.write_labels(paper, scene, tmp_path / "paper", mesh)
    L.write_labels_full(full, scene, tmp_path / "full", mesh)
    for name in L.SCENE_FILES[:2] + L.SCENE_FILES[3:]:  # the cameras, poses and keypoints
        assert (tmp_path / "paper" / name).read_text() == (tmp_path / "full" / name).read_text(), name
    f0 = int(paper.frame_ids[0])
    hull = [io.read_image(tmp_path / d / "mask_hull" / f"{f0:06d}_000000.png", color=False) for d in ("paper", "full")]
    np.testing.assert_array_equal(hull[0], hull[1])
    assert not (tmp_path / "paper" / "mask").exists() and not (tmp_path / "paper" / "label_report.json").exists()
    info = io.BopScene(tmp_path / "paper").gt_info[f0][0]
    assert info["bbox_hull"] == io.BopScene(tmp_path / "full").gt_info[f0][0]["bbox_hull"]
    with pytest.raises(FileExistsError, match="labels exist"):
        L.write_labels(paper, scene, tmp_path / "paper", mesh)


def test_label_errors_of_a_labels_folder_against_keypoint_labels(synth, tmp_path):
    scene, mesh, kp, clicks = synth
    labels = L.label_scene_full(scene, clicks, kp, mesh)
    L.write_labels_full(labels, scene, tmp_path / "labels")
    truth, _ = make_scene(tmp_path / "truth", with_rgb=False)
    with pytest.raises(ValueError, match="has no scene_kpts.json to compare the labels"):
        L.label_errors(tmp_path / "labels", truth)
    kpts = {}
    for f in truth.frame_ids:
        cam = truth.cameras[f]
        uv = g.project_points(g.transform_points(truth.gt[f][0].T_cam_obj, kp.points), cam.K, cam.dist)
        kpts[f] = [{"obj_id": 3, "keypoints": np.c_[uv, np.ones(len(uv))]}]
    io.write_scene_kpts(tmp_path / "truth" / "scene_kpts.json", kpts)
    from_folder = L.label_errors(tmp_path / "labels", tmp_path / "truth")
    from_labels = L.label_errors(labels, truth)
    np.testing.assert_array_equal(from_folder["frame_ids"], from_labels["frame_ids"])
    for key in ("px", "t_mm", "rot_deg"):
        np.testing.assert_allclose(from_folder[key], from_labels[key], atol=1e-6)


def test_coco_export_evaluates_with_pycocotools(synth, tmp_path):
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    scene, mesh, kp, clicks = synth
    labels = L.label_scene_full(scene, clicks, kp, mesh)
    coco = L.coco_keypoints(labels, kp.names)
    path = tmp_path / "coco.json"
    path.write_text(json.dumps(coco))
    gt = COCO(str(path))
    assert len(gt.getImgIds()) == len(labels.frame_ids) and gt.loadCats(3)[0]["keypoints"] == kp.names
    dets = [{"image_id": a["image_id"], "category_id": a["category_id"], "keypoints": a["keypoints"], "score": 1.0}
            for a in coco["annotations"]]
    ev = COCOeval(gt, gt.loadRes(dets), iouType="keypoints")
    ev.params.kpt_oks_sigmas = np.full(len(kp.names), 0.05)  # per-keypoint sigmas: all 0.05 (a rigid object)
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    assert ev.stats[0] == pytest.approx(1.0)
    # A detection 15 px off everywhere is no longer perfect.
    off = [dict(d, keypoints=[v + (15.0 if i % 3 < 2 else 0) for i, v in enumerate(d["keypoints"])]) for d in dets]
    ev2 = COCOeval(gt, gt.loadRes(off), iouType="keypoints")
    ev2.params.kpt_oks_sigmas = np.full(len(kp.names), 0.05)
    ev2.evaluate()
    ev2.accumulate()
    ev2.summarize()
    assert ev2.stats[0] < 0.9
    v = np.array(coco["annotations"][0]["keypoints"]).reshape(-1, 3)[:, 2]
    assert set(v.tolist()) <= {0, 1, 2} and (v == 2).sum() == labels.visible[0].sum()


def test_moved_object_is_flagged(tmp_path):
    scene, mesh = make_scene(tmp_path / "moved", n=16, moved_from=11)
    kp = box_keypoints()
    frames, ks = L.choose_click_frames(scene, kp, mesh, candidates=[0, 6, 12, 18, 24, 30], n_frames=5, n_keypoints=6)
    clicks = L.simulate_clicks(scene, kp, frames, ks, 1.0, seed=0)
    labels = L.label_scene_full(scene, clicks, kp, mesh, sigma_px=1.0)
    rep = L.label_report(labels, scene, mesh, sigma_px=1.0, n_mc=10)
    err = L.label_errors(labels, scene)
    truly_moved = err["frame_ids"][np.median(err["px"], axis=1) > 5]
    assert truly_moved.tolist() == [3 * f for f in range(11, 16)]
    assert rep["flagged"]["object_moved"] == truly_moved.tolist()
    assert rep["next_frame"]["frame"] not in truly_moved


# --------------------------------------------------------------------------- bad input


def test_bad_input_names_the_frame_or_keypoint(synth, tmp_path):
    scene, mesh, kp, clicks = synth
    f0, f1 = sorted(clicks.frames)[:2]

    def edited(fn):
        c = io.Clicks(clicks.obj_id, {f: dict(v) for f, v in clicks.frames.items()})
        fn(c.frames)
        return c

    with pytest.raises(ValueError, match="clicks on frame 1000, which is not in the scene"):
        L.label_scene_full(scene, edited(lambda fr: fr.__setitem__(1000, {0: np.array([10.0, 10.0])})), kp, mesh)
    with pytest.raises(ValueError, match=rf"frame {f0}: keypoint index 99 is outside the model's 12 keypoints"):
        L.label_scene_full(scene, edited(lambda fr: fr[f0].__setitem__(99, np.array([10.0, 10.0]))), kp, mesh)
    with pytest.raises(ValueError, match=rf"frame {f1} keypoint \d+: click .* outside the 320x240 image"):
        L.label_scene_full(scene, edited(lambda fr: fr[f1].__setitem__(next(iter(fr[f1])), np.array([400.0, 5.0]))), kp)
    two = io.Clicks(3, {f: dict(list(v.items())[:2]) for f, v in clicks.frames.items()})
    with pytest.raises(ValueError, match=r"only 2 keypoints could be triangulated .* at least 3 non-collinear"):
        L.label_scene_full(scene, two, kp, mesh)
    # Collinear keypoints: 0, 1 and a point on the segment between them.
    kp_line = io.Keypoints(np.vstack([kp.points, (kp.points[0] + kp.points[1]) / 2]), kp.names + ["mid"], 3)
    line = L.simulate_clicks(scene, kp_line, sorted(clicks.frames), [0, 1, 12], 0.0)
    with pytest.raises(ValueError, match="collinear"):
        L.label_scene_full(scene, line, kp_line, mesh)
    # A keypoint seen once is reported, not used.
    one = edited(lambda fr: fr[f0].__setitem__(11, np.array([100.0, 100.0])))
    labels = L.label_scene_full(scene, one, kp, mesh)
    assert 11 in labels.triangulation.skipped and "only 1 frame" in labels.triangulation.skipped[11]
    # A frame without a pose.
    root = tmp_path / "nopose"
    s2, _ = make_scene(root, n=16, with_rgb=False, no_pose=(f0,))
    with pytest.raises(ValueError, match=rf"clicks on frame {f0}, which has no camera pose"):
        L.label_scene_full(s2, clicks, kp, mesh, image_size=SIZE)
    lab2 = L.label_scene_full(s2, edited(lambda fr: fr.pop(f0)), kp, mesh, image_size=SIZE)
    assert lab2.no_pose == [f0] and f0 not in lab2.frame_ids


def test_cli_on_a_synthetic_scene(synth, tmp_path, capsys):
    scene, mesh, kp, clicks = synth
    io.write_keypoints(tmp_path / "kp.json", kp)
    mesh_mm = mesh.copy()
    mesh_mm.apply_scale(1000.0)
    mesh_mm.export(tmp_path / "obj_000003.ply")
    io.write_clicks(tmp_path / "clicks.json", clicks)
    args = ["label", str(scene.root), "--clicks", str(tmp_path / "clicks.json"), "--keypoints",
            str(tmp_path / "kp.json"), "--out", str(tmp_path / "out"), "--mc-samples", "10"]
    assert cli(args) == 0  # the mesh is found beside the keypoints
    assert "labelled 16 frames" in capsys.readouterr().out
    assert (tmp_path / "out" / "mask_hull").is_dir() and (tmp_path / "out" / "coco_keypoints.json").is_file()
    assert cli(args) == 1
    assert "pass --overwrite" in capsys.readouterr().err
    assert cli(args + ["--overwrite"]) == 0
    (tmp_path / "bad.json").write_text("{not json")
    assert cli(["label", str(scene.root), "--clicks", str(tmp_path / "bad.json"), "--keypoints",
                str(tmp_path / "kp.json"), "--out", str(tmp_path / "o2")]) == 1
    assert "bad.json is not valid JSON" in capsys.readouterr().err


# --------------------------------------------------------------------------- real frames: LM-O


@pytest.fixture(scope="module")
def lmo(tmp_path_factory):
    if not (LMO / "scene_gt.json").is_file():
        pytest.skip(f"real LM-O frames {LMO} absent")
    root = tmp_path_factory.mktemp("lmo")
    scene = L.scene_with_object_as_marker(LMO, 6, root / "scene", keep_obj_ids=[10])
    kp = io.read_keypoints(LMO / "keypoints_lmo.json", obj_id=10)
    mesh = io.read_mesh(LMO / "models" / "obj_000010.ply")
    frames, ks = L.choose_click_frames(scene, kp, mesh, candidates=[f for f in scene.frame_ids if 3 <= f <= 387])
    return scene, kp, mesh, frames, ks, root


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lmo_label_accuracy_target(lmo, seed):
    scene, kp, mesh, frames, ks, _ = lmo
    clicks = L.simulate_clicks(scene, kp, frames, ks, noise_px=2.0, seed=seed)
    labels = L.label_scene_full(scene, clicks, kp, mesh)
    err = L.label_errors(labels, scene)
    sel = (err["frame_ids"] >= 3) & (err["frame_ids"] <= 387)
    e = err["px"][sel]
    print(f"LM-O seed {seed}: median {np.median(e):.2f} px, p95 {np.percentile(e, 95):.2f} px over {sel.sum()} frames")
    assert np.median(e) < 1.5 and np.percentile(e, 95) < 4.5


def test_lmo_report_flags_the_rearrangement(lmo):
    scene, kp, mesh, frames, ks, root = lmo
    clicks = L.simulate_clicks(scene, kp, frames, ks, noise_px=2.0, seed=0)
    labels = L.label_scene_full(scene, clicks, kp, mesh)
    rep = L.label_report(labels, scene, mesh, marker_sigma_deg=0.0, marker_sigma_mm=0.0, n_mc=10)
    # Ground truth of the object relative to the "marker": where the labels are really wrong.
    err = L.label_errors(labels, scene)
    wrong = set(err["frame_ids"][np.median(err["px"], axis=1) > 10].tolist())
    assert wrong and min(wrong) > 387  # the rearrangement happens after frame 387
    flagged = set(rep["flagged"]["object_moved"])
    assert wrong <= flagged, sorted(wrong - flagged)  # every wrong frame with ground truth is flagged
    assert not {f for f in flagged if f <= 387}, sorted(f for f in flagged if f <= 387)  # no false alarm before
    assert rep["flagged"]["no_camera_pose"] == [178]  # the marker object (obj 6) is not in that frame
    assert rep["next_frame"]["frame"] not in flagged


def test_lmo_cli(lmo, capsys):
    scene, kp, mesh, frames, ks, root = lmo
    clicks = L.simulate_clicks(scene, kp, frames, ks, noise_px=2.0, seed=0)
    io.write_clicks(root / "clicks.json", clicks)
    out = root / "labels_cli"
    assert cli(["label", str(scene.root), "--clicks", str(root / "clicks.json"), "--keypoints",
                str(LMO / "keypoints_lmo.json"), "--mesh", str(LMO / "models" / "obj_000010.ply"), "--out", str(out),
                "--mc-samples", "10"]) == 0
    rep = io.read_json(out / "label_report.json")
    assert rep["obj_id"] == 10 and len(rep["flagged"]["object_moved"]) > 30
    assert io.BopScene(out).kpts[3][0]["keypoints"].shape == (len(kp.points), 3)


# --------------------------------------------------------------------------- the rendered twin


def _twin(name="train_a"):
    if not TWIN_COMPLETE.is_file():
        pytest.skip(f"twin samples not rendered: {TWIN_COMPLETE} absent (run `python -m helpers samples`)")
    return io.BopScene(config.GENERATED / name)


def _twin_labels(name):
    scene = _twin(name)
    clicks_path = config.DATA_SAMPLES / "clicks" / f"{name}.json"
    assert clicks_path.is_file(), f"{clicks_path} is missing (see helpers.sample_clicks.write_sample_clicks)"
    clicks = io.read_clicks(clicks_path)
    assert len(clicks.frames) == 5 and all(len(v) == 6 for v in clicks.frames.values())
    assert set(clicks.frames) <= set(scene.frame_ids), "click frames must exist in the quick render too"
    meta = io.read_json(clicks_path)
    assert "simulated" in meta["note"]
    renderer = io.read_json(TWIN_COMPLETE).get("renderer")
    assert meta["made_from"]["renderer"] == renderer, (
        f"{clicks_path} was simulated from renderer {meta['made_from']['renderer']}, the samples are now renderer "
        f"{renderer}: re-run helpers.sample_clicks.make_sample_click_files() in quick mode")
    kp = io.read_keypoints(config.DATA_SAMPLES / "models" / "obj_000001_keypoints.json")
    mesh = io.read_mesh(config.DATA_SAMPLES / "models" / "obj_000001.ply")
    labels = L.label_scene_full(scene, clicks, kp, mesh)
    err = L.label_errors(labels, scene)
    T_true = np.asarray(io.read_json(scene.root / "twin_gt.json")["T_marker_obj"], dtype=float)
    dT = g.invert_T(T_true) @ labels.T_marker_obj
    t_mm, r_deg = 1000 * np.linalg.norm(dT[:3, 3]), g.rotation_error_deg(np.eye(3), dT[:3, :3])
    print(f"twin {name}: median {np.median(err['px']):.2f} px, p95 {np.percentile(err['px'], 95):.2f} px, "
          f"pose {t_mm:.2f} mm {r_deg:.3f} deg")
    return scene, labels, err, t_mm, r_deg


@pytest.mark.parametrize("name", ["train_a", "train_b", "train_c"])
def test_twin_labels_are_as_good_as_the_report_predicts(name):
    scene, labels, err, t_mm, r_deg = _twin_labels(name)
    mc = L.monte_carlo_uncertainty(labels, scene.cameras, 2.0, 0.0, 0.0, n_samples=30)  # true marker poses
    rms = np.sqrt(np.mean(err["px"] ** 2))
    pred = np.sqrt(np.mean(mc["sigma_px"] ** 2))
    # At the true pose, the visibility test agrees with the renderer's exact flags (which also check the pixel's
    # own surface); at the labelled pose a few keypoints near the silhouette flip.
    vis_true = np.array([scene.kpts[f][0]["keypoints"][:, 2] > 0 for f in labels.frame_ids])
    T_co = np.stack([scene.gt[int(f)][0].T_cam_obj for f in labels.frame_ids])
    uv, _, _ = L.propagate(np.eye(4), T_co, labels.model_keypoints,
                           np.stack([scene.cameras[int(f)].K for f in labels.frame_ids]),
                           L.stack_dists([scene.cameras[int(f)].dist for f in labels.frame_ids]))
    mesh = io.read_mesh(config.DATA_SAMPLES / "models" / "obj_000001.ply")
    depths = {i: scene.depth(int(f)) for i, f in enumerate(labels.frame_ids)}
    vis = L.keypoint_visibility(L.MeshCaster(mesh), T_co, labels.model_keypoints, uv, labels.image_size, depths)
    assert np.mean(vis_true == vis) > 0.98
    assert np.mean(vis_true == labels.visible) > 0.9
    assert 0.4 < rms / pred < 2.5, (rms, pred)
    assert r_deg < 3.5 * mc["pose_sigma_deg"] and t_mm < 3.5 * mc["pose_sigma_mm"]


@pytest.mark.parametrize("name", ["train_a", "train_b", "train_c"])
def test_twin_label_position_target(name):
    _, _, _, t_mm, _ = _twin_labels(name)
    assert t_mm < 2.0  # the position target, 2 mm


def test_twin_rotation_target_is_below_the_information_in_30_clicks():
    """Cramer-Rao: the committed 30 clicks of train_a (2 px noise) leave the worst-determined rotation axis (about
    the tool's length) a standard deviation of 1.58 deg, five times the 0.3 deg target; clicking every visible
    keypoint of every rendered frame would leave 0.75 deg (the 134 of the quick render) or 0.17 deg (the 2 414 of
    the full one): the target needs thousands of clicks, not 30."""
    scene = _twin("train_a")
    kp = io.read_keypoints(config.DATA_SAMPLES / "models" / "obj_000001_keypoints.json")
    mesh = io.read_mesh(config.DATA_SAMPLES / "models" / "obj_000001.ply")
    fids = [f for f in scene.frame_ids if scene.gt.get(f)]
    T = np.stack([scene.gt[f][0].T_cam_obj for f in fids])
    Ks = np.stack([scene.cameras[f].K for f in fids])
    uv, _, _ = L.propagate(np.eye(4), T, kp.points, Ks, L.stack_dists([scene.cameras[f].dist for f in fids]))
    vis = L.keypoint_visibility(L.MeshCaster(mesh), T, kp.points, uv, (640, 480))
    G = L.pose_jacobians(T, Ks, np.eye(4), kp.points)  # (F, K, 2, 6) px per unit pose change
    info_all = np.einsum("fkai,fkaj->ij", G * vis[..., None, None], G)
    sd_all = np.degrees(np.sqrt(np.linalg.eigvalsh(4.0 * np.linalg.inv(info_all)[:3, :3]).max()))
    clicks = io.read_clicks(config.DATA_SAMPLES / "clicks" / "train_a.json")
    info_30 = sum(np.einsum("ai,aj->ij", G[fids.index(int(f)), int(k)], G[fids.index(int(f)), int(k)])
                  for f, ks in clicks.frames.items() for k in ks)
    sd_30 = np.degrees(np.sqrt(np.linalg.eigvalsh(4.0 * np.linalg.inv(info_30)[:3, :3]).max()))
    print(f"rotation std of the worst axis: {sd_all:.2f} deg from {int(vis.sum())} clicks, {sd_30:.2f} deg from 30")
    assert sd_30 > 1.0 and sd_all < sd_30


#: What the committed clicks give (quick and full renders agree to 0.05 px; the pose is the same): median and
#: p95 keypoint error (px) over every frame and keypoint, and the rotation error of T_marker_obj (deg), each
#: measured and rounded up by ~2 %. The 0.3 deg rotation target is not met by 5 x 6 clicks (see the test above);
#: the pixel target (median < 1 px, p95 < 3 px) is met by train_b only.
TWIN_FLOOR = {"train_a": (1.30, 2.80, 2.45), "train_b": (0.93, 1.56, 1.92), "train_c": (1.86, 3.73, 4.10)}


@pytest.mark.parametrize("name", ["train_a", "train_b", "train_c"])
def test_twin_labels_hold_the_measured_floor(name):
    _, _, err, t_mm, r_deg = _twin_labels(name)
    median_px, p95_px, rot_deg = TWIN_FLOOR[name]
    assert np.median(err["px"]) <= median_px and np.percentile(err["px"], 95) <= p95_px
    assert r_deg <= rot_deg and t_mm < 2.0


def test_twin_cli_and_no_false_alarm(tmp_path):
    scene = _twin("train_a")
    out = tmp_path / "labels"
    assert cli(["label", str(scene.root), "--clicks", str(config.DATA_SAMPLES / "clicks" / "train_a.json"),
                "--keypoints", str(config.DATA_SAMPLES / "models" / "obj_000001_keypoints.json"),
                "--mesh", str(config.DATA_SAMPLES / "models" / "obj_000001.ply"), "--out", str(out),
                "--mc-samples", "10"]) == 0
    rep = io.read_json(out / "label_report.json")
    assert rep["flagged"]["object_moved"] == []
    s = io.BopScene(out)
    # Visible silhouettes against the twin's own masks (depth exists in the twin, so scene occlusion counts).
    f = s.frame_ids[0]
    ours, theirs = s.mask(f, visible=True), scene.mask(f, visible=True)
    assert (ours & theirs).sum() / max((ours | theirs).sum(), 1) > 0.85


def test_click_session_headless(tmp_path):
    s = L.ClickSession([4, 8], [0, 3, 5], obj_id=1, image_size=(640, 480))
    assert s.current == (4, 0)
    s.click(10, 20)
    s.skip()  # keypoint 3 not visible in frame 4
    s.click(30, 40)
    assert s.current == (8, 0)
    s.click(1, 2)
    s.undo()
    assert s.current == (8, 0) and 8 not in s.to_clicks().frames
    with pytest.raises(ValueError, match="frame 8 keypoint 0: click .* outside the 640x480 image"):
        s.click(700, 10)
    for uv in ((1, 2), (3, 4), (5, 6)):
        s.click(*uv)
    assert s.done and s.current is None
    with pytest.raises(ValueError, match="every keypoint"):
        s.click(1, 1)
    s.save(tmp_path / "c.json")
    c = io.read_clicks(tmp_path / "c.json")
    assert sorted(c.frames[4]) == [0, 5] and c.frames[8][5].tolist() == [5.0, 6.0]
    with pytest.raises(FileExistsError):
        s.save(tmp_path / "c.json")


# --------------------------------------------------------------------------- a video in segments


@pytest.fixture(scope="module")
def moved(tmp_path_factory):
    """The synthetic video with the box moved from its 12th frame (id 33) on: two captures, 0-30 and 33-45."""
    scene, mesh = make_scene(tmp_path_factory.mktemp("moved_seg"), n=16, moved_from=11)
    kp = box_keypoints()
    clicks = []
    for cand, n in (([0, 6, 12, 18, 24, 30], 5), ([33, 36, 39, 42, 45], 4)):
        frames, ks = L.choose_click_frames(scene, kp, mesh, candidates=cand, n_frames=n, n_keypoints=6)
        clicks.append(L.simulate_clicks(scene, kp, frames, ks, 1.0, seed=len(clicks)))
    return scene, mesh, kp, clicks


def test_segments_label_each_capture_from_its_own_clicks(moved, tmp_path):
    scene, mesh, kp, clicks = moved
    seg = L.label_segments(scene, clicks, ["0-31", (32, 45)], kp, mesh, sigma_px=1.0)
    assert seg.ranges == [(0, 31), (32, 45)] and seg.outside == []
    assert [p.frame_ids.tolist() for p in seg.parts] == [list(range(0, 31, 3)), list(range(33, 46, 3))]
    assert seg.frame_ids.tolist() == scene.frame_ids and seg.segment_of(33) == 1
    for part in seg.parts:  # each capture's labels are as good as a one-capture video's
        err = L.label_errors(part, scene)
        assert np.median(err["px"]) < 1.0 and np.percentile(err["px"], 95) < 2.0
    one = L.label_scene_full(scene, clicks[0], kp, mesh, sigma_px=1.0)  # one T_marker_obj for the whole video
    assert np.median(L.label_errors(one, scene)["px"][11:]) > 10
    rep = L.segments_report(seg, scene, mesh, sigma_px=1.0, n_mc=10)
    assert [s["frame_range"] for s in rep["segments"]] == [[0, 31], [32, 45]]
    assert rep["flagged"]["object_moved"] == [] and rep["n_frames_labelled"] == 16
    assert rep["segments"][1]["next_frame"]["frame"] in range(32, 46)
    out = L.write_segment_labels(seg, scene, tmp_path / "labels", mesh, report=rep, names=kp.names)
    s = io.BopScene(out)
    assert s.frame_ids == scene.frame_ids  # one scene, every frame
    for part in seg.parts:
        for i, f in enumerate(part.frame_ids):
            np.testing.assert_allclose(s.gt[int(f)][0].T_cam_obj, part.T_cam_obj[i], atol=1e-6)
    assert io.read_json(out / "label_report.json")["segments"][0]["frame_range"] == [0, 31]
    assert len(io.read_json(out / "coco_keypoints.json")["images"]) == 16


def test_one_segment_over_the_whole_video_is_label_scene(synth):
    scene, mesh, kp, clicks = synth
    seg = L.label_segments(scene, [clicks], ["0-45"], kp, mesh)
    one = L.label_scene_full(scene, clicks, kp, mesh)
    np.testing.assert_array_equal(seg.parts[0].keypoints, one.keypoints)
    np.testing.assert_array_equal(seg.parts[0].T_marker_obj, one.T_marker_obj)
    first = min(clicks.frames)  # the frames before the first clicked one in no segment: not labelled
    part = L.label_segments(scene, [clicks], [f"{first}-45"], kp, mesh)
    assert first > 0 and part.outside == list(range(0, first, 3)) and part.frame_ids.min() == first


def test_segments_bad_input_names_the_value_and_writes_nothing(moved, tmp_path, capsys):
    scene, mesh, kp, (c0, c1) = moved
    io.write_keypoints(tmp_path / "kp.json", kp)
    mesh_mm = mesh.copy()
    mesh_mm.apply_scale(1000.0)
    mesh_mm.export(tmp_path / "obj_000003.ply")
    io.write_clicks(tmp_path / "a.json", c0)
    io.write_clicks(tmp_path / "b.json", c1)
    io.write_clicks(tmp_path / "empty.json", io.Clicks(3, {}))
    out = tmp_path / "out"
    base = ["label", str(scene.root), "--keypoints", str(tmp_path / "kp.json"), "--out", str(out), "--mc-samples", "5"]
    a, b, empty = (str(tmp_path / n) for n in ("a.json", "b.json", "empty.json"))
    first_b = min(c1.frames)
    cases = [
        (["--clicks", a, empty, "--segments", "0-31", "32-45"], r"segment 32-45 has no clicks \(.*empty.json"),
        (["--clicks", a, b, "--segments", "0-33", "30-45"], r"segments 0-33 and 30-45 overlap \(frames 30-33\)"),
        (["--clicks", a, b, "--segments", "0-31", "40-45"],
         rf"b.json: clicks on frame {first_b}, outside its segment 40-45"),
        (["--clicks", a, b, "--segments", "0-31"], r"2 click files but 1 segments \(0-31\)"),
        (["--clicks", a, b, "--segments", "0-31", "32-45", "46-50"], r"2 click files but 3 segments"),
        (["--clicks", a, b], r"2 click files need --segments"),
        (["--clicks", a, b, "--segments", "0-31", "32:45"], r"segment '32:45' is not a frame range FIRST-LAST"),
        (["--clicks", a, b, "--segments", "0-31", "45-32"], r"segment '45-32': the first frame \(45\) must be"),
        (["--clicks", a, b, "--segments", "0-31", "32-40-45"], r"segment .32-40-45. is not a frame range"),
    ]
    for extra, msg in cases:
        assert cli(base + extra) == 1, extra
        err = capsys.readouterr().err
        assert re.search(msg, err), (extra, err)
        assert not out.exists(), extra  # nothing written
    # The library refuses the same (the CLI calls it).
    with pytest.raises(ValueError, match="overlap"):
        L.label_segments(scene, [c0, c1], ["0-33", "30-45"], kp, mesh)
    with pytest.raises(ValueError, match=rf"click file 2: clicks on frame {first_b}, outside its segment 40-45"):
        L.label_segments(scene, [c0, c1], ["0-31", (40, 45)], kp, mesh)
    with pytest.raises(ValueError, match=r"different objects \(obj_id \[3, 4\]\)"):
        L.label_segments(scene, [c0, io.Clicks(4, c1.frames)], ["0-31", "32-45"], kp, mesh)


def test_cli_in_segments(moved, tmp_path, capsys):
    scene, mesh, kp, (c0, c1) = moved
    io.write_keypoints(tmp_path / "kp.json", kp)
    io.write_clicks(tmp_path / "a.json", c0)
    io.write_clicks(tmp_path / "b.json", c1)
    out = tmp_path / "out"
    assert cli(["label", str(scene.root), "--clicks", str(tmp_path / "a.json"), str(tmp_path / "b.json"),
                "--segments", "0-31", "32-45", "--keypoints", str(tmp_path / "kp.json"), "--out", str(out),
                "--mc-samples", "5", "--no-appearance", "--no-occlusion"]) == 0
    text = capsys.readouterr().out
    assert "labelled 16 frames" in text and "in 2 segments" in text and "segment 32-45" in text
    rep = io.read_json(out / "label_report.json")
    assert rep["n_segments"] == 2 and rep["segments"][1]["frame_range"] == [32, 45]
    truth = {f: scene.gt[f][0].T_cam_obj for f in scene.frame_ids}
    got = io.BopScene(out).gt
    assert max(1000 * np.linalg.norm(got[f][0].T_cam_obj[:3, 3] - truth[f][:3, 3]) for f in truth) < 3.0


def _doubled_with_a_move(src, root, T_move):
    """The twin video twice in one scene: frames f and f + 1000, the object moved by ``T_move`` (marker frame)
    in the second copy (the camera poses change by T_move^-1, the images stay: the camera sees the same)."""
    cams, gt = {}, {}
    for f in src.frame_ids:
        cam = src.cameras[f]
        cams[f] = cam
        cams[f + 1000] = io.Camera(K=cam.K, depth_scale=cam.depth_scale, dist=cam.dist,
                                   T_cam_marker=cam.T_cam_marker @ g.invert_T(T_move))
        gt[f] = gt[f + 1000] = src.gt[f]
        for sub in ("rgb", "depth"):
            (root / sub).mkdir(parents=True, exist_ok=True)
            for fid in (f, f + 1000):
                (root / sub / f"{fid:06d}.png").symlink_to(src.root / sub / f"{f:06d}.png")
    io.write_scene_camera(root / "scene_camera.json", cams)
    io.write_scene_gt(root / "scene_gt.json", gt)
    return io.BopScene(root)


def test_twin_two_segments_with_the_same_clicks_give_the_same_labels(tmp_path):
    scene = _twin("train_a")
    clicks = io.read_clicks(config.DATA_SAMPLES / "clicks" / "train_a.json")
    kp = io.read_keypoints(config.DATA_SAMPLES / "models" / "obj_000001_keypoints.json")
    mesh = io.read_mesh(config.DATA_SAMPLES / "models" / "obj_000001.ply")
    T_move = g.make_T(g.R_from_rpy(0.0, 0.0, 1.2), [0.04, -0.03, 0.0])
    two = _doubled_with_a_move(scene, tmp_path / "twice", T_move)
    shifted = io.Clicks(clicks.obj_id, {f + 1000: kps for f, kps in clicks.frames.items()})
    seg = L.label_segments(two, [clicks, shifted], ["0-999", "1000-1999"], kp, mesh)
    one = L.label_scene_full(scene, clicks, kp, mesh)
    for part in seg.parts:
        np.testing.assert_allclose(part.keypoints, one.keypoints, atol=1e-6)
        np.testing.assert_allclose(part.T_cam_obj, one.T_cam_obj, atol=1e-7)  # cameras re-written in mm
        np.testing.assert_array_equal(part.visible, one.visible)
    np.testing.assert_allclose(seg.parts[1].T_marker_obj, T_move @ one.T_marker_obj, atol=1e-7)
    whole = L.label_scene_full(two, clicks, kp, mesh)  # one segment: the moved copy's labels are wrong
    assert np.median(L.label_errors(whole, two)["px"][len(scene.frame_ids):]) > 20


def test_lmo_segments_one_per_arrangement(lmo):
    """LM-O's table is rearranged twice (obj 10 relative to obj 6 jumps after frames 387 and 589): a segment per
    arrangement, each from simulated 2 px clicks on its own frames, labels each arrangement."""
    scene, kp, mesh, _, _, _ = lmo
    ranges, plan = [(0, 395), (396, 596), (597, 611)], [(5, 6), (5, 5), (2, 4)]  # the last shows obj 10 twice
    clicks = []
    for (a, b), (n_frames, n_kp) in zip(ranges, plan):
        cand = [f for f in scene.frame_ids if a <= f <= b]
        frames, ks = L.choose_click_frames(scene, kp, mesh, n_frames=n_frames, n_keypoints=n_kp, candidates=cand)
        clicks.append(L.simulate_clicks(scene, kp, frames, ks, noise_px=2.0, seed=0))
    seg = L.label_segments(scene, clicks, ranges, kp, mesh)
    one = L.label_errors(L.label_scene_full(scene, clicks[0], kp, mesh), scene)
    for r, part in zip(ranges, seg.parts):
        err = L.label_errors(part, scene)
        e, sel = err["px"], (one["frame_ids"] >= r[0]) & (one["frame_ids"] <= r[1])
        print(f"LM-O {r[0]}-{r[1]}: {len(err['frame_ids'])} frames with ground truth, median {np.median(e):.2f} px, "
              f"p95 {np.percentile(e, 95):.2f} px; one T_marker_obj for the video: median "
              f"{np.median(one['px'][sel]):.2f} px")
    e1, e2, e3 = (L.label_errors(p, scene)["px"] for p in seg.parts)
    assert np.median(e1) < 1.5 and np.percentile(e1, 95) < 4.5  # the label target, in both long arrangements
    assert np.median(e2) < 1.5 and np.percentile(e2, 95) < 4.5
    assert np.median(e3) < 3.5  # 2 frames 4 degrees apart: the measured 3.10 px
    assert np.median(one["px"][one["frame_ids"] > 395]) > 30  # one segment: the rearranged frames are wrong
