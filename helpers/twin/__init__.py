"""The synthetic capture renderer: test data with exact ground truth (infrastructure, not a pipeline stage).

Modules: :mod:`.objects` (the procedural tool, keypoints, model files, textures, the test videos' held-out
textures), :mod:`.scene` (settings, board, object pose, strays, light), :mod:`.camera` (pixel rays, projection
within the lens model's field, the orbit, the calibration poses), :mod:`.render` (one frame: RGB, depth, masks),
:mod:`.capture` (exact keypoints and gt_info, BOP scene folders, calibration sets), :mod:`.samples` (the workbook's
sample data), :mod:`.training_views` (renders of a mesh in random settings) and :mod:`.cli` (``python -m helpers
twin``, ``python -m helpers renders``).

The names the rest of the workbook uses are re-exported here; the others are imported from their module.
Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .camera import calibration_poses, camera_trajectory, lens_projection, pixel_directions  # noqa: F401
from .capture import board_visible, frame_labels, render_calibration, render_scene  # noqa: F401
from .cli import main, main_renders  # noqa: F401
from .objects import (  # noqa: F401
    HELD_OUT_TEXTURES,
    LOOKALIKE_TEXTURES,
    N_KEYPOINTS,
    TRAINING_LOOKALIKE_TEXTURES,
    TwinObject,
    default_object,
    face_albedo,
    held_out_texture,
    load_object,
    load_texture,
    lookalike_texture,
    make_tool_mesh,
    obj_id_from_name,
    object_palette,
    surface_keypoints,
    write_model_files,
)
from .render import Frame, render_frame  # noqa: F401
from .samples import (  # noqa: F401
    CALIBRATION_SEED,
    RENDER_VERSION,
    SAMPLE_SCENES,
    ensure_samples,
    render_samples,
    sample_plan,
)
from .scene import (  # noqa: F401
    DEFAULT_CAMERA,
    DEFAULT_MARKER,
    SETTINGS,
    Light,
    Setting,
    TwinScene,
    committed_object,
    load_twin_scene,
    make_scene,
    scene_geometry,
    scene_texture,
    stray_pose,
)
from .training_views import has_colors, random_setting, render_training_views  # noqa: F401
