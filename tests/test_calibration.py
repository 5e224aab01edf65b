"""Tests of helpers.calibration (board, intrinsics, board_orientation, charuco, calibration_options, coverage,
checked_calibration, cli): synthetic boards with a known answer, OpenCV's sample set, the twin."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from helpers import calibration as C
from helpers.calibration.cli import main_calibrate
from helpers.core.camera import Camera
from helpers.core.config import GENERATED, SHARED_DATA
from helpers.core.geometry import R_z, as_camera_matrix, invert_T, look_at, make_T, undistort_pixels
from helpers.core.io import Marker, read_intrinsics, read_marker, write_image, write_intrinsics, write_marker

K_SYN = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
DIST_SYN = np.array([-0.25, 0.08, 0.0, 0.0, 0.0])
PATTERN = (9, 6)
SQUARE = 0.025
OPENCV = SHARED_DATA / "opencv_chessboard_left"
# OpenCV's samples/data/left_intrinsics.yml (see SOURCES.md there)
REF_F, REF_CX, REF_CY, REF_RMS = 535.9157, 342.2832, 235.5708, 0.3926


def render_board_image(K, T_cam_marker, pattern=(9, 6), square: float = 0.025, image_size=(640, 480), dist=None,
                       supersample: int = 3, first_square: str = "black", margin_squares: float = 1.0,
                       background: int = 128) -> np.ndarray:
    """A checkerboard seen by a known camera, for tests with a known answer: a grayscale uint8 image (h, w).

    The board has (cols + 1) x (rows + 1) squares around its inner corners (corner (col, row) at
    ``(col, row, 0) * square`` in the marker frame), a white margin of ``margin_squares`` squares, and the
    square inside corner 0 colored ``first_square``. Each pixel is undistorted with ``dist``, its ray cut with
    the board plane, and the board's color there averaged over ``supersample``^2 sub-pixels, so lens
    distortion and anti-aliasing are exact up to the sub-pixel grid.
    """
    cols, rows = C.parse_pattern(pattern)
    K = as_camera_matrix(K)
    T = np.asarray(T_cam_marker, dtype=np.float64)
    w, h = (int(x) for x in image_size)
    s = int(supersample)
    # Sub-pixel centres of the output pixels (OpenCV: integer coordinates at pixel centres).
    offs = (np.arange(s) + 0.5) / s - 0.5
    us = (np.arange(w)[:, None] + offs[None, :]).reshape(-1)
    vs = (np.arange(h)[:, None] + offs[None, :]).reshape(-1)
    uu, vv = np.meshgrid(us, vs)
    uv = np.stack([uu.reshape(-1), vv.reshape(-1)], axis=1)
    xy = undistort_pixels(uv, K, dist)
    rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
    # Ray in the marker frame: origin o, direction r; the board is z = 0.
    R, t = T[:3, :3], T[:3, 3]
    o = -R.T @ t
    r = rays @ R  # (R.T @ ray) for every ray
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -o[2] / r[:, 2]
    X = o[0] + lam * r[:, 0]
    Y = o[1] + lam * r[:, 1]
    valid = np.isfinite(lam) & (lam > 0)
    i = np.floor(X / square)  # square index: square (0, 0) spans corners (0, 0)..(1, 1)
    j = np.floor(Y / square)
    on_squares = valid & (i >= -1) & (i <= cols - 1) & (j >= -1) & (j <= rows - 1)
    m = margin_squares
    on_board = (valid & (X >= -(1 + m) * square) & (X <= (cols + m) * square)
                & (Y >= -(1 + m) * square) & (Y <= (rows + m) * square))
    dark_first = first_square == "black"
    even = ((i + j) % 2) == 0
    black = on_squares & (even == dark_first)
    val = np.full(uv.shape[0], float(background))
    val[on_board] = 255.0
    val[black] = 0.0
    img = val.reshape(h, s, w, s).mean(axis=(1, 3))
    return np.clip(np.round(img), 0, 255).astype(np.uint8)



def board_view_poses(n: int, seed: int = 0) -> list[np.ndarray]:
    """T_cam_marker of ``n`` varied views of the 9x6 board from 0.3-0.5 m."""
    rng = np.random.default_rng(seed)
    centre = np.array([4 * SQUARE, 2.5 * SQUARE, 0.0])
    poses = []
    for _ in range(n):
        eye = centre + np.array([rng.uniform(-0.25, 0.25), rng.uniform(-0.2, 0.2), -rng.uniform(0.3, 0.45)])
        target = centre + np.r_[rng.uniform(-0.04, 0.04, 2), 0.0]
        poses.append(invert_T(look_at(eye, target, up=(0.0, -1.0, 0.0))))
    return poses


def project(T, P, K=K_SYN, dist=None) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    uv, _ = cv2.projectPoints(P, rvec, T[:3, 3], K, dist)
    return uv.reshape(-1, 2)


@pytest.fixture(scope="module")
def synthetic_views():
    """Six distorted renders of the board: (images, poses)."""
    poses = board_view_poses(6)
    images = [render_board_image(K_SYN, T, PATTERN, SQUARE, dist=DIST_SYN, supersample=2) for T in poses]
    return images, poses


@pytest.fixture(scope="module")
def synthetic_folder(synthetic_views, tmp_path_factory):
    root = tmp_path_factory.mktemp("calib")
    for i, img in enumerate(synthetic_views[0]):
        write_image(root / f"{i:06d}.png", img)
    write_marker(root / "marker.json", Marker(PATTERN, SQUARE))
    return root


# --------------------------------------------------------------------------- small pieces


def test_parse_pattern_and_flags():
    assert C.parse_pattern("9x6") == (9, 6)
    assert C.parse_pattern([7, 5]) == (7, 5)
    with pytest.raises(ValueError, match="inner corners"):
        C.parse_pattern("9-6")
    with pytest.raises(ValueError, match="at least 2x2"):
        C.parse_pattern("1x6")
    assert C.calib_flags(["CALIB_FIX_ASPECT_RATIO"]) == cv2.CALIB_FIX_ASPECT_RATIO
    both = cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_ZERO_TANGENT_DIST
    assert C.calib_flags(["CALIB_FIX_ASPECT_RATIO", "CALIB_ZERO_TANGENT_DIST"]) == both
    with pytest.raises(ValueError, match="unknown calibration flag 'CALIB_NOPE'"):
        C.calib_flags(["CALIB_NOPE"])
    assert C.min_views_for(0) == 3
    assert C.min_views_for(cv2.CALIB_RATIONAL_MODEL) == 5


def test_board_object_points_by_hand():
    P = C.board_object_points((9, 6), 0.025)
    assert P.shape == (54, 3)
    np.testing.assert_allclose(P[0], [0, 0, 0])
    np.testing.assert_allclose(P[1], [0.025, 0, 0])  # col runs fastest
    np.testing.assert_allclose(P[9], [0, 0.025, 0])
    np.testing.assert_allclose(P[-1], [0.2, 0.125, 0])
    with pytest.raises(ValueError, match="square must be > 0"):
        C.board_object_points((9, 6), 0.0)


def test_fronto_parallel_corners_are_exact():
    # Board 0.5 m ahead, corner 0 at (-0.1, -0.06, 0.5): projects to (600 * -0.2 + 320, 600 * -0.12 + 240).
    T = make_T(np.eye(3), [-0.1, -0.06, 0.5])
    img = render_board_image(K_SYN, T, PATTERN, SQUARE, supersample=4)
    for method in ("sb", "classic"):
        win = None if method == "sb" else 11
        c, used = C.detect_chessboard_checked(img, PATTERN, method=method, subpix_win=win)
        assert used == method
        np.testing.assert_allclose(c[0], [200.0, 168.0], atol=0.05)
        np.testing.assert_allclose(c, project(T, C.board_object_points(PATTERN, SQUARE)), atol=0.05)
        # the paper's detection: the same corners, in the detector's own order (either end first)
        raw, _ = C.detect_chessboard(img, PATTERN, method=method, subpix_win=win)
        assert np.abs(raw - c).max() < 0.05 or np.abs(raw[::-1] - c).max() < 0.05


def test_subpix_window_is_clamped_on_a_small_board():
    # 0.5 m away a 5 mm square spans 6 px: an 11 px half-window would reach the neighbouring corners.
    T = make_T(np.eye(3), [-0.02, -0.0125, 0.5])
    img = render_board_image(K_SYN, T, PATTERN, 0.005, supersample=4, margin_squares=3.0)
    raw, _ = C.find_chessboard(C.to_gray(img), PATTERN, "sb")
    assert C.clamped_subpix_window(raw, PATTERN, 11) == 2  # 0.35 x 6 px, at least 2
    assert C.clamped_subpix_window(raw, PATTERN, 1) == 2 and C.subpix_window(None, "classic") == 5
    assert C.subpix_window(None, "sb") is None and C.subpix_window(11, "sb") == 11
    clamped, _ = C.detect_chessboard_clamped(img, PATTERN, "sb")
    fixed, _ = C.detect_chessboard(img, PATTERN, "sb")
    np.testing.assert_allclose(clamped, C.refine_corners(C.to_gray(img), raw, 2))
    np.testing.assert_allclose(fixed, C.refine_corners(C.to_gray(img), raw, 11))


@pytest.mark.parametrize("roll_deg", [0, 90, 180, 270])
def test_detection_order_is_canonical_in_every_orientation(roll_deg):
    T = make_T(R_z(np.radians(roll_deg)), [0.0, 0.0, 0.0]) @ make_T(np.eye(3), [-0.1, -0.06, 0.45])
    img = render_board_image(K_SYN, T, PATTERN, SQUARE, supersample=2)
    truth = project(T, C.board_object_points(PATTERN, SQUARE))
    for method in ("sb", "classic"):
        c, _ = C.detect_chessboard_checked(img, PATTERN, method=method)
        assert c is not None, f"{method} missed the board at roll {roll_deg}"
        assert np.abs(c - truth).max() < 0.3, f"{method} order wrong at roll {roll_deg} deg"
        # The raw order may be either; the color test tells them apart.
        assert C.board_orientation(img, c, PATTERN) > 0.3
        assert C.board_orientation(img, c[::-1], PATTERN) < -0.3


def test_canonical_order_on_a_symmetric_board_is_undecided():
    T = make_T(np.eye(3), [-0.08, -0.05, 0.45])
    img = render_board_image(K_SYN, T, (7, 5), SQUARE, supersample=2)
    c, _ = C.detect_chessboard(img, (7, 5))
    _, flipped, decided = C.canonical_corner_order(img, c, (7, 5))
    assert not decided and not flipped
    with pytest.raises(ValueError, match="first_square"):
        C.canonical_corner_order(img, c, (7, 5), first_square="red")


def test_view_rms_and_reprojection_errors_by_hand():
    assert C.view_rms([3.0, 4.0]) == pytest.approx(np.sqrt(12.5))
    P = C.board_object_points((3, 3), 0.1)
    T = make_T(np.eye(3), [0, 0, 1.0])
    uv = project(T, P) + np.array([1.0, 0.0])  # every pixel 1 px off
    e = C.reprojection_errors(P, uv, np.zeros(3), [0, 0, 1.0], K_SYN, None)
    np.testing.assert_allclose(e, 1.0, atol=1e-9)
    with pytest.raises(ValueError, match="at least one"):
        C.view_rms([])


def test_coverage_map_by_hand():
    counts = C.coverage_map([np.array([[0.0, 0.0], [639.0, 479.0]]), np.array([[330.0, 250.0]])], (640, 480), (4, 3))
    expected = np.zeros((3, 4), int)
    expected[0, 0] = expected[2, 3] = expected[1, 2] = 1
    np.testing.assert_array_equal(counts, expected)
    rep = C.coverage_report(counts)
    assert rep["fraction"] == pytest.approx(3 / 12)
    assert rep["border_fraction"] == pytest.approx(2 / 10)  # 10 border cells in a 3 x 4 grid


# --------------------------------------------------------------------------- calibration on synthetic views


def test_calibration_recovers_known_camera(synthetic_folder):
    views, size = C.detect_views_checked(synthetic_folder, PATTERN, SQUARE)
    assert size == (640, 480) and all(v.status == "found" for v in views)
    res = C.calibrate_checked(views, size, flags=(), pattern=PATTERN, square=SQUARE)
    assert abs(res.K[0, 0] / 600.0 - 1) < 0.005 and abs(res.K[1, 1] / 600.0 - 1) < 0.005
    assert abs(res.K[0, 2] - 320) < 2 and abs(res.K[1, 2] - 240) < 2
    assert abs(res.dist[0] - DIST_SYN[0]) < 0.02
    assert res.rms < 0.3
    # The overall RMS is the per-view RMS pooled over all points (all views have 54 corners).
    assert res.rms == pytest.approx(np.sqrt(np.mean(res.per_view_rms**2)), rel=1e-3)
    assert "view" in res.table() and "000000.png" in res.table()
    # The paper's path, detector order and a fixed window, lands on the same camera.
    views, size = C.detect_views(synthetic_folder, PATTERN, SQUARE)
    paper = C.calibrate(views, size, pattern=PATTERN, square=SQUARE)
    assert all(v.status == "used" for v in paper.views) and paper.warnings == []
    assert abs(paper.K[0, 0] / 600.0 - 1) < 0.005 and abs(paper.K[0, 2] - 320) < 2 and paper.rms < 0.3


def test_outlier_view_is_rejected_with_reason(synthetic_views):
    images, _ = synthetic_views
    views = []
    for i, img in enumerate(images):
        c, m = C.detect_chessboard_checked(img, PATTERN)
        views.append(C.ViewDetection(f"v{i}.png", "found", "", c, C.board_object_points(PATTERN, SQUARE), None, m))
    rng = np.random.default_rng(3)
    views[2].corners = views[2].corners + rng.normal(0, 3.0, views[2].corners.shape)  # a bad detection
    res = C.calibrate_checked(views, (640, 480), flags=())
    assert [v.status for v in res.views] == ["used", "used", "rejected", "used", "used", "used"]
    assert "outlier" in res.views[2].reason and "median" in res.views[2].reason
    assert res.views[2].rms > 2.0
    assert abs(res.K[0, 0] / 600.0 - 1) < 0.005
    kept = C.calibrate_checked(views, (640, 480), flags=(), reject_outliers=False)
    assert all(v.status == "used" for v in kept.views) and kept.rms > res.rms
    paper = C.calibrate(views, (640, 480))  # the paper's calibration keeps every view
    np.testing.assert_array_equal(paper.K, kept.K)
    again = C.calibrate_checked(res.views, (640, 480), flags=0)  # a rejected view is reconsidered, and rejected again
    assert [v.status for v in again.views] == [v.status for v in res.views]
    assert views[2].status == "found"  # the caller's list is not modified


def test_too_few_views_is_an_error(synthetic_views):
    images, _ = synthetic_views
    views = []
    for i, img in enumerate(images[:2]):
        c, m = C.detect_chessboard(img, PATTERN)
        views.append(C.ViewDetection(f"v{i}.png", "found", "", c, C.board_object_points(PATTERN, SQUARE), None, m))
    with pytest.raises(ValueError, match="found in 2 of 2 images.*at least 3 views"):
        C.calibrate(views, (640, 480))
    with pytest.raises(ValueError, match="at least 5 views"):
        C.calibrate_views([v.object_points for v in views] * 2, [v.corners for v in views] * 2, (640, 480),
                          cv2.CALIB_RATIONAL_MODEL)


def test_bad_folders(tmp_path, synthetic_views):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        C.detect_views(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="holds no image files"):
        C.detect_views(tmp_path / "empty")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "broken.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="none of the 1 image files could be read"):
        C.detect_views(bad)
    write_image(bad / "gray.png", np.full((480, 640), 128, np.uint8))
    with pytest.raises(ValueError, match="found in none of the 2 images.*inner corners"):
        C.detect_views(bad)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    write_image(mixed / "a.png", synthetic_views[0][0])
    write_image(mixed / "b.png", cv2.resize(synthetic_views[0][1], (320, 240)))
    (mixed / "c.png").write_bytes(b"\x89PNG broken")
    views, size = C.detect_views(mixed, PATTERN, SQUARE)
    st = {v.name: (v.status, v.reason) for v in views}
    assert size == (640, 480)
    assert st["a.png"][0] == "found"
    assert st["b.png"][0] == "wrong_size" and "b.png is 320x240" in st["b.png"][1]
    assert st["c.png"][0] == "unreadable" and "c.png" in st["c.png"][1]


def test_undistortion_straightens_the_board(synthetic_views):
    images, poses = synthetic_views
    K_new, _ = cv2.getOptimalNewCameraMatrix(K_SYN, DIST_SYN, (640, 480), 0.0)
    und = cv2.undistort(images[0], K_SYN, DIST_SYN, None, K_new)
    assert und.shape == images[0].shape
    c, _ = C.detect_chessboard_checked(und, PATTERN)
    ideal = project(poses[0], C.board_object_points(PATTERN, SQUARE), K_new, None)
    assert np.sqrt(np.mean(np.sum((c - ideal) ** 2, axis=1))) < 0.4
    raw, _ = C.detect_chessboard_checked(images[0], PATTERN)
    assert np.sqrt(np.mean(np.sum((raw - project(poses[0], C.board_object_points(PATTERN, SQUARE))) ** 2, 1))) > 2.0


def test_save_and_load_round_trip(tmp_path, synthetic_folder):
    views, size = C.detect_views_checked(synthetic_folder, PATTERN, SQUARE)
    res = C.calibrate_checked(views, size, flags=("CALIB_FIX_ASPECT_RATIO",), pattern=PATTERN, square=SQUARE)
    assert res.K[0, 0] == pytest.approx(res.K[1, 1])
    path = write_intrinsics(tmp_path / "intr.yml", res.to_intrinsics())
    intr = read_intrinsics(path)
    np.testing.assert_allclose(intr.K, res.K, rtol=1e-12)
    np.testing.assert_allclose(intr.dist, res.dist, rtol=1e-12)
    assert (intr.width, intr.height) == (640, 480) and intr.rms == pytest.approx(res.rms)
    np.testing.assert_allclose(intr.extra["per_view_reprojection_errors"].reshape(-1), res.per_view_rms, rtol=1e-9)
    assert intr.extra["extrinsic_parameters"].shape == (6, 6)
    assert intr.extra["board_width"] == 9 and intr.extra["nframes"] == 6
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)  # OpenCV itself reads it
    assert fs.getNode("camera_matrix").mat().shape == (3, 3)
    fs.release()
    with pytest.raises(FileExistsError):
        write_intrinsics(path, res.to_intrinsics())


def test_cli_calibrate(tmp_path, synthetic_folder, capsys):
    out = tmp_path / "intrinsics.yml"
    assert main_calibrate([str(synthetic_folder), "--out", str(out), "--fix-aspect"]) == 0  # pattern from marker.json
    text = capsys.readouterr().out
    assert "RMS reprojection error" in text and "fx=" in text and "000005.png" in text
    intr = read_intrinsics(out)
    assert abs(intr.K[0, 0] / 600 - 1) < 0.005
    with pytest.raises(FileExistsError, match="--overwrite"):
        main_calibrate([str(synthetic_folder), "--out", str(out)])
    assert main_calibrate([str(synthetic_folder), "--out", str(out), "--overwrite", "--pattern", "9x6",
                           "--square-mm", "25", "--zero-tangent"]) == 0
    assert np.all(read_intrinsics(out).dist[2:4] == 0)


# --------------------------------------------------------------------------- ChArUco


def _charuco_view(board, T, K=K_SYN, size=(640, 480), px_per_m=4000.0, ss=4):
    """Warp generateImage's board picture into a pinhole camera at T_cam_marker (marker frame = inner corner 0),
    rendered ``ss`` times larger and averaged down so the edges are anti-aliased."""
    sx, sy = board.getChessboardSize()
    sq = board.getSquareLength()
    wpx, hpx = int(round(sx * sq * px_per_m)), int(round(sy * sq * px_per_m))
    pic = board.generateImage((wpx, hpx), marginSize=0, borderBits=1)
    # picture pixel (x, y) -> marker frame; pixel centres sit half a pixel inside the picture's edge
    S = np.array([[1 / px_per_m, 0, 0.5 / px_per_m - sq], [0, 1 / px_per_m, 0.5 / px_per_m - sq], [0, 0, 1]])
    A = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1]])  # camera px -> supersampled px
    H = A @ K @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ S
    big = cv2.warpPerspective(pic, H, (size[0] * ss, size[1] * ss), flags=cv2.INTER_LINEAR, borderValue=200)
    return cv2.resize(big, size, interpolation=cv2.INTER_AREA)


def test_charuco_detection_partial_board_and_calibration():
    board = C.make_charuco_board((7, 5), 0.03, 0.022, "DICT_4X4_50")
    P_all = C.charuco_object_points(board)
    assert P_all.shape == (24, 3)
    np.testing.assert_allclose(P_all[0], [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(P_all[1], [0.03, 0, 0], atol=1e-12)
    centre = np.array([2.5 * 0.03, 1.5 * 0.03, 0])
    rng = np.random.default_rng(5)
    obj, img = [], []
    for k in range(5):
        eye = centre + np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.12, 0.12), -rng.uniform(0.3, 0.4)])
        T = invert_T(look_at(eye, centre, up=(0.0, -1.0, 0.0)))
        view = _charuco_view(board, T)
        if k == 0:  # hide the left part of the board: still found, with the right ids
            truth = project(T, P_all)
            view = view.copy()
            view[:, : int(np.median(truth[:, 0]))] = 200
        c, ids = C.detect_charuco(view, board)
        assert c is not None
        # corners next to the hidden part are pulled a little by the cut
        np.testing.assert_allclose(c, project(T, C.charuco_object_points(board, ids)), atol=1.0 if k == 0 else 0.3)
        if k == 0:
            assert 6 <= len(ids) < 24
        obj.append(C.charuco_object_points(board, ids))
        img.append(c)
    res = C.calibrate_views(obj, img, (640, 480), C.calib_flags(["CALIB_ZERO_TANGENT_DIST", "CALIB_FIX_K3"]))
    assert abs(res["K"][0, 0] / 600 - 1) < 0.01 and abs(res["K"][0, 2] - 320) < 3
    with pytest.raises(ValueError, match="marker < square"):
        C.make_charuco_board((7, 5), 0.03, 0.04)
    with pytest.raises(ValueError, match="unknown ArUco dictionary"):
        C.make_charuco_board((7, 5), 0.03, 0.02, "DICT_NOPE")


def test_charuco_cli_and_old_opencv_message(tmp_path, monkeypatch, capsys):
    board = C.make_charuco_board((7, 5), 0.03, 0.022, "DICT_4X4_50")
    centre = np.array([2.5 * 0.03, 1.5 * 0.03, 0])
    rng = np.random.default_rng(8)
    for k in range(4):
        eye = centre + np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.12, 0.12), -rng.uniform(0.3, 0.4)])
        T = invert_T(look_at(eye, centre, up=(0.0, -1.0, 0.0)))
        write_image(tmp_path / f"{k:06d}.png", _charuco_view(board, T))
    out = tmp_path / "intr.yml"
    args = [str(tmp_path), "--charuco", "--pattern", "7x5", "--square-mm", "30", "--marker-mm", "22",
            "--zero-tangent", "--out", str(out)]
    assert main_calibrate(args) == 0
    assert "4 views" in capsys.readouterr().out and abs(read_intrinsics(out).K[0, 0] / 600 - 1) < 0.02
    with pytest.raises(ValueError, match="--marker-mm"):
        main_calibrate([str(tmp_path), "--charuco", "--pattern", "7x5", "--square-mm", "30",
                        "--out", str(tmp_path / "x")])
    monkeypatch.delattr(cv2.aruco, "CharucoDetector")  # as on OpenCV < 4.7
    with pytest.raises(ValueError, match="OpenCV >= 4.7"):
        C.make_charuco_board((7, 5), 0.03, 0.022)


# --------------------------------------------------------------------------- OpenCV's sample set (real data)


def _opencv_views(detect_views, **kw):
    if not (OPENCV / "images").is_dir():
        pytest.skip(f"OpenCV sample images {OPENCV / 'images'} absent")
    return detect_views(OPENCV / "images", PATTERN, SQUARE, **kw)


def test_opencv_reference_reproduced():
    # OpenCV's sample settings, the paper's functions: findChessboardCorners + cornerSubPix with a fixed 11 px
    # half-window, one cv2.calibrateCamera from every view.
    views, size = _opencv_views(C.detect_views, method="classic", subpix_win=11)
    assert len(views) == 13 and all(v.status == "found" for v in views)
    res = C.calibrate(views, size, cv2.CALIB_FIX_ASPECT_RATIO)
    fx, fy, cx, cy = res.K[0, 0], res.K[1, 1], res.K[0, 2], res.K[1, 2]
    assert fx == pytest.approx(fy)
    assert abs(fx / REF_F - 1) < 0.005, fx
    assert abs(cx - REF_CX) < 2 and abs(cy - REF_CY) < 2, (cx, cy)
    assert abs(res.rms - REF_RMS) < 0.05, res.rms
    # OpenCV's own reference has left02 at 1.18 px, six times the median: the rejection rule flags it.
    rej = C.calibrate_checked(views, size, flags=("CALIB_FIX_ASPECT_RATIO",))
    assert [v.name for v in rej.views if v.status == "rejected"] == ["left02.jpg"]
    fixed, _ = _opencv_views(C.detect_views_checked, method="classic", subpix_win=11, clamp_window=False)
    np.testing.assert_array_equal(C.calibrate_checked(fixed, size, flags=("CALIB_FIX_ASPECT_RATIO",)).K, rej.K)


def test_opencv_default_pipeline():
    # SB detector and a window that stays clear of the neighbouring corners: left02 is no longer an outlier.
    views, size = _opencv_views(C.detect_views_checked)
    res = C.calibrate_checked(views, size, flags=("CALIB_FIX_ASPECT_RATIO",))
    assert all(v.status == "used" for v in res.views)
    assert res.per_view_rms.max() < 0.5 and res.rms < REF_RMS
    assert abs(res.K[0, 0] / REF_F - 1) < 0.01
    assert abs(res.K[0, 2] - REF_CX) < 2 and abs(res.K[1, 2] - REF_CY) < 2


# --------------------------------------------------------------------------- the twin


def test_twin_calibration_within_half_a_percent():
    if not (GENERATED / ".complete").is_file():
        pytest.skip(f"twin samples {GENERATED} absent (run `python -m helpers samples`)")
    gt: Camera = read_intrinsics(GENERATED / "calibration" / "intrinsics_gt.yml")
    m = read_marker(GENERATED / "calibration" / "marker.json")
    views, size = C.detect_views_checked(GENERATED / "calibration", m.inner_corners, m.square)
    assert size == (gt.width, gt.height)
    res = C.calibrate_checked(views, size, flags=())
    for i, j in ((0, 0), (1, 1)):
        assert abs(res.K[i, j] / gt.K[i, j] - 1) < 0.005, (res.K, gt.K)
    for i in (0, 1):
        assert abs(res.K[i, 2] / gt.K[i, 2] - 1) < 0.005, (res.K, gt.K)
