"""The synthetic capture renderer: test data with exact ground truth (infrastructure, not a pipeline stage).

Modules: :mod:`.objects` (the procedural tool, keypoints, model files, textures, the test videos' held-out
textures), :mod:`.scene` (settings, board, object pose, strays, light), :mod:`.camera` (pixel rays, projection
within the lens model's field, the orbit, the calibration poses), :mod:`.render` (one frame: RGB, depth, masks),
:mod:`.capture` (exact keypoints and gt_info, BOP scene folders, calibration sets), :mod:`.samples` (the workbook's
sample data), :mod:`.training_views` (renders of a mesh in random settings) and :mod:`.cli` (``python -m helpers
twin``, ``python -m helpers renders``).

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .camera import (  # noqa: F401
    calibration_poses,
    camera_pose,
    camera_trajectory,
    lens_projection,
    pixel_directions,
    valid_radius,
)
from .capture import board_visible, frame_labels, render_calibration, render_scene  # noqa: F401
from .cli import main, main_renders  # noqa: F401
from .objects import (  # noqa: F401
    HELD_OUT_TEXTURES,
    MODEL_FILES,
    N_KEYPOINTS,
    TwinObject,
    background_files,
    default_object,
    face_albedo,
    held_out_texture,
    load_object,
    load_texture,
    make_tool_mesh,
    models_info_entry,
    obj_id_from_name,
    sample_texture,
    surface_keypoints,
    texture_names,
    write_model_files,
)
from .render import Frame, render_frame  # noqa: F401
from .samples import (  # noqa: F401
    CALIBRATION_SEED,
    RENDER_VERSION,
    SAMPLE_SCENES,
    ensure_samples,
    main_samples,
    render_samples,
    sample_plan,
)
from .scene import (  # noqa: F401
    DEFAULT_CAMERA,
    DEFAULT_MARKER,
    IMAGE_SIZE,
    SETTINGS,
    TEST_TEXTURES,
    Light,
    Setting,
    Stray,
    TwinScene,
    committed_object,
    ensure_models,
    load_twin_scene,
    make_scene,
    object_pose,
    positive_int,
    scene_geometry,
    stray_pose,
)
from .training_views import has_colors, random_setting, render_training_views  # noqa: F401
