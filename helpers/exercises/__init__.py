"""Exercise graders: ``check_<name>(fn)`` tests a learner's function against the reference and prints a verdict.

One section per notebook; notebooks call ``helpers.exercises.check_<name>(fn)``. A grader returns True/False and
never raises on a wrong answer.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import cv2
import numpy as np

from .. import calibration
from ..compositing import paste_affine, transform_keypoints
from ..core import geometry, procrustes
from ..labeling import ground_truth, triangulation
from ..networks.hourglass import gaussian_heatmaps
from ..networks.subpixel import decode_heatmaps_subpixel
from ..pose import keypoint_pose

__all__ = ["run_check", "check_compose_transforms", "check_project_points", "check_board_object_points",
           "check_reprojection_rms", "check_camera_centre", "check_triangulate_rays", "check_horn_matrix",
           "check_paste_keypoints", "check_gaussian_heatmap", "check_subpixel_peak", "check_backproject",
           "check_consistency_affinity", "check_arrangement_starts"]


def run_check(name: str, fn: Callable, reference: Callable, cases: Iterable[tuple], atol: float = 1e-6) -> bool:
    """Call ``fn(*case)`` and ``reference(*case)`` for each case and print one verdict.

    A stub that returns None (``# your code here`` left unfilled) gets a hint rather than a failure trace.
    Returns True when every case matches within ``atol``.
    """
    for i, case in enumerate(cases):
        expected = np.asarray(reference(*case), dtype=np.float64)
        try:
            got = fn(*case)
        except NotImplementedError:
            print(f"[{name}] not attempted yet: fill in the function and run this cell again.")
            return False
        except Exception as e:  # the learner's code may fail in any way; report it, don't crash the notebook
            print(f"[{name}] case {i}: your function raised {type(e).__name__}: {e}")
            return False
        if got is None:
            print(f"[{name}] not attempted yet: your function returned None.")
            return False
        got = np.asarray(got, dtype=np.float64)
        if got.shape != expected.shape:
            print(f"[{name}] case {i}: expected shape {expected.shape}, got {got.shape}")
            return False
        err = float(np.max(np.abs(got - expected))) if got.size else 0.0
        if not err <= atol:
            print(f"[{name}] case {i}: max |yours - reference| = {err:.3g} > {atol:g}")
            return False
    print(f"[{name}] correct: all cases match the reference.")
    return True


# --------------------------------------------------------------------------- notebook 00: conventions


def check_compose_transforms(fn) -> bool:
    """``fn(T_cam_marker, T_marker_obj)`` must return T_cam_obj (4, 4)."""
    rng = np.random.default_rng(0)

    def random_T():
        return geometry.make_T(geometry.R_from_rpy(*rng.uniform(-3, 3, 3)), rng.normal(size=3))

    cases = [(random_T(), random_T()) for _ in range(3)]
    return run_check("compose_transforms", fn, lambda a, b: a @ b, cases)


def check_project_points(fn) -> bool:
    """``fn(P_cam, K)`` must return pixels (N, 2) of points (N, 3) for an ideal pinhole camera."""
    rng = np.random.default_rng(1)
    K = np.array([[600.0, 0, 320], [0, 610.0, 240], [0, 0, 1]])
    cases = [(np.c_[rng.uniform(-0.2, 0.2, (5, 2)), rng.uniform(0.5, 2, 5)], K) for _ in range(3)]
    return run_check("project_points", fn, lambda P, K: geometry.project_points(P, K), cases)


# --------------------------------------------------------------------------- notebooks 01-02: calibration, marker poses


def check_board_object_points(fn) -> bool:
    """``fn(pattern, square)`` must return the board's inner corners (cols * rows, 3) in metres, row-major."""
    cases = [((9, 6), 0.025), ((4, 3), 0.03), ((7, 5), 0.1)]
    return run_check("board_object_points", fn, calibration.board_object_points, cases, atol=1e-9)


def check_reprojection_rms(fn) -> bool:
    """``fn(object_points, image_points, rvec, tvec, K, dist)`` must return the view's RMS reprojection error
    in pixels: ``sqrt(mean(|projected - observed|^2))`` with OpenCV's distortion model."""
    rng = np.random.default_rng(11)
    K = np.array([[600.0, 0, 320], [0, 605.0, 240], [0, 0, 1]])
    cases = []
    for dist in (None, np.array([-0.2, 0.05, 0.001, -0.001, 0.0])):
        P = calibration.board_object_points((9, 6), 0.025)
        rvec = rng.normal(0, 0.2, 3)
        tvec = np.array([-0.1, -0.06, 0.5]) + rng.normal(0, 0.02, 3)
        uv, _ = cv2.projectPoints(P, rvec, tvec, K, dist)
        uv = uv.reshape(-1, 2) + rng.normal(0, 0.5, (len(P), 2))
        cases.append((P, uv, rvec, tvec, K, dist))
    return run_check("reprojection_rms", fn, lambda *case: calibration.view_rms(calibration.reprojection_errors(*case)),
                     cases, atol=1e-6)


def check_camera_centre(fn) -> bool:
    """``fn(T_cam_marker)`` must return the camera centre in the marker frame, (3,) metres."""
    rng = np.random.default_rng(12)
    cases = [(geometry.make_T(geometry.R_from_rpy(*rng.uniform(-3, 3, 3)), rng.normal(0, 0.5, 3)),) for _ in range(4)]
    return run_check("camera_centre", fn, lambda T: geometry.invert_T(T)[:3, 3], cases, atol=1e-9)


# --------------------------------------------------------------------------- notebook 03: triangulate and label


def check_triangulate_rays(fn) -> bool:
    """``fn(origins, directions)`` must return the point (3,) closest to the N rays (Eq. 3).

    ``origins`` (N, 3) are camera centres, ``directions`` (N, 3) unit ray directions, both in one frame.
    """
    rng = np.random.default_rng(30)
    cases = []
    for n in (2, 3, 5, 8):
        X = rng.uniform(-0.1, 0.1, 3)
        O = rng.normal(size=(n, 3)) * 0.5 + [0.0, 0.0, -0.8]
        D = X - O + rng.normal(scale=0.01, size=(n, 3))  # rays that nearly meet
        cases.append((O, D / np.linalg.norm(D, axis=1, keepdims=True)))
    return run_check("triangulate_rays", fn, lambda O, D: triangulation.triangulate_rays(O, D)[0], cases, atol=1e-8)


def check_horn_matrix(fn) -> bool:
    """``fn(S)`` must return Horn's symmetric 4x4 matrix N of the 3x3 cross-covariance ``S = sum_i p_i q_i^T``
    (centred points), whose top eigenvector is the quaternion (w, x, y, z) of the rotation taking p to q."""
    rng = np.random.default_rng(31)
    cases = []
    for _ in range(3):
        P = rng.normal(size=(6, 3))
        R = geometry.R_from_quat(rng.normal(size=4))
        Q = P @ R.T + rng.normal(scale=0.01, size=P.shape)
        Pc, Qc = P - P.mean(0), Q - Q.mean(0)
        cases.append((Pc.T @ Qc,))
    return run_check("horn_matrix", fn, procrustes.horn_quaternion_matrix, cases, atol=1e-9)


# --------------------------------------------------------------------------- notebook 04: domain randomization


def check_paste_keypoints(fn) -> bool:
    """``fn(uv, angle_deg, scale, center_src, center_dst)`` must return the pasted keypoints (N, 2).

    The paste rotates by ``angle_deg`` (counter-clockwise as displayed, OpenCV's ``getRotationMatrix2D``
    convention, v pointing down) and scales by ``scale`` about ``center_src``, then moves ``center_src`` to
    ``center_dst``.
    """
    rng = np.random.default_rng(4)
    cases = [(np.array([[11.0, 20.0], [10.0, 25.0]]), 90.0, 2.0, np.array([10.0, 20.0]), np.array([100.0, 50.0]))]
    for _ in range(4):
        cases.append((rng.uniform(0, 300, (6, 2)), float(rng.uniform(-180, 180)), float(rng.uniform(0.3, 2.0)),
                      rng.uniform(50, 200, 2), rng.uniform(0, 640, 2)))
    return run_check("paste_keypoints", fn, lambda uv, *paste: transform_keypoints(uv, paste_affine(*paste)), cases,
                     atol=1e-6)


# --------------------------------------------------------------------------- notebook 05: the keypoint network


def check_gaussian_heatmap(fn) -> bool:
    """``fn(xy, size, sigma)`` must return the (size, size) target: exp(-|p - xy|^2 / (2 sigma^2)) at every
    pixel centre p = (column, row), peak 1 at the (sub-pixel) keypoint ``xy`` (2,) given in heatmap pixels."""
    cases = [(np.array([5.0, 7.0]), 16, 1.0), (np.array([10.3, 3.75]), 16, 2.0), (np.array([-1.5, 31.2]), 32, 1.5)]
    return run_check("gaussian_heatmap", fn, lambda xy, n, s: gaussian_heatmaps([xy], [1], n, s)[0], cases,
                     atol=1e-5)


def check_subpixel_peak(fn) -> bool:
    """``fn(heatmap)`` for an (H, W) heatmap must return its peak (x, y) (2,) below the pixel, within 0.05 px
    on Gaussian peaks (hint: a parabola through log(h) at the argmax and its neighbours is exact)."""
    rng = np.random.default_rng(5)
    cases = []
    for _ in range(4):
        xy, sigma = rng.uniform(3, 28, 2), rng.uniform(1.0, 2.5)
        cases.append((gaussian_heatmaps([xy], [1], 32, sigma)[0],))
    return run_check("subpixel_peak", fn, lambda h: decode_heatmaps_subpixel(h[None])[0, :2], cases,
                     atol=0.05)


# --------------------------------------------------------------------------- notebook 06: pose from keypoints


def check_backproject(fn) -> bool:
    """``fn(uv, z, K)`` must return the camera-frame points (N, 3) of pixels ``uv`` (N, 2) at depths ``z`` (N,)
    (metres along the optical axis) for an ideal pinhole camera ``K``: Eq. 1-2."""
    rng = np.random.default_rng(60)
    cases = []
    for fx, fy, cx, cy in ((600.0, 600.0, 320.0, 240.0), (572.4, 573.6, 325.3, 242.0), (900.0, 880.0, 610.0, 355.0)):
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        uv = rng.uniform([0, 0], [2 * cx, 2 * cy], (6, 2))
        cases.append((uv, rng.uniform(0.3, 2.0, 6), K))
    return run_check("backproject", fn, lambda uv, z, K: geometry.backproject(uv, z, K), cases)


def check_consistency_affinity(fn) -> bool:
    """``fn(obs, model, sigma)`` must return the (M, M) affinity
    ``A_ij = exp(-(|d_obs_ij - d_model_ij| / sigma)^2)`` with a zero diagonal."""
    rng = np.random.default_rng(61)
    cases = []
    for m in (4, 7, 12):
        model = rng.uniform(-0.1, 0.1, (m, 3))
        T = geometry.make_T(geometry.R_from_rpy(*rng.uniform(-3, 3, 3)), [0.0, 0.0, 0.7])
        obs = geometry.transform_points(T, model) + rng.normal(scale=0.003, size=(m, 3))
        obs[0] += 0.05  # one outlier
        cases.append((obs, model, 0.01))
    return run_check("consistency_affinity", fn, lambda o, m, s: keypoint_pose.consistency_affinity(o, m, s), cases)


# --------------------------------------------------------------------------- notebook 07: real frames


def check_arrangement_starts(fn) -> bool:
    """``fn(T_marker_obj, tol_mm, tol_deg)`` must return the indices (S,) of the poses (F, 4, 4), metres, that
    start a new arrangement: 0, and each pose that moved more than ``tol_mm`` or turned more than ``tol_deg``
    from the previous one."""
    rng = np.random.default_rng(70)
    cases = []
    for n, jumps in ((6, [3]), (12, [2, 7, 8]), (5, [])):
        T, poses = geometry.make_T(np.eye(3), [0.1, 0.0, 0.0]), []
        for i in range(n):
            if i in jumps:  # a move of 1-3 cm or a turn of 3-10 degrees
                if rng.random() < 0.5:
                    T = geometry.make_T(T[:3, :3], T[:3, 3] + rng.uniform(0.01, 0.03) * rng.choice([-1, 1], 3))
                else:
                    T = geometry.make_T(geometry.R_from_rpy(0, 0, np.radians(rng.uniform(3, 10))) @ T[:3, :3], T[:3, 3])
            jitter = geometry.make_T(geometry.R_from_rpy(*rng.normal(scale=np.radians(0.1), size=3)),
                                     rng.normal(scale=0.0004, size=3))  # ground truth's own noise: no cut
            poses.append(T @ jitter)
        cases.append((np.stack(poses), 5.0, 2.0))
    return run_check("arrangement_starts", fn, ground_truth.arrangement_starts, cases, atol=0)
