"""Tests of helpers.calibration.markers, .checked_markers and .board_orientation: T_cam_marker per frame,
statuses, the 180-degree flip, scene files, the targets."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_calibration import render_board_image

from helpers import calibration as C
from helpers.calibration.cli import main_marker_poses
from helpers.core.camera import Camera
from helpers.core.config import GENERATED, SHARED_DATA
from helpers.core.geometry import R_x, R_z, T_from_rvec_tvec, invert_T, look_at, make_T, rotation_error_deg
from helpers.core.io import (
    Marker,
    read_intrinsics,
    read_marker,
    read_scene_camera,
    write_image,
    write_intrinsics,
    write_marker,
    write_scene_camera,
)

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])
MARKER = Marker((9, 6), 0.025)
OPENCV = SHARED_DATA / "opencv_chessboard_left"


def orbit_poses(n: int, pattern=(9, 6), square=0.025, radius=0.45, sweep_deg=120.0) -> list[np.ndarray]:
    """T_cam_marker of a camera circling the board from above, as in a capture video."""
    cols, rows = pattern
    centre = np.array([(cols - 1) * square / 2, (rows - 1) * square / 2, 0.0])
    poses = []
    for a in np.radians(np.linspace(-sweep_deg / 2, sweep_deg / 2, n)):
        eye = centre + radius * np.array([0.6 * np.sin(a), 0.6 * np.cos(a), -0.8])
        poses.append(invert_T(look_at(eye, centre, up=(0.0, 0.0, -1.0))))
    return poses


def errors(T_est, T_gt):
    return np.linalg.norm(T_est[:3, 3] - T_gt[:3, 3]), rotation_error_deg(T_gt[:3, :3], T_est[:3, :3])


def test_flip_transform_is_the_corner_reversal():
    F = C.flip_transform((9, 6), 0.025)
    np.testing.assert_allclose(F @ F, np.eye(4), atol=1e-12)
    P = C.board_object_points((9, 6), 0.025)
    P_h = np.c_[P, np.ones(len(P))]
    np.testing.assert_allclose((P_h @ F.T)[:, :3], P[::-1], atol=1e-12)  # corner k -> corner N-1-k


@settings(max_examples=25, deadline=None)
@given(roll=st.floats(-np.pi, np.pi), tilt=st.floats(-0.6, 0.6), x=st.floats(-0.1, 0.1), z=st.floats(0.3, 1.5))
def test_board_pose_property_exact_and_flip_relation(roll, tilt, x, z):
    # Any board pose in view is recovered from exact pixels, and the reversed list gives T @ T_F.
    T = make_T(R_z(roll) @ R_x(tilt), [x - 0.1, -0.06, z])
    P = C.board_object_points((9, 6), 0.025)
    uv = cv2.projectPoints(P, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, None)[0].reshape(-1, 2)
    T_est, rms = C.board_pose(uv, P, K)
    np.testing.assert_allclose(T_est, T, atol=1e-6)
    T_rev, rms_rev = C.board_pose(uv[::-1], P, K)
    np.testing.assert_allclose(T_rev, T @ C.flip_transform((9, 6), 0.025), atol=1e-6)
    assert rms < 1e-6 and rms_rev < 1e-6


def test_board_pose_exact_on_perfect_projections():
    T = make_T(R_x(0.4) @ R_z(0.3), [-0.1, -0.05, 0.5])
    P = C.board_object_points((9, 6), 0.025)
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    uv = cv2.projectPoints(P, rvec, T[:3, 3], K, DIST)[0].reshape(-1, 2)
    T_est, rms = C.board_pose(uv, P, K, DIST)
    np.testing.assert_allclose(T_est, T, atol=1e-8)
    assert rms < 1e-6
    with pytest.raises(ValueError, match=">= 4 matching points"):
        C.board_pose(uv[:3], P[:3], K)
    with pytest.raises(ValueError, match="z = 0"):
        C.board_pose(uv, P + [0, 0, 0.01], K)


def test_frame_pose_in_every_roll_and_flip_guard():
    # Whatever order a detector returns, the pose must be the true one (the color test undoes reversals).
    truth = orbit_poses(1)[0]
    F = C.flip_transform((9, 6), 0.025)
    flipped_seen = False
    for roll in (0.0, 90.0, 180.0, 270.0):
        T = make_T(R_z(np.radians(roll)), [0, 0, 0]) @ truth
        img = render_board_image(K, T, (9, 6), 0.025, dist=DIST, supersample=2)
        for method in ("sb", "classic"):
            p = C.estimate_frame_pose_checked(img, MARKER, K, DIST, method=method)
            assert p.status == "found" and p.orientation == "color", (roll, method, p.reason)
            dt, dr = errors(p.T_cam_marker, T)
            assert dt < 1e-3 and dr < 0.1, (roll, method, dt, dr)
            flipped_seen |= p.flipped
            # The paper's pose keeps the detector's order: the true pose, or the true one turned by 180 degrees.
            q = C.estimate_frame_pose(img, MARKER, K, DIST, method=method)
            assert q.status == "found" and q.orientation == "as detected" and not q.flipped
            want = T @ F if p.flipped else T
            assert errors(q.T_cam_marker, want)[1] < 0.1, (roll, method)
    assert flipped_seen, "no detector returned a reversed order: the guard was not exercised"


def test_rejected_frames_have_reasons():
    blank = np.full((480, 640), 128, np.uint8)
    for estimate in (C.estimate_frame_pose, C.estimate_frame_pose_checked):
        p = estimate(blank, MARKER, K, DIST, frame_id=7)
        assert (p.frame_id, p.status, p.reason, p.T_cam_marker) == (7, "rejected", "board not detected", None)
    with pytest.raises(ValueError, match="marker type must be 'checkerboard' or 'charuco'"):
        C.estimate_frame_pose_checked(blank, Marker((9, 6), 0.025, "dots"), K, DIST)
    with pytest.raises(ValueError, match="reads a checkerboard"):
        C.estimate_frame_pose(blank, Marker((6, 4), 0.03, "charuco", {"marker_mm": 22.0}), K, DIST)
    img = render_board_image(K, orbit_poses(1)[0], dist=DIST, supersample=2)
    wrong = np.array([0.8, 0.0, 0.0, 0.0, 0.0])  # a badly wrong lens model: large residuals
    assert C.estimate_frame_pose(img, MARKER, K, wrong).status == "found"  # the paper's pose has no RMS limit
    p = C.estimate_frame_pose_checked(img, MARKER, K, wrong, max_rms_px=0.5)
    assert p.status == "rejected" and "reprojection RMS" in p.reason and p.T_cam_marker is None
    assert p.to_json()["reprojection_rms_px"] > 0.5


def _pose(fid, T, orientation="color"):
    return C.MarkerPose(fid, "found", "", T, 0.1, 54, 54, np.zeros((54, 2)), None, False, orientation)


def test_temporal_guard_rejects_a_flip_and_orients_undecided_frames():
    poses = orbit_poses(5)
    F = C.flip_transform((9, 6), 0.025)
    seq = [_pose(i, T) for i, T in enumerate(poses)]
    seq[2].T_cam_marker = poses[2] @ F  # a flip that slipped past the color test
    seq[3] = _pose(3, poses[3] @ F, orientation="as detected")  # undecided, reversed
    C.resolve_orientations(seq, MARKER)
    assert seq[2].status == "rejected" and "180-degree" in seq[2].reason and seq[2].T_cam_marker is None
    assert seq[3].status == "partial" and seq[3].orientation == "neighbours" and seq[3].flipped
    np.testing.assert_allclose(seq[3].T_cam_marker, poses[3], atol=1e-9)
    assert [p.status for p in seq] == ["found", "found", "rejected", "partial", "found"]


def test_symmetric_board_video_follows_its_first_frame():
    # A 7x5 board looks the same turned by 180 degrees: the colors cannot decide, the video can.
    marker = Marker((7, 5), 0.025)
    poses = orbit_poses(4, (7, 5), sweep_deg=60)
    frames = [(i * 3, render_board_image(K, T, (7, 5), 0.025, dist=DIST, supersample=2))
              for i, T in enumerate(poses)]
    est = C.estimate_poses_checked(frames, marker, K, DIST)
    assert list(est) == [0, 3, 6, 9]  # ids kept, not assumed contiguous
    F = C.flip_transform((7, 5), 0.025)
    first = est[0].T_cam_marker
    ref = poses[0] if errors(first, poses[0])[1] < 1 else poses[0] @ F  # the first frame fixes the order
    k = 0 if ref is poses[0] else 1
    for i, T in enumerate(poses):
        p = est[i * 3]
        assert p.status == "partial" and p.orientation == ("as detected" if i == 0 else "neighbours")
        want = T if k == 0 else T @ F
        assert errors(p.T_cam_marker, want)[1] < 0.1


def test_charuco_frame_pose_and_partial_status():
    board = C.make_charuco_board((7, 5), 0.03, 0.022)
    marker = Marker((6, 4), 0.03, "charuco", {"marker_mm": 22.0, "dictionary": "DICT_4X4_50", "squares": [7, 5]})
    T = orbit_poses(1, (6, 4), 0.03, radius=0.4)[0]
    sx, sy = board.getChessboardSize()
    ppm, ss = 4000.0, 4
    pic = board.generateImage((int(sx * 0.03 * ppm), int(sy * 0.03 * ppm)), marginSize=0, borderBits=1)
    S = np.array([[1 / ppm, 0, 0.5 / ppm - 0.03], [0, 1 / ppm, 0.5 / ppm - 0.03], [0, 0, 1]])
    A = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1]])
    H = A @ K @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ S
    img = cv2.resize(cv2.warpPerspective(pic, H, (640 * ss, 480 * ss), borderValue=200), (640, 480),
                     interpolation=cv2.INTER_AREA)
    p = C.estimate_frame_pose_checked(img, marker, K, None)
    assert p.status == "found" and p.orientation == "ids" and p.n_corners == 24
    assert len(C.marker_object_points_checked(marker)) == 24
    dt, dr = errors(p.T_cam_marker, T)
    assert dt < 2e-3 and dr < 0.3
    half = img.copy()
    half[:, :300] = 200
    q = C.estimate_frame_pose_checked(half, marker, K, None)
    assert q.status == "partial" and "of 24 corners" in q.reason
    assert errors(q.T_cam_marker, T)[0] < 3e-3


@pytest.fixture(scope="module")
def tiny_scene(tmp_path_factory):
    """A 4-frame scene (ids 0, 5, 10, 15; frame 10 without the board) with GT in scene_camera.json."""
    root = tmp_path_factory.mktemp("scene")
    poses = orbit_poses(4)
    cams = {}
    for fid, T in zip((0, 5, 10, 15), poses, strict=True):
        img = render_board_image(K, T, dist=DIST, supersample=2)
        if fid == 10:
            img[:] = 128
        write_image(root / "rgb" / f"{fid:06d}.png", np.dstack([img] * 3))
        write_image(root / "depth" / f"{fid:06d}.png", np.zeros((480, 640), np.uint16))
        cams[fid] = Camera(K=K, T_cam_marker=T, dist=DIST)
    write_scene_camera(root / "scene_camera.json", cams)
    write_marker(root / "marker.json", MARKER)
    write_intrinsics(root.parent / "intr.yml", Camera(K=K, dist=DIST, width=640, height=480, rms=0.1))
    return root, dict(zip((0, 5, 10, 15), poses, strict=True))


def test_cli_marker_poses(tiny_scene, tmp_path, capsys):
    scene, gt = tiny_scene
    intr = scene.parent / "intr.yml"
    out = tmp_path / "poses"
    assert main_marker_poses([str(scene), "--intrinsics", str(intr), "--out", str(out)]) == 0
    assert "3 found, 0 partial, 1 rejected" in capsys.readouterr().out
    cams = read_scene_camera(out / "scene_camera.json")
    assert list(cams) == [0, 5, 10, 15]
    assert cams[10].T_cam_marker is None and cams[10].extra["marker_status"] == "rejected"
    for fid in (0, 5, 15):
        dt, dr = errors(cams[fid].T_cam_marker, gt[fid])
        assert dt < 1e-3 and dr < 0.1
        np.testing.assert_allclose(cams[fid].K, K)
        np.testing.assert_allclose(cams[fid].dist, DIST)
    status = json.loads((out / "marker_status.json").read_text())
    assert status["frames"]["10"]["status"] == "rejected" and status["frames"]["10"]["reason"] == "board not detected"
    assert status["frames"]["0"]["reprojection_rms_px"] < 0.3
    assert (out / "rgb").is_symlink() and (out / "depth").is_symlink() and (out / "marker.json").is_file()
    assert read_marker(out / "marker.json") == MARKER
    with pytest.raises(FileExistsError, match="--overwrite"):
        main_marker_poses([str(scene), "--intrinsics", str(intr), "--out", str(out)])
    with pytest.raises(FileExistsError, match="scene_camera.json exists.*--out"):
        main_marker_poses([str(scene), "--intrinsics", str(intr)])  # never silently replaces the source's poses
    assert main_marker_poses([str(scene), "--intrinsics", str(intr), "--out", str(out), "--overwrite"]) == 0
    # The paper's writer: the poses as a BOP scene, without the marker-status report.
    paper = C.write_marker_poses(tmp_path / "paper", C.estimate_scene_poses(scene, K, DIST), K, DIST, scene)
    assert read_scene_camera(paper / "scene_camera.json")[10].T_cam_marker is None
    assert not (paper / "marker_status.json").exists() and (paper / "marker.json").is_file()
    assert C.scene_depth_scales(scene) == {0: 1.0, 5: 1.0, 10: 1.0, 15: 1.0} and C.scene_depth_scales(tmp_path) == {}


def test_unreadable_frame_is_rejected_not_fatal(tiny_scene, tmp_path):
    scene, _ = tiny_scene
    broken = tmp_path / "broken"
    (broken / "rgb").mkdir(parents=True)
    for fid in (0, 5):
        (broken / "rgb" / f"{fid:06d}.png").write_bytes((scene / "rgb" / f"{fid:06d}.png").read_bytes())
    (broken / "rgb" / "000005.png").write_bytes(b"garbage")
    for estimate in (C.estimate_scene_poses, C.estimate_scene_poses_checked):
        est = estimate(broken, K, DIST, MARKER)
        assert est[0].status == "found"
        assert est[5].status == "rejected" and est[5].reason == "image could not be read"
    with pytest.raises(FileNotFoundError, match="marker.json does not exist; pass marker="):
        C.estimate_scene_poses_checked(broken, K, DIST)


def test_cli_bad_input(tmp_path, tiny_scene):
    scene, _ = tiny_scene
    intr = scene.parent / "intr.yml"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        main_marker_poses([str(tmp_path / "nope"), "--intrinsics", str(intr)])
    bare = tmp_path / "bare"
    (bare / "rgb").mkdir(parents=True)
    with pytest.raises(ValueError, match="marker.json does not exist; give --pattern"):
        main_marker_poses([str(bare), "--intrinsics", str(intr)])
    with pytest.raises(FileNotFoundError, match="holds no images"):
        main_marker_poses([str(bare), "--intrinsics", str(intr), "--pattern", "9x6", "--square-mm", "25"])
    (bare / "rgb" / "000003.png").write_bytes((scene / "rgb" / "000005.png").read_bytes())  # no marker.json
    assert main_marker_poses([str(bare), "--intrinsics", str(intr), "--pattern", "9x6", "--square-mm", "25",
                   "--out", str(tmp_path / "bare_out")]) == 0
    assert read_marker(tmp_path / "bare_out" / "marker.json") == MARKER
    assert read_scene_camera(tmp_path / "bare_out" / "scene_camera.json")[3].T_cam_marker is not None
    small = tmp_path / "small"
    write_intrinsics(small / "intr.yml", Camera(K=K, dist=DIST, width=320, height=240))
    with pytest.raises(ValueError, match="calibrated at 320x240"):
        main_marker_poses([str(scene), "--intrinsics", str(small / "intr.yml"), "--out", str(tmp_path / "o")])


def test_pose_errors():
    a = make_T(np.eye(3), [0, 0, 1.0])
    b = make_T(R_z(np.radians(2.0)), [0.001, 0, 1.0])
    e = C.pose_errors({3: b, 4: None}, {3: a, 4: a})
    assert list(e["frame_ids"]) == [3]
    assert e["t_err_m"][0] == pytest.approx(0.001) and e["r_err_deg"][0] == pytest.approx(2.0)


# --------------------------------------------------------------------------- OpenCV's published extrinsics


def test_opencv_reference_extrinsics():
    ref = OPENCV / "reference" / "left_intrinsics.yml"
    if not ref.is_file():
        pytest.skip(f"OpenCV reference {ref} absent")
    fs = cv2.FileStorage(str(ref), cv2.FILE_STORAGE_READ)
    K_ref, d_ref = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat().reshape(-1)
    ext = fs.getNode("extrinsic_parameters").mat()
    fs.release()
    names = [f"left{i:02d}.jpg" for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)]
    P = C.board_object_points((9, 6), 0.025)
    for k, name in enumerate(names):
        img = cv2.imread(str(OPENCV / "images" / name), cv2.IMREAD_GRAYSCALE)
        # OpenCV's sample detection (classic, 11 px cornerSubPix window) gave the reference
        c, _ = C.detect_chessboard(img, (9, 6), "classic", 11)  # the paper's detection
        T, _ = C.board_pose(c, P, K_ref, d_ref)
        dt, dr = errors(T, T_from_rvec_tvec(ext[k, :3], ext[k, 3:]))
        assert dt < 1e-3 and np.radians(dr) < 2e-3, (name, dt, dr)
        p = C.estimate_frame_pose_checked(img, MARKER, K_ref, d_ref)  # default detector: same frame, same order
        assert p.status == "found" and errors(p.T_cam_marker, T)[0] < 2e-3


# --------------------------------------------------------------------------- the twin


def _twin_scenes():
    if not (GENERATED / ".complete").is_file():
        pytest.skip(f"twin samples {GENERATED} absent (run `python -m helpers samples`)")
    return sorted(p for p in GENERATED.iterdir() if (p / "scene_camera.json").is_file() and (p / "rgb").is_dir())


def test_twin_marker_poses_against_ground_truth():
    # The marker-pose stage alone: the twin's true intrinsics, a training video and one with a hidden board.
    scenes = {p.name: p for p in _twin_scenes()}
    intr = read_intrinsics(GENERATED / "calibration" / "intrinsics_gt.yml")
    for name in ("train_a", "val_bg2"):
        if name not in scenes:
            pytest.fail(f"scene {name} missing from {GENERATED}")
        gt = read_scene_camera(scenes[name] / "scene_camera.json")
        est = C.estimate_scene_poses_checked(scenes[name], intr.K, intr.dist)
        e = C.pose_errors(est, gt)
        assert len(e["frame_ids"]) >= 0.8 * len(gt), f"{name}: poses in only {len(e['frame_ids'])} frames"
        assert np.median(e["t_err_m"]) < 1e-3 and np.median(e["r_err_deg"]) < 0.1, name
        assert e["r_err_deg"].max() < 1.0, f"{name}: a flipped pose survived"
        assert all(p.status in C.STATUSES and (p.has_pose or p.reason) for p in est.values())


def test_twin_marker_poses_with_calibrated_intrinsics():
    # The pipeline: calibrate from the twin's calibration images, then the marker poses.
    # Both modes render the same 15 calibration views: with 10, fx is known only to ~0.1 % (about 1.5 mm).
    _twin_scenes()
    m = read_marker(GENERATED / "calibration" / "marker.json")
    views, size = C.detect_views_checked(GENERATED / "calibration", m.inner_corners, m.square)
    res = C.calibrate_checked(views, size, flags=())
    scene = GENERATED / "train_a"
    est = C.estimate_scene_poses_checked(scene, res.K, res.dist)
    e = C.pose_errors(est, read_scene_camera(scene / "scene_camera.json"))
    assert np.median(e["t_err_m"]) < 1e-3 and np.median(e["r_err_deg"]) < 0.1
    assert e["r_err_deg"].max() < 1.0


def test_board_pose_survives_ippe_nan_case():
    # OpenCV 5.1's IPPE returns NaN for these exact, near-fronto-parallel corners; the fallback must not.
    T = make_T(R_x(0.1530774420743679), [-0.1, -0.06, 0.875])
    P = C.board_object_points((9, 6), 0.025)
    uv = cv2.projectPoints(P, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, None)[0].reshape(-1, 2)
    T_est, rms = C.board_pose(uv, P, K)
    np.testing.assert_allclose(T_est, T, atol=1e-6)
    assert rms < 1e-6
