"""Tests of the triangulation: Eq. 3 by hand, against OpenCV's DLT, its covariance, and bad input."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers.core import geometry as g
from helpers.labeling.triangulation import triangulate_clicks, triangulate_rays
from helpers.labeling.triangulation_quality import (
    ray_angles_deg,
    triangulate_clicks_checked,
    triangulate_rays_checked,
    triangulation_covariance,
)

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.12, 0.05, 0.001, -0.0005, 0.0])


def ring_cameras(n=5, radius=0.7, height=0.4, target=(0.0, 0.0, 0.0), spread_deg=120.0):
    """T_cam_marker (n, 4, 4) of cameras on an arc looking at ``target``."""
    az = np.radians(np.linspace(-spread_deg / 2, spread_deg / 2, n))
    out = []
    for a in az:
        eye = np.array([radius * np.cos(a), radius * np.sin(a), height])
        out.append(g.invert_T(g.look_at(eye, target)))
    return np.array(out)


# --------------------------------------------------------------------------- Eq. 3 by hand


def test_two_intersecting_rays_hand_computed():
    # z axis and the ray from (1, 0, 0) towards (0, 0, 1): they meet at (0, 0, 1).
    Q, d = triangulate_rays([[0, 0, 0], [1, 0, 0]], [[0, 0, 1], [-1, 0, 1]])
    np.testing.assert_allclose(Q, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(d, [0, 0], atol=1e-12)


def test_two_skew_rays_midpoint_hand_computed():
    # x axis at z = 0 and y axis at z = 1: the closest point is midway, (0, 0, 0.5), 0.5 from each.
    Q, d = triangulate_rays([[0, 0, 0], [0, 0, 1]], [[1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(Q, [0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(d, [0.5, 0.5], atol=1e-12)


def test_direction_scale_does_not_matter():
    o = [[0, 0, 0], [0, 0, 1]]
    Q1, _ = triangulate_rays(o, [[1, 0, 0], [0, 1, 0]])
    Q2, _ = triangulate_rays(o, [[5, 0, 0], [0, 0.1, 0]])
    np.testing.assert_allclose(Q1, Q2, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 8))
def test_exact_rays_recover_the_point(seed, n):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-0.2, 0.2, 3)
    O = rng.normal(size=(n, 3))
    O[:, 2] += 1.0
    Q, d = triangulate_rays(O, X - O)
    np.testing.assert_allclose(Q, X, atol=1e-9)
    assert d.max() < 1e-9
    # Ray order does not matter.
    perm = rng.permutation(n)
    np.testing.assert_allclose(triangulate_rays(O[perm], (X - O)[perm])[0], X, atol=1e-9)


def test_near_parallel_rays_raise_naming_the_angle():
    o = [[0, 0, 0], [0.001, 0, 0]]
    with pytest.raises(ValueError, match=r"near-\)parallel: the widest angle between any two rays is 0\.000"):
        triangulate_rays_checked(o, [[0, 0, 1], [0, 0, 1]])
    with pytest.raises(ValueError, match=r"widest angle .* 0\.5.* < min_angle_deg = 2"):
        triangulate_rays_checked(o, [[0, 0, 1], [np.sin(np.radians(0.5)), 0, np.cos(np.radians(0.5))]])
    # The same pair passes when the caller accepts a smaller angle.
    triangulate_rays_checked(o, [[0, 0, 1], [np.sin(np.radians(0.5)), 0, np.cos(np.radians(0.5))]], min_angle_deg=0.1)


def test_bad_ray_input():
    with pytest.raises(ValueError, match="at least 2 rays"):
        triangulate_rays_checked([[0, 0, 0]], [[0, 0, 1]])
    with pytest.raises(ValueError, match="same shape"):
        triangulate_rays_checked([[0, 0, 0], [1, 0, 0]], [[0, 0, 1]])
    with pytest.raises(ValueError, match="non-zero"):
        ray_angles_deg([[0, 0, 0], [0, 0, 1]])


# --------------------------------------------------------------------------- against OpenCV's linear DLT


def _dlt(uv1, uv2, T1, T2):
    P1 = K @ T1[:3]
    P2 = K @ T2[:3]
    Xh = cv2.triangulatePoints(P1, P2, np.asarray(uv1, float).T.copy(), np.asarray(uv2, float).T.copy())
    return (Xh[:3] / Xh[3]).T


def test_matches_cv2_triangulatepoints_noise_free_and_close_with_noise():
    Ts = ring_cameras(2, spread_deg=60)
    rng = np.random.default_rng(3)
    X = rng.uniform(-0.05, 0.05, (10, 3))
    uv = [g.project_points(g.transform_points(T, X), K) for T in Ts]
    ours = []
    for j in range(len(X)):
        O, D = zip(*[g.pixel_rays(uv[i][j:j + 1], K, None, g.invert_T(Ts[i])) for i in range(2)], strict=True)
        ours.append(triangulate_rays(np.vstack(O), np.vstack(D))[0])
    np.testing.assert_allclose(np.array(ours), X, atol=1e-9)
    np.testing.assert_allclose(_dlt(uv[0], uv[1], Ts[0], Ts[1]), X, atol=1e-6)
    # With 1 px noise (two views 60 deg apart at 0.8 m) both are within 1 cm of the truth, 2 mm of each other.
    uvn = [u + rng.normal(0, 1.0, u.shape) for u in uv]
    ours_n = []
    for j in range(len(X)):
        O, D = zip(*[g.pixel_rays(uvn[i][j:j + 1], K, None, g.invert_T(Ts[i])) for i in range(2)], strict=True)
        ours_n.append(triangulate_rays(np.vstack(O), np.vstack(D))[0])
    dlt_n = _dlt(uvn[0], uvn[1], Ts[0], Ts[1])
    assert np.linalg.norm(np.array(ours_n) - X, axis=1).max() < 0.01
    assert np.linalg.norm(np.array(ours_n) - dlt_n, axis=1).max() < 0.002


# --------------------------------------------------------------------------- covariance from click noise


def test_covariance_matches_monte_carlo():
    Ts = ring_cameras(4, spread_deg=90)
    X = np.array([0.02, -0.01, 0.03])
    uv = np.array([g.project_points(g.transform_points(T, X), K)[0] for T in Ts])
    rng = np.random.default_rng(0)
    sigma = 2.0
    n = 1500
    rays = [g.pixel_rays(uv[i] + rng.normal(0, sigma, (n, 2)), K, None, g.invert_T(T)) for i, T in enumerate(Ts)]
    samples = [triangulate_rays(np.stack([r[0][j] for r in rays]), np.stack([r[1][j] for r in rays]))[0]
               for j in range(n)]
    emp = np.cov(np.array(samples).T)
    O, D = zip(*[g.pixel_rays(uv[i:i + 1], K, None, g.invert_T(T)) for i, T in enumerate(Ts)], strict=True)
    pred = triangulation_covariance(np.vstack(O), np.vstack(D), X, sigma_px=sigma, focal_px=600.0)
    # First order and isotropic-at-range: agree within 25 % in every direction that matters.
    ev_e = np.linalg.eigvalsh(emp)
    ev_p = np.linalg.eigvalsh(pred)
    np.testing.assert_allclose(np.sqrt(ev_p), np.sqrt(ev_e), rtol=0.25)


# --------------------------------------------------------------------------- clicks


def _clicks(Ts, X, dist=None, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    frames = {}
    for f, T in enumerate(Ts):
        uv = g.project_points(g.transform_points(T, X), K, dist) + rng.normal(0, noise, (len(X), 2))
        frames[10 * f] = {k: uv[k] for k in range(len(X))}
    return frames, {10 * f: T for f, T in enumerate(Ts)}


def test_triangulate_clicks_with_distortion_recovers_points():
    Ts = ring_cameras(5)
    X = np.random.default_rng(1).uniform(-0.2, 0.2, (6, 3))  # wide: far from the image centre
    frames, T_by = _clicks(Ts, X, DIST)
    tri = triangulate_clicks_checked(frames, T_by, K, DIST, image_size=(640, 480))
    idx, Q, C = tri.stacked()
    np.testing.assert_array_equal(idx, np.arange(6))
    np.testing.assert_allclose(Q, X, atol=1e-7)
    assert all(tri.points[k].reprojection_px.max() < 1e-4 for k in idx)
    assert C.shape == (6, 3, 3) and np.all(np.linalg.eigvalsh(C) > 0)
    # The paper's triangulation gives the same points, without the checks and the covariances.
    paper = triangulate_clicks(frames, T_by, K, DIST)
    assert sorted(paper) == idx.tolist() and all(np.array_equal(paper[k], Q[j]) for j, k in enumerate(idx))
    # Ignoring the distortion gives a clearly worse answer: the clicks are on distorted images.
    _, Q_nodist, _ = triangulate_clicks_checked(frames, T_by, K, None).stacked()
    assert np.abs(Q_nodist - X).max() > 5e-4


def test_triangulate_clicks_bad_input():
    Ts = ring_cameras(3)
    X = np.zeros((3, 3)) + [[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0]]
    frames, T_by = _clicks(Ts, X)
    with pytest.raises(ValueError, match="frame 20, which has no camera pose"):
        triangulate_clicks_checked(frames, {**T_by, 20: None}, K)
    with pytest.raises(ValueError, match="frame 10 keypoint 1: click .* outside the 640x480 image"):
        bad = {f: dict(kps) for f, kps in frames.items()}
        bad[10][1] = np.array([700.0, 10.0])
        triangulate_clicks_checked(bad, T_by, K, image_size=(640, 480))
    one_view = {f: dict(kps) for f, kps in frames.items()}
    one_view[0][7] = np.array([300.0, 200.0])
    with pytest.raises(ValueError, match=r"keypoint 7 is clicked in only 1 frame \(0\)"):
        triangulate_clicks_checked(one_view, T_by, K)
    tri = triangulate_clicks_checked(one_view, T_by, K, strict=False)
    assert 7 in tri.skipped and sorted(tri.points) == [0, 1, 2]
    assert sorted(triangulate_clicks(one_view, T_by, K)) == [0, 1, 2]  # the paper's: a keypoint seen once is left out
    with pytest.raises(ValueError, match="no frames"):
        triangulate_clicks_checked({}, T_by, K)
    with pytest.raises(ValueError, match="frame 0 has clicks but no camera matrix"):
        triangulate_clicks_checked(frames, T_by, {10: K, 20: K})
