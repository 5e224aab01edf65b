"""Stage 6 (paper Section III-E): pose from keypoints, PnP-RANSAC or depth + Horn, and its evaluation.

The paper's path: ``keypoint_pose`` (the paper's method) and ``metrics`` (scores the results: the paper's tables).
Beyond the paper: ``horn_checks`` (``pose_horn``'s retries, refit and 2D check), ``refinement`` (keypoint depths,
RGB-D Gauss-Newton, ICP), ``color_turn`` (the turn about the long axis from the mesh's colors), ``trials``
(controlled corruptions) and ``add_scores`` (ADD, ADD-S, 2D error, 5 cm / 5 deg); ``cli`` is ``python -m helpers
estimate`` and ``evaluate``. Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be
copied into a lab project.
"""

from .add_scores import ADD_FRACTION, CM_DEG, PROJ_PX, add_error, adds_error, projection_error  # noqa: F401
from .cli import (  # noqa: F401
    estimate_pose,
    estimate_scene,
    keypoint_rows,
    main,
    main_evaluate,
    noisy_gt_keypoints,
    write_bop_results,
)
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
from .horn_checks import keypoint_agreement  # noqa: F401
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
    PAPER_TABLE_I,
    PAPER_TABLE_II,
    PoseErrors,
    evaluate_scene,
    format_tables,
    model_diameter,
    model_points,
    pose_errors,
    read_bop_results,
    rotation_error,
    rpy_error,
    summarize,
    translation_error,
)
from .refinement import (  # noqa: F401
    IcpResult,
    depth_points_near,
    refine_horn_rgbd,
    refine_icp,
    refine_rgbd,
    surface_points,
)
from .trials import SOLVERS, add_occluder, controlled_trials, perturb_keypoints, scene_frames  # noqa: F401
