"""Stage 6 (paper Section III-E): pose from keypoints, PnP-RANSAC or depth + Horn, and its evaluation.

The paper's path: ``keypoint_pose`` (the paper's method: ``pose_pnp``, and ``pose_horn``: Eq. 1-2, spectral
rejection, Horn) and ``metrics`` (the paper's errors and Tables I and II); they import ``helpers.core`` and each
other only. Beyond the paper, each built on those: ``horn_checks`` (``pose_horn_checked``, the Horn estimator the
pipeline runs: a sub-pixel depth read, retries, refit, 2D check and RGB-D refinement), ``refinement`` (keypoint
depths, RGB-D Gauss-Newton, ICP), ``color_turn`` (the turn about the long axis from the mesh's colors),
``visible_pnp`` (the PnP pose refined on the keypoints it leaves unhidden by the mesh), ``visible_horn``
(Horn again on those keypoints), ``estimate`` (a frame's or
a scene's poses as the pipeline runs them, and the BOP19 results file), ``trials``
(controlled corruptions) and ``add_scores`` (ADD, ADD-S, 2D error, 5 cm / 5 deg, added to the paper's tables);
``cli`` is ``python -m helpers estimate`` and ``evaluate``. Imports ``helpers.core`` and this folder only, so
``core/`` plus this folder can be copied into a lab project.
"""

from .add_scores import (  # noqa: F401
    ADD_FRACTION,
    CM_DEG,
    PROJ_PX,
    PoseScores,
    add_error,
    adds_error,
    model_diameter,
    model_points,
    pass_rates,
    pose_scores,
    projection_error,
    rates_table,
    scene_scores,
    score_tables,
    summarize_scores,
)
from .cli import main, main_evaluate  # noqa: F401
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
    long_axis,
    refine_roll_color,
    roll_angles_deg,
    roll_prior,
)
from .estimate import (  # noqa: F401
    estimate_pose,
    estimate_scene,
    keypoint_rows,
    noisy_gt_keypoints,
    write_bop_results,
)
from .horn_checks import keypoint_agreement, pose_horn_checked, restarted_sets  # noqa: F401
from .keypoint_pose import (  # noqa: F401
    DEGENERATE_RATIO,
    PNP_METHODS,
    PoseResult,
    backproject_keypoints,
    consistency_affinity,
    eigen_order,
    fit_horn,
    greedy_inliers,
    lift_keypoints,
    pixel_depths,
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
    pose_errors,
    read_bop_results,
    rotation_error,
    rpy_error,
    scored_frames,
    summarize,
    translation_error,
)
from .refinement import (  # noqa: F401
    IcpResult,
    depth_points_near,
    keypoint_depths,
    refine_horn_rgbd,
    refine_icp,
    refine_rgbd,
    surface_points,
)
from .trials import SOLVERS, add_occluder, controlled_trials, perturb_keypoints, scene_frames  # noqa: F401
from .visible_horn import pose_horn_visible  # noqa: F401
from .visible_pnp import (  # noqa: F401
    HUBER_PX,
    MIN_VISIBLE,
    PLANAR_RATIO,
    SELF_OCCLUSION_M,
    as_ray_caster,
    coplanar,
    pose_pnp_visible,
    refine_pose_huber,
    self_occluded,
)
