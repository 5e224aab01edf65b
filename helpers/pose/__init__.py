"""Stage 6 (paper Section III-E): pose from keypoints, PnP-RANSAC or depth + Horn, and its evaluation.

``keypoint_pose`` is the paper's method; ``refinement`` (RGB-D Gauss-Newton, ICP), ``color_turn`` (the turn about
the long axis from the mesh's colors) and ``trials`` (controlled corruptions) go beyond it; ``cli`` is
``python -m helpers estimate``; ``metrics`` scores the results (the paper's tables). Imports ``helpers.core`` and
this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .cli import estimate_pose, estimate_scene, keypoint_rows, main, noisy_gt_keypoints, write_bop_results  # noqa: F401
from .color_turn import (  # noqa: F401
    COLOR_DEPTH_TOL_M,
    COLOR_MIN_POINTS,
    ROLL_PRIOR_DEG,
    ROLL_PRIOR_WEIGHT,
    ROLL_SPAN_DEG,
    ROLL_STEP_DEG,
    ColoredSurface,
    ColorResult,
    axis_turns,
    color_scores,
    colored_surface,
    refine_roll_color,
    roll_angles_deg,
    roll_prior,
)
from .keypoint_pose import (  # noqa: F401
    DEGENERATE_RATIO,
    PNP_METHODS,
    PoseResult,
    backproject_keypoints,
    consistency_affinity,
    pose_horn,
    pose_pnp,
    spectral_inliers,
)
from .metrics import (  # noqa: F401
    ADD_FRACTION,
    CM_DEG,
    PAPER_TABLE_I,
    PAPER_TABLE_II,
    PROJ_PX,
    PoseErrors,
    add_error,
    adds_error,
    evaluate_scene,
    format_tables,
    model_diameter,
    model_points,
    pose_errors,
    projection_error,
    read_bop_results,
    rotation_error,
    rpy_error,
    summarize,
    translation_error,
)
from .refinement import (  # noqa: F401
    IcpResult,
    depth_points_near,
    keypoint_agreement,
    most_agreeing,
    refine_horn_rgbd,
    refine_icp,
    refine_rgbd,
    surface_points,
)
from .trials import SOLVERS, add_occluder, controlled_trials, perturb_keypoints, scene_frames  # noqa: F401
