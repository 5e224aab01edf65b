"""Tests of helpers.geometry: hand-computed cases, property round trips, and bad input."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers.core import geometry as g

angles = st.floats(-np.pi, np.pi, allow_nan=False)
pitches = st.floats(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, allow_nan=False)
coords = st.floats(-5, 5, allow_nan=False)
quats = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1)

K = np.array([[600.0, 0.0, 320.0], [0.0, 605.0, 240.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.15, 0.05, 0.001, -0.0005, -0.01])


def random_T(rng):
    return g.make_T(g.R_from_rpy(*rng.uniform(-np.pi, np.pi, 3)), rng.normal(size=3))


# ---------------------------------------------------------------- hand-computed cases


def test_R_from_rpy_hand_cases():
    # yaw of +90 deg takes x to y; pitch of +90 deg takes z to x; roll of +90 deg takes y to z.
    assert np.allclose(g.R_from_rpy(0, 0, np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(g.R_from_rpy(0, np.pi / 2, 0) @ [0, 0, 1], [1, 0, 0])
    assert np.allclose(g.R_from_rpy(np.pi / 2, 0, 0) @ [0, 1, 0], [0, 0, 1])
    # The order is Rz @ Ry @ Rx.
    r, p, y = 0.1, -0.4, 1.2
    assert np.allclose(g.R_from_rpy(r, p, y), g.R_z(y) @ g.R_y(p) @ g.R_x(r))


def test_transform_composition_follows_frame_names():
    T_cam_marker = g.make_T(g.R_z(np.pi / 2), [0.0, 0.0, 1.0])
    T_marker_obj = g.make_T(np.eye(3), [0.1, 0.0, 0.0])
    p_obj = np.array([[0.0, 0.0, 0.0]])
    # object origin sits at x = 0.1 in the marker, which the 90-degree yaw turns into y = 0.1 in the camera.
    assert np.allclose(g.transform_points(T_cam_marker @ T_marker_obj, p_obj), [[0.0, 0.1, 1.0]])
    assert np.allclose(g.invert_T(T_cam_marker) @ T_cam_marker, np.eye(4))


def test_quaternion_hand_case():
    # 90 degrees about z: q = (cos 45, 0, 0, sin 45); the quaternion is normalised first.
    assert np.allclose(g.R_from_quat([np.sqrt(0.5), 0, 0, np.sqrt(0.5)]), g.R_z(np.pi / 2))
    assert np.allclose(g.R_from_quat([2, 0, 0, 0]), np.eye(3))


def test_rotation_error_hand_case():
    assert g.rotation_error_deg(np.eye(3), g.R_x(np.radians(30))) == pytest.approx(30.0)
    assert g.rotation_error_deg(g.R_z(0.2), g.R_z(0.2)) == pytest.approx(0.0, abs=1e-6)


def test_project_hand_case():
    uv = g.project_points([[0.1, -0.05, 2.0]], K)
    assert np.allclose(uv, [[320 + 600 * 0.05, 240 - 605 * 0.025]])
    assert uv.shape == (1, 2)


def test_backproject_hand_case():
    P = g.backproject([[350.0, 240.0]], [2.0], K)
    assert np.allclose(P, [[2.0 * 30 / 600, 0.0, 2.0]])


def test_pixel_rays_principal_point_looks_along_z():
    o, d = g.pixel_rays([[320.0, 240.0]], K)
    assert np.allclose(o, 0) and np.allclose(d, [[0, 0, 1]])


def test_look_at_points_the_optical_axis():
    T_world_cam = g.look_at([1.0, 0.0, 0.5], [0.0, 0.0, 0.0])
    z_world = T_world_cam[:3, 2]
    assert np.allclose(z_world, -np.array([1.0, 0.0, 0.5]) / np.linalg.norm([1.0, 0.0, 0.5]))
    # world up (+z) projects upward in the image, i.e. along -y of the camera
    assert T_world_cam[:3, 1] @ [0, 0, 1] < 0


DISTS = {
    4: DIST[:4],
    5: DIST,
    8: [0.1, -0.2, 0.001, 0.002, 0.05, 0.01, 0.0, 0.0],
    12: [-0.2, 0.08, 0.001, -0.002, -0.01, 0.02, -0.01, 0.005, 0.001, -0.0005, 0.0008, 0.0003],
    14: [-0.2, 0.08, 0.001, -0.002, -0.01, 0.02, -0.01, 0.005, 0.001, -0.0005, 0.0008, 0.0003, 0.01, -0.02],
}
SKEWED = K + np.array([[0.0, 0.7, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


def opencv(P, K, dist):
    uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, None if dist is None else np.asarray(dist))
    return uv.reshape(-1, 2)


@pytest.mark.parametrize("n", [0, 4, 5, 8, 12, 14])
def test_project_matches_opencv_with_distortion(n):
    """OpenCV's model in numpy (radial rational, tangential, thin prism; the tilt by OpenCV) gives OpenCV's pixels,
    K's skew ignored as there."""
    rng = np.random.default_rng(3)
    P = np.c_[rng.uniform(-0.3, 0.3, (20, 2)), rng.uniform(0.5, 2.0, 20)]
    dist = DISTS.get(n)
    for KK in (K, SKEWED):
        assert np.allclose(g.project_points(P, KK, dist), opencv(P, KK, dist), atol=1e-9)


@pytest.mark.parametrize("n", [0, 5, 8, 12, 14])
def test_project_a_batch_of_frames_matches_opencv_frame_by_frame(n):
    """(F, N, 3) points with one K (3, 3) or one per frame (F, 3, 3), one dist (n,) or one per frame (F, n)."""
    rng = np.random.default_rng(4)
    F = 4
    P = np.c_[rng.uniform(-0.3, 0.3, (F * 15, 2)), rng.uniform(0.5, 2.0, F * 15)].reshape(F, 15, 3)
    Ks = np.stack([K] * F)
    Ks[:, 0, 0] += np.arange(F) * 10.0
    Ks[:, 1, 2] -= np.arange(F) * 3.0
    d = None if n == 0 else np.asarray(DISTS[n])
    Ds = None if d is None else d * (1 + 0.1 * np.arange(F))[:, None]
    for KK, DD in ((K, d), (Ks, d), (Ks, Ds)):
        uv = g.project_points(P, KK, DD)
        assert uv.shape == (F, 15, 2)
        for f in range(F):
            Kf = KK if KK.ndim == 2 else KK[f]
            Df = DD if DD is None or DD.ndim == 1 else DD[f]
            assert np.allclose(uv[f], opencv(P[f], Kf, Df), atol=1e-9)
            assert np.allclose(uv[f], g.project_points(P[f], Kf, Df), atol=1e-9)


def test_project_behind_the_camera_raise_or_nan():
    P = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, -1.0], [0.0, 0.1, 0.0]])
    with pytest.raises(ValueError, match=r"P_cam has 2 points with z <= 0 \(behind the camera\), e.g. index 1"):
        g.project_points(P, K)
    with pytest.raises(ValueError, match=r"P_cam has 2 points with z <= 0.*e.g. frame 1 index 1"):
        g.project_points(np.stack([P[[0, 0, 0]], P]), K)
    uv = g.project_points(P, K, DIST, behind="nan")
    assert np.allclose(uv[0], [320.0, 240.0]) and np.isnan(uv[1:]).all()
    uv = g.project_points(np.stack([P, P[[0, 0, 0]]]), K, behind="nan")
    assert np.isnan(uv[0, 1:]).all() and np.isfinite(uv[1]).all()
    assert np.isnan(g.project_points([[np.nan, 0.0, 1.0]], K, behind="nan")).all()  # non-finite points too
    with pytest.raises(ValueError, match="behind must be"):
        g.project_points(P, K, behind="clip")


def test_project_bad_batch_shapes():
    P = np.ones((3, 5, 3))
    with pytest.raises(ValueError, match=r"K must have shape \(3, 3\) or \(3, 3, 3\)"):
        g.project_points(P, np.stack([K] * 2))
    with pytest.raises(ValueError, match=r"dist must have shape \(n,\) or \(3, n\)"):
        g.project_points(P, K, np.zeros((2, 5)))
    with pytest.raises(ValueError, match=r"P_cam must have shape \(N, 3\) or \(F, N, 3\)"):
        g.project_points(np.ones((3, 5, 2)), K)
    Kb = np.stack([K] * 3)
    Kb[1, 1, 1] = -1.0
    with pytest.raises(ValueError, match="positive focal lengths"):
        g.project_points(P, Kb)
    assert g.project_points(np.zeros((0, 3)), K).shape == (0, 2)
    assert g.project_points(np.zeros((3, 0, 3)), K).shape == (3, 0, 2)


def test_transform_points_by_a_stack_of_transforms():
    rng = np.random.default_rng(5)
    Ts = np.stack([random_T(rng) for _ in range(4)])
    P = rng.normal(size=(6, 3))
    out = g.transform_points(Ts, P)
    assert out.shape == (4, 6, 3)
    for f in range(4):
        assert np.allclose(out[f], g.transform_points(Ts[f], P))
    Ts[2, :3, :3] *= 1.1
    with pytest.raises(ValueError, match=r"T\[2, :3, :3\] is not orthonormal"):
        g.transform_points(Ts, P)
    with pytest.raises(ValueError, match=r"T must have shape \(4, 4\) or \(F, 4, 4\)"):
        g.transform_points(np.zeros((2, 3, 3)), P)


def test_skew_is_ignored_everywhere_as_in_opencv():
    uv = g.project_points([[0.1, -0.05, 2.0]], SKEWED)
    assert np.allclose(uv, g.project_points([[0.1, -0.05, 2.0]], K))
    assert np.allclose(g.backproject(uv, [2.0], SKEWED), [[0.1, -0.05, 2.0]])
    assert np.allclose(g.undistort_pixels(uv, SKEWED, None), [[0.05, -0.025]])


# ---------------------------------------------------------------- property tests


@settings(max_examples=60, deadline=None)
@given(angles, pitches, angles)
def test_rpy_round_trip(roll, pitch, yaw):
    R = g.R_from_rpy(roll, pitch, yaw)
    assert np.allclose(g.rpy_from_R(R), [roll, pitch, yaw], atol=1e-7) or np.allclose(
        g.R_from_rpy(*g.rpy_from_R(R)), R, atol=1e-9
    )


@settings(max_examples=60, deadline=None)
@given(quats)
def test_quaternion_is_the_axis_angle_rotation(q):
    # q = (cos(theta / 2), sin(theta / 2) k) is the rotation by theta about the unit axis k; q and -q are the same.
    q = np.asarray(q) / np.linalg.norm(q)
    R = g.R_from_quat(q)
    theta = 2 * np.arccos(np.clip(q[0], -1, 1))
    axis = q[1:] / max(np.linalg.norm(q[1:]), 1e-300)
    assert np.allclose(R, cv2.Rodrigues(theta * axis)[0], atol=1e-9)
    assert np.allclose(g.R_from_quat(-q), R)
    assert np.isclose(np.linalg.det(R), 1.0)


@settings(max_examples=60, deadline=None)
@given(angles, pitches, angles, coords, coords, coords)
def test_T_rvec_round_trip(roll, pitch, yaw, x, y, z):
    T = g.make_T(g.R_from_rpy(roll, pitch, yaw), [x, y, z])
    rvec, tvec = g.rvec_tvec_from_T(T)
    assert np.allclose(g.T_from_rvec_tvec(rvec, tvec), T, atol=1e-9)
    assert np.allclose(g.R_from_rvec(rvec), cv2.Rodrigues(rvec)[0], atol=1e-9)
    assert np.allclose(g.invert_T(g.invert_T(T)), T)
    assert np.allclose(g.invert_T(T) @ T, np.eye(4), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.booleans())
def test_project_then_backproject(seed, with_dist):
    rng = np.random.default_rng(seed)
    P = np.c_[rng.uniform(-0.4, 0.4, (10, 2)), rng.uniform(0.3, 3.0, 10)]
    uv = g.project_points(P, K, DIST if with_dist else None)
    if with_dist:
        xy = g.undistort_pixels(uv, K, DIST)
        P2 = np.c_[xy * P[:, 2:3], P[:, 2]]
    else:
        P2 = g.backproject(uv, P[:, 2], K)
    assert np.allclose(P2, P, atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.booleans())
def test_pixel_rays_pass_through_known_points(seed, with_dist):
    rng = np.random.default_rng(seed)
    T_world_cam = random_T(rng)
    P_cam = np.c_[rng.uniform(-0.4, 0.4, (8, 2)), rng.uniform(0.3, 3.0, 8)]
    dist = DIST if with_dist else None
    uv = g.project_points(P_cam, K, dist)
    origins, dirs = g.pixel_rays(uv, K, dist, T_world_cam)
    P_world = g.transform_points(T_world_cam, P_cam)
    v = P_world - origins
    off_ray = v - np.sum(v * dirs, axis=1, keepdims=True) * dirs
    assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
    assert np.abs(off_ray).max() < 1e-7


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_rotation_error_is_symmetric_and_matches_the_rodrigues_angle(seed):
    rng = np.random.default_rng(seed)
    Ra, Rb = random_T(rng)[:3, :3], random_T(rng)[:3, :3]
    e = g.rotation_error_deg(Ra, Rb)
    assert e == pytest.approx(g.rotation_error_deg(Rb, Ra), abs=1e-6)
    assert e == pytest.approx(np.degrees(np.linalg.norm(cv2.Rodrigues(Ra.T @ Rb)[0])), abs=1e-5)


# ---------------------------------------------------------------- bad input


def test_bad_shapes_raise_naming_the_argument():
    with pytest.raises(ValueError, match=r"P must have shape \(N, 3\)"):
        g.transform_points(np.eye(4), np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"T must have shape \(4, 4\)"):
        g.transform_points(np.eye(3), np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"uv must have shape \(N, 2\)"):
        g.backproject(np.zeros((3, 3)), np.ones(3), K)
    with pytest.raises(ValueError, match="one value per pixel"):
        g.backproject(np.zeros((3, 2)), np.ones(2), K)
    with pytest.raises(ValueError, match="K must have shape"):
        g.project_points(np.ones((1, 3)), np.eye(2))


def test_non_finite_and_bad_depth_raise():
    with pytest.raises(ValueError, match="P_cam must be finite"):
        g.project_points([[0.0, np.nan, 1.0]], K)
    with pytest.raises(ValueError, match=r"depth must be finite and > 0.*depth\[1\]"):
        g.backproject([[1.0, 2.0], [3.0, 4.0]], [1.0, 0.0], K)
    with pytest.raises(ValueError, match="depth must be finite"):
        g.backproject([[1.0, 2.0]], [np.nan], K)
    with pytest.raises(ValueError, match="z <= 0"):
        g.project_points([[0.0, 0.0, -1.0]], K)


def test_non_orthonormal_rotations_raise():
    with pytest.raises(ValueError, match="R is not orthonormal"):
        g.make_T(np.eye(3) * 1.1, np.zeros(3))
    with pytest.raises(ValueError, match="reflection"):
        g.make_T(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    T = np.eye(4)
    T[3, 0] = 1.0
    with pytest.raises(ValueError, match="last row"):
        g.invert_T(T)
    with pytest.raises(ValueError, match="zero quaternion"):
        g.R_from_quat([0, 0, 0, 0])
    with pytest.raises(ValueError, match="roll must be finite"):
        g.R_from_rpy(np.inf, 0, 0)


def test_opencv_shapes_are_flattened():
    uv = np.zeros((5, 1, 2))
    assert g.as_pixels(uv).shape == (5, 2)
    with pytest.raises(ValueError, match="dist must have 4, 5, 8, 12 or 14"):
        g.project_points([[0.0, 0.0, 1.0]], K, [0.1, 0.2, 0.3])
