"""Stage 4 (paper Section III-C): cut the labelled object out and paste it on background photos.

Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can be copied into a lab project.
"""

from .compositor import (  # noqa: F401
    IMAGE_EXTS,
    SKIMAGE_PHOTOS,
    BackgroundPool,
    ColorJitter,
    Composite,
    Compositor,
    CutOut,
    DRConfig,
    Stats,
    affine_label_error,
    apply_color,
    background_source,
    color_matrix,
    cutouts_from_scenes,
    folder_backgrounds,
    hull_background_fraction,
    hull_mask,
    hull_mask_from_points,
    load_cutout,
    mask_bbox,
    mix_dataset,
    parse_ratio,
    paste_affine,
    procedural_background,
    procedural_backgrounds,
    read_dataset_index,
    skimage_backgrounds,
    transform_keypoints,
    write_composite_scene,
    write_dataset_index,
)
