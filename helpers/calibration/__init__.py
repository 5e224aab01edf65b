"""Stage 1-2 (paper Section III-A): camera intrinsics from a checkerboard, and T_cam_marker for every frame.

The paper's method, importing ``helpers.core`` and each other only: ``board`` (the checkerboard and its object
points), ``intrinsics`` (corners by cv2.findChessboardCorners(SB) and cv2.cornerSubPix, cv2.calibrateCamera once
from every view, reprojection errors), ``markers`` (each frame's ``T_cam_marker`` by planar solvePnP on the
board's corners, the poses written as a BOP scene).

Beyond it, each module importing the paper's and adding one thing: ``board_orientation`` (the 180-degree
corner-order ambiguity settled by the board's colors and the neighbouring frames), ``charuco`` (ChArUco boards),
``calibration_options`` (cv2.calibrateCamera's flags by name, a cornerSubPix window clear of the neighbouring
corners, outlier views rejected), ``coverage`` (corner coverage of the image, the calibration's warnings),
``marker_status`` (the marker-pose statuses and their report), ``pose_accuracy`` (marker poses against ground
truth). What the pipeline runs joins them: ``checked_calibration`` (``detect_views_checked``,
``calibrate_checked``) and ``checked_markers`` (``estimate_scene_poses_checked``, ``write_marker_poses_checked``);
``cli`` is the command line (``python -m helpers calibrate`` and ``marker-poses``).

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
    detect_chessboard_clamped,
    reject_outlier_view,
)
from .charuco import (  # noqa: F401
    charuco_board_from_marker,
    charuco_object_points,
    charuco_squares,
    charuco_view,
    detect_charuco,
    make_charuco_board,
)
from .checked_calibration import calibrate_checked, detect_chessboard_checked, detect_views_checked  # noqa: F401
from .checked_markers import (  # noqa: F401
    estimate_frame_pose_checked,
    estimate_poses_checked,
    estimate_scene_poses_checked,
    marker_object_points_checked,
    write_marker_poses_checked,
)
from .coverage import calibration_warnings, coverage_map, coverage_report  # noqa: F401
from .intrinsics import (  # noqa: F401
    CalibrationResult,
    ViewDetection,
    calibrate,
    calibrate_views,
    detect_chessboard,
    detect_views,
    find_chessboard,
    list_images,
    min_views_for,
    read_view_images,
    refine_corners,
    reprojection_errors,
    require_board_found,
    subpix_window,
    view_rms,
)
from .marker_status import STATUSES, grade_pose, marker_status  # noqa: F401
from .markers import (  # noqa: F401
    MarkerPose,
    board_pose,
    estimate_frame_pose,
    estimate_poses,
    estimate_scene_poses,
    marker_object_points,
    scene_depth_scales,
    scene_frames,
    scene_images,
    scene_marker,
    write_marker_poses,
)
from .pose_accuracy import pose_errors  # noqa: F401
