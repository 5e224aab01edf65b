"""Beyond the paper, which calibrates with OpenCV's defaults from every view: the calibration's options.

- ``cv2.calibrateCamera``'s flags by name (``python -m helpers calibrate --fix-aspect ...``);
- a ``cv2.cornerSubPix`` window kept clear of the neighbouring corners (OpenCV's sample uses a fixed 11 px
  half-window, which on a small or distant board pulls a corner towards the next ones: one view of OpenCV's own
  reference calibration sits at six times the median error, notebook 01): :func:`detect_chessboard_clamped`;
- outlier views dropped: one bad detection pulls the whole calibration, so
  :func:`helpers.calibration.calibrate_checked` (``reject_outliers=True``) calls :func:`reject_outlier_view` after
  each ``cv2.calibrateCamera``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .board import parse_pattern, to_gray
from .intrinsics import find_chessboard, refine_corners, subpix_window

__all__ = ["CALIB_FLAG_NAMES", "calib_flags", "SUBPIX_SPACING_FRACTION", "MIN_SUBPIX_WIN", "clamped_subpix_window",
           "detect_chessboard_clamped", "OUTLIER_FACTOR", "OUTLIER_MIN_PX", "MAX_REJECTED_FRACTION",
           "reject_outlier_view"]

#: The calibration flags accepted by name (cv2.calibrateCamera's ``flags``).
CALIB_FLAG_NAMES = ("CALIB_FIX_ASPECT_RATIO", "CALIB_ZERO_TANGENT_DIST", "CALIB_RATIONAL_MODEL",
                    "CALIB_FIX_PRINCIPAL_POINT", "CALIB_FIX_K3")
#: A view is an outlier above OUTLIER_FACTOR x the median view RMS and OUTLIER_MIN_PX; at most
#: MAX_REJECTED_FRACTION of the views are dropped.
OUTLIER_FACTOR, OUTLIER_MIN_PX, MAX_REJECTED_FRACTION = 3.0, 0.5, 0.3
#: The clamped cornerSubPix half-window: at most SUBPIX_SPACING_FRACTION x the corner spacing, at least
#: MIN_SUBPIX_WIN px.
SUBPIX_SPACING_FRACTION, MIN_SUBPIX_WIN = 0.35, 2


def calib_flags(names=()) -> int:
    """OR together ``cv2.calibrateCamera`` flags given by name, e.g. ``("CALIB_FIX_ASPECT_RATIO",)``."""
    flags = 0
    for n in names:
        if n not in CALIB_FLAG_NAMES:
            raise ValueError(f"unknown calibration flag {n!r}; use one of {', '.join(CALIB_FLAG_NAMES)}")
        flags |= int(getattr(cv2, n))
    return flags


def clamped_subpix_window(corners: np.ndarray, pattern, subpix_win: int) -> int:
    """The half-window (px) for ``cv2.cornerSubPix`` on ``corners`` (N, 2): ``subpix_win``, at most
    SUBPIX_SPACING_FRACTION x the smallest corner spacing (the window must not reach the neighbouring corners), at
    least MIN_SUBPIX_WIN."""
    cols, rows = parse_pattern(pattern)
    c = corners.reshape(rows, cols, 2)
    d = min(np.linalg.norm(np.diff(c, axis=1), axis=2).min(), np.linalg.norm(np.diff(c, axis=0), axis=2).min())
    return int(max(MIN_SUBPIX_WIN, min(subpix_win, math.floor(SUBPIX_SPACING_FRACTION * d))))


def detect_chessboard_clamped(image, pattern=(9, 6), method: str = "auto", subpix_win: int | None = 11):
    """:func:`helpers.calibration.detect_chessboard` with the cornerSubPix half-window shrunk to stay clear of the
    neighbouring corners (:func:`clamped_subpix_window`); returns (corners (N, 2) float64 px or None, method used),
    in the detector's order."""
    g = to_gray(image)
    corners, used = find_chessboard(g, pattern, method)
    if corners is None:
        return None, None
    win = subpix_window(subpix_win, used)
    if win is not None:
        corners = refine_corners(g, corners, clamped_subpix_window(corners, pattern, win))
    return corners, used


def reject_outlier_view(views: list, active: list, min_views: int, n_found: int) -> bool:
    """Mark the worst of the ``active`` views (each with its ``rms`` px) "rejected", with the reason, and take it
    out of ``active`` when it is an outlier; True when one was dropped (recalibrate then).

    Never below ``min_views`` views, nor beyond MAX_REJECTED_FRACTION of the ``n_found`` views calibrated first
    (the "rejected" among ``views`` count).
    """
    max_reject = int(math.floor(MAX_REJECTED_FRACTION * n_found))
    if len(active) <= min_views or sum(v.status == "rejected" for v in views) >= max_reject:
        return False
    rms = np.array([v.rms for v in active])
    med = float(np.median(rms))
    limit = max(OUTLIER_FACTOR * med, OUTLIER_MIN_PX)
    worst = int(np.argmax(rms))
    if rms[worst] <= limit:
        return False
    v = active.pop(worst)
    v.status = "rejected"
    v.reason = (f"outlier: RMS {v.rms:.3f} px > max({OUTLIER_FACTOR:g} x median {med:.3f}, "
                f"{OUTLIER_MIN_PX:g}) = {limit:.3f} px")
    return True
