"""The synthetic capture renderer: test data with exact ground truth (infrastructure, not a pipeline stage).

Modules: :mod:`.objects` (the procedural tool, keypoints, model files, textures), :mod:`.scene` (settings,
board, object pose, strays, light), :mod:`.camera_paths` (the orbit, the calibration poses), :mod:`.lens`
(pixel rays, projection within the lens model's field), :mod:`.held_out` (the test videos' textures),
:mod:`.render` (one frame: RGB, depth, masks),
:mod:`.labels` (exact keypoints and gt_info), :mod:`.capture` (BOP scene folders, calibration sets),
:mod:`.samples` (the workbook's sample data) and :mod:`.cli` (``python -m helpers twin``).

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .camera_paths import calibration_poses, camera_pose, camera_trajectory
from .capture import render_calibration, render_scene
from .cli import main, main_renders
from .held_out import HELD_OUT_TEXTURES, held_out_texture
from .labels import board_visible, frame_labels
from .lens import lens_projection, pixel_directions, valid_radius
from .objects import (
    MODEL_FILES,
    N_KEYPOINTS,
    TwinObject,
    background_files,
    default_object,
    face_albedo,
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
from .render import Frame, render_frame
from .samples import (
    CALIBRATION_SEED,
    RENDER_VERSION,
    SAMPLE_SCENES,
    ensure_samples,
    main_samples,
    render_samples,
    sample_plan,
)
from .scene import (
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
from .training_views import has_colors, random_setting, render_training_views

__all__ = [
    "CALIBRATION_SEED", "DEFAULT_CAMERA", "DEFAULT_MARKER", "Frame", "HELD_OUT_TEXTURES", "IMAGE_SIZE", "Light",
    "MODEL_FILES", "N_KEYPOINTS", "RENDER_VERSION", "SAMPLE_SCENES", "SETTINGS", "Setting", "Stray",
    "TEST_TEXTURES", "TwinObject", "TwinScene", "background_files", "board_visible", "calibration_poses",
    "camera_pose", "camera_trajectory", "committed_object", "default_object", "ensure_models", "ensure_samples",
    "face_albedo", "frame_labels", "has_colors", "held_out_texture", "lens_projection", "load_object",
    "load_texture", "load_twin_scene", "main", "main_renders", "main_samples", "make_scene", "make_tool_mesh",
    "models_info_entry", "obj_id_from_name", "object_pose", "pixel_directions", "positive_int", "random_setting",
    "render_calibration", "render_frame", "render_samples", "render_scene", "render_training_views", "sample_plan",
    "sample_texture", "scene_geometry", "stray_pose", "surface_keypoints", "texture_names", "valid_radius",
    "write_model_files",
]
