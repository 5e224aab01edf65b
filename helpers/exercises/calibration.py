"""Graders for notebooks 01 (camera calibration) and 02 (marker poses)."""

from __future__ import annotations

import cv2
import numpy as np

from .. import calibration
from ..core import geometry
from ._common import run_check

__all__ = ["check_board_object_points", "check_reprojection_rms", "check_camera_centre"]


def check_board_object_points(fn) -> bool:
    """``fn(pattern, square)`` must return the board's inner corners (cols * rows, 3) in metres, row-major."""
    cases = [((9, 6), 0.025), ((4, 3), 0.03), ((7, 5), 0.1)]
    return run_check("board_object_points", fn, calibration.board_object_points, cases, atol=1e-9)


def _rms_reference(P, uv, rvec, tvec, K, dist):
    return calibration.view_rms(calibration.reprojection_errors(P, uv, rvec, tvec, K, dist))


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
    return run_check("reprojection_rms", fn, _rms_reference, cases, atol=1e-6)


def check_camera_centre(fn) -> bool:
    """``fn(T_cam_marker)`` must return the camera centre in the marker frame, (3,) metres."""
    rng = np.random.default_rng(12)
    cases = [(geometry.make_T(geometry.R_from_rpy(*rng.uniform(-3, 3, 3)), rng.normal(0, 0.5, 3)),) for _ in range(4)]
    return run_check("camera_centre", fn, lambda T: geometry.invert_T(T)[:3, 3], cases, atol=1e-9)
