"""Stage 3 (paper Section III-C, Eq. 3): clicks -> triangulated keypoints -> T_marker_obj -> labels in every frame.

The paper's method, importing only ``helpers.core`` and each other: :mod:`.triangulation` (Eq. 3: the clicks as
rays, the point closest to them) and :mod:`.labels` (Horn's fit, propagation into every frame, the box, the hull
mask, writing a BOP scene; :func:`label_scene` and :func:`write_labels` run it alone).

Beyond it, each extra imports the paper's modules and adds one thing: :mod:`.triangulation_quality` (bad clicks
and ill-conditioned rays refused, the triangulated points' covariance and residuals), :mod:`.refinement` (Horn's
pose refined on the clicks), :mod:`.visibility` (ray-cast keypoint visibility, exact silhouettes),
:mod:`.coco_export` (the labels as COCO keypoints), :mod:`.full_labels` (the label step as the pipeline runs it:
:func:`label_scene_full`, :func:`write_labels_full`, the paper's method with the extras above),
:mod:`.uncertainty` (predicted label error, next frame to click), :mod:`.label_report` (the label-quality
report), :mod:`.segments` (a video in segments, each capture from its own clicks), :mod:`.click_planning` (which
frames to click, the click tool's state, simulated clicks), :mod:`.ground_truth` (labels against known poses),
:mod:`.cli` (``python -m helpers label``).

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .click_planning import ClickSession, choose_click_frames, simulate_clicks  # noqa: F401
from .coco_export import coco_keypoints, write_coco_keypoints  # noqa: F401
from .full_labels import LABEL_FILES, label_scene_full, write_labels_full  # noqa: F401
from .ground_truth import (  # noqa: F401
    arrangement_starts,
    ground_truth_labels,
    ground_truth_pose,
    label_errors,
    object_arrangements,
    scene_with_object_as_marker,
)
from .keypoint_sets import relabel_keypoints  # noqa: F401
from .label_report import CONFIRM_PEAK_Z, CONFIRM_SHIFT_PX, appearance_scores, label_report  # noqa: F401
from .labels import (  # noqa: F401
    SCENE_FILES,
    LabelSet,
    as_clicks,
    bbox_batch,
    fit_T_marker_obj,
    hull_mask_in_frame,
    hull_vertices,
    in_image,
    keypoint_box_info,
    label_frames,
    label_scene,
    propagate,
    refuse_existing_labels,
    scene_image_size,
    stack_dists,
    write_label_files,
    write_labels,
    write_mask,
)
from .refinement import refine_T_marker_obj  # noqa: F401
from .segments import (  # noqa: F401
    SegmentedLabels,
    check_segments,
    label_segments,
    parse_frame_range,
    segments_report,
    write_segment_labels,
)
from .triangulation import click_rays, frame_camera, triangulate_clicks, triangulate_rays  # noqa: F401
from .triangulation_quality import (  # noqa: F401
    MIN_RAY_ANGLE_DEG,
    ClickTriangulation,
    TriangulatedKeypoint,
    check_click,
    check_clicked_keypoints,
    check_rays,
    fit_T_marker_obj_checked,
    ray_angles_deg,
    triangulate_clicks_checked,
    triangulate_rays_checked,
    triangulation_covariance,
)
from .uncertainty import (  # noqa: F401
    linear_pose_covariance,
    ml_pose_covariance,
    monte_carlo_uncertainty,
    next_frame_to_annotate,
    pixel_sigma,
    pixel_sigma_linear,
    pose_jacobians,
)
from .visibility import (  # noqa: F401
    DEPTH_TOL,
    FACING_MIN,
    SELF_OCCLUSION_EPS,
    MeshCaster,
    as_caster,
    exact_masks,
    keypoint_visibility,
    render_object,
)
