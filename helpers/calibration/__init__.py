"""Stage 1-2 (paper Section III-A): camera intrinsics from a checkerboard, and T_cam_marker for every frame.

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .intrinsics import (  # noqa: F401
    CALIB_FLAG_NAMES,
    IMAGE_SUFFIXES,
    CalibrationResult,
    ViewDetection,
    board_object_points,
    board_orientation,
    calib_flags,
    calibrate,
    calibrate_views,
    canonical_corner_order,
    charuco_object_points,
    coverage_map,
    coverage_report,
    detect_charuco,
    detect_chessboard,
    detect_views,
    list_images,
    load_intrinsics,
    make_charuco_board,
    min_views_for,
    parse_pattern,
    render_board_image,
    reprojection_errors,
    save_intrinsics,
    undistort_image,
    view_rms,
)
from .markers import (  # noqa: F401
    STATUSES,
    MarkerPose,
    board_pose,
    detect_marker,
    estimate_frame_pose,
    estimate_poses,
    estimate_scene_poses,
    flip_transform,
    marker_object_points,
    pose_errors,
    resolve_orientations,
    scene_frames,
    write_marker_poses,
)
