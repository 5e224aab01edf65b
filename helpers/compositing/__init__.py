"""Stage 4 (paper Section III-C): cut the labelled object out and paste it on background photos.

The paper's path: ``cutouts`` (the hull-masked object of each labelled frame), ``backgrounds`` (photos streamed
from disk), ``compositor`` (the paste's affine, the keypoint transform, the color jitter, the scene writer) and
``cli``. Beyond the paper: ``procedural`` (texture backgrounds), ``occluders``, ``effects`` (feathered edges,
blur, noise) and ``label_checks``. Imports ``helpers.core`` and this folder only,
so ``core/`` plus this folder can be copied into a lab project.
"""

from .backgrounds import (  # noqa: F401
    IMAGE_EXTS,
    SKIMAGE_PHOTOS,
    BackgroundPool,
    background_source,
    folder_backgrounds,
    skimage_backgrounds,
)
from .cli import main  # noqa: F401
from .compositor import (  # noqa: F401
    ColorJitter,
    Composite,
    Compositor,
    DRConfig,
    apply_color,
    color_matrix,
    paste_affine,
    transform_keypoints,
    write_composite_scene,
)
from .cutouts import CutOut, cutouts_from_scenes, load_cutout, silhouette_hull  # noqa: F401
from .effects import add_noise, blur, feathered_paste, noise_tile, sensor_effects  # noqa: F401
from .label_checks import affine_label_error, hull_background_fraction  # noqa: F401
from .occluders import draw_occluders  # noqa: F401
from .procedural import procedural_background, procedural_backgrounds  # noqa: F401
