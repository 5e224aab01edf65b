"""Beyond the paper: the calibration step as the pipeline runs it (``python -m helpers calibrate``).

The paper's functions (:mod:`.intrinsics`) with the options and checks of the other modules: ChArUco boards
(:mod:`.charuco`), the canonical corner order (:mod:`.board_orientation`), a cornerSubPix window clear of the
neighbouring corners, flags by name and outlier views dropped (:mod:`.calibration_options`), and the coverage
warnings (:mod:`.coverage`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .board import board_object_points, parse_pattern, to_gray
from .board_orientation import canonical_corner_order
from .calibration_options import calib_flags, detect_chessboard_clamped, reject_outlier_view
from .charuco import charuco_view
from .coverage import calibration_warnings
from .intrinsics import (
    CalibrationResult,
    ViewDetection,
    calibrate,
    calibrate_views,
    detect_chessboard,
    list_images,
    min_views_for,
    read_view_images,
    require_board_found,
)

__all__ = ["detect_chessboard_checked", "detect_views_checked", "calibrate_checked"]


def detect_chessboard_checked(image, pattern=(9, 6), method: str = "auto", subpix_win: int | None = 11,
                              first_square: str | None = "black", clamp_window: bool = True):
    """Find a checkerboard's inner corners; returns (corners (N, 2) float64 px or None, method used).

    :func:`helpers.calibration.detect_chessboard`, its cornerSubPix window shrunk on small boards to stay clear of
    the neighbouring corners unless ``clamp_window`` is False (:func:`detect_chessboard_clamped`). With
    ``first_square``, the corners come in the canonical order (:func:`canonical_corner_order`).
    """
    if clamp_window:
        corners, used = detect_chessboard_clamped(image, pattern, method, subpix_win)
    else:
        corners, used = detect_chessboard(image, pattern, method, subpix_win)
    if corners is not None and first_square is not None:
        corners, _, _ = canonical_corner_order(to_gray(image), corners, pattern, first_square)
    return corners, used


def detect_views_checked(images, pattern=(9, 6), square: float = 0.025, charuco=None, method: str = "auto",
                         subpix_win: int | None = 11, first_square: str = "black", clamp_window: bool = True,
                         progress: bool = False):
    """Detect the board in every image of a folder or list of paths; returns (views, image_size (w, h)).

    :func:`helpers.calibration.detect_views` with :func:`detect_chessboard_checked`, or with ``charuco`` (a
    cv2.aruco.CharucoBoard; ``pattern``/``square`` ignored) :func:`charuco_view`. Raises ValueError when no image
    can be read or the board is found in none.
    """
    paths = list_images(images)
    if charuco is None:
        obj = board_object_points(pattern, square)
        cols, rows = parse_pattern(pattern)
    views, size = [], None
    for p, img, skipped in read_view_images(paths, progress):
        if img is None:
            views.append(skipped)
            continue
        size = size or (img.shape[1], img.shape[0])
        if charuco is not None:
            c, P, ids = charuco_view(img, charuco)
            used, what = "charuco", "ChArUco corners (>= 6)"
        else:
            c, used = detect_chessboard_checked(img, pattern, method, subpix_win, first_square, clamp_window)
            P, ids, what = obj.copy(), None, f"{cols}x{rows} checkerboard"
        if c is None:
            views.append(ViewDetection(p.name, "no_board", f"no {what} found in {p}"))
        else:
            views.append(ViewDetection(p.name, "found", "", c, P, ids, used))
    what = "ChArUco board" if charuco is not None else f"{cols}x{rows} checkerboard (inner corners)"
    require_board_found(views, size, paths, what)
    return views, size


def calibrate_checked(views, image_size, flags=(), reject_outliers: bool = True, pattern=None,
                      square=None) -> CalibrationResult:
    """Calibrate from detected views: :func:`helpers.calibration.calibrate`, ``flags`` names (:func:`calib_flags`)
    or an int, and the calibration's warnings (:func:`calibration_warnings`).

    ``reject_outliers``: drop the worst view while it is an outlier (:func:`reject_outlier_view`) and
    recalibrate; each dropped view keeps its RMS and the reason.
    """
    flags = calib_flags(flags) if not isinstance(flags, (int, np.integer)) else int(flags)
    res = calibrate(views, image_size, flags, pattern, square)
    active = res.used
    need, n_found = min_views_for(flags), len(active)
    while reject_outliers and reject_outlier_view(res.views, active, need, n_found):
        again = calibrate_views([v.object_points for v in active], [v.corners for v in active], image_size, flags)
        for v, e in zip(active, again["per_view_rms"], strict=True):
            v.rms = float(e)
        res = replace(res, K=again["K"], dist=again["dist"], rms=again["rms"], rvecs=again["rvecs"],
                      tvecs=again["tvecs"])
    res.warnings = calibration_warnings([v.corners for v in active], image_size)
    return res
