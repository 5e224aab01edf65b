"""Stage 1-2 (paper Section III-A): camera intrinsics from a checkerboard, and T_cam_marker for every frame.

The paper's path: ``board`` (the checkerboard and its object points), ``intrinsics`` (corners, cv2.calibrateCamera,
reprojection errors), ``markers`` (solvePnP per frame). Beyond it:
``board_orientation`` (the 180-degree corner-order ambiguity), ``charuco`` (ChArUco boards), ``coverage`` (corner
coverage of the image), ``cli`` (the command line).

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .board import IMAGE_SUFFIXES, board_object_points, parse_pattern, to_gray  # noqa: F401
from .board_orientation import (  # noqa: F401
    board_orientation,
    canonical_corner_order,
    flip_transform,
    resolve_orientations,
)
from .charuco import (  # noqa: F401
    charuco_board_from_marker,
    charuco_object_points,
    detect_charuco,
    make_charuco_board,
)
from .coverage import coverage_map, coverage_report  # noqa: F401
from .intrinsics import (  # noqa: F401
    CALIB_FLAG_NAMES,
    CalibrationResult,
    ViewDetection,
    calib_flags,
    calibrate,
    calibrate_views,
    detect_chessboard,
    detect_views,
    list_images,
    min_views_for,
    reprojection_errors,
    view_rms,
)
from .markers import (  # noqa: F401
    STATUSES,
    MarkerPose,
    board_pose,
    estimate_frame_pose,
    estimate_poses,
    estimate_scene_poses,
    marker_object_points,
    pose_errors,
    scene_frames,
    write_marker_poses,
)
