"""Stage 1-2 (paper Section III-A): camera intrinsics from a checkerboard, and T_cam_marker for every frame.

The paper's path: ``board`` (the checkerboard and its object points), ``intrinsics`` (corners, cv2.calibrateCamera,
reprojection errors), ``markers`` (solvePnP per frame). Beyond it:
``board_orientation`` (the 180-degree corner-order ambiguity), ``charuco`` (ChArUco boards),
``calibration_options`` (cv2.calibrateCamera's flags by name, a cornerSubPix window clear of the neighbouring
corners, outlier views rejected), ``coverage`` (corner coverage of the image, the calibration's warnings),
``marker_status`` (the marker-pose statuses and their report), ``pose_accuracy`` (marker poses against ground
truth), ``cli`` (the command line).

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .board import IMAGE_SUFFIXES, board_object_points, parse_pattern, to_gray  # noqa: F401
from .board_orientation import (  # noqa: F401
    board_orientation,
    canonical_corner_order,
    flip_transform,
    orient_corners,
    resolve_orientations,
)
from .calibration_options import (  # noqa: F401
    CALIB_FLAG_NAMES,
    calib_flags,
    clamped_subpix_window,
    min_views_for,
    reject_outlier_view,
)
from .charuco import charuco_board_from_marker, charuco_object_points, charuco_view, detect_charuco, make_charuco_board  # noqa: F401
from .coverage import calibration_warnings, coverage_map, coverage_report  # noqa: F401
from .intrinsics import (  # noqa: F401
    CalibrationResult,
    ViewDetection,
    calibrate,
    calibrate_views,
    detect_chessboard,
    detect_views,
    list_images,
    reprojection_errors,
    view_rms,
)
from .marker_status import grade_pose, marker_status  # noqa: F401
from .markers import (  # noqa: F401
    STATUSES,
    MarkerPose,
    board_pose,
    estimate_frame_pose,
    estimate_poses,
    estimate_scene_poses,
    marker_object_points,
    scene_frames,
    write_marker_poses,
)
from .pose_accuracy import pose_errors  # noqa: F401
