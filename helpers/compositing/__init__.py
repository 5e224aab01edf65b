"""Stage 4 (paper Section III-C): cut the labelled object out and paste it on background photos.

The paper's path: ``cutouts`` (the hull-masked object of a labelled frame), ``backgrounds`` (photos streamed
from disk), ``compositor`` (the paste's affine, the keypoint transform, the color jitter, the composite) and
``cli``. Beyond the paper: ``cutout_selection`` (the frames of whole scenes, thinned, unusable ones skipped),
``silhouettes`` (cut-outs from silhouette masks), ``sample_backgrounds`` (scikit-image photos, a source picked by
name), ``procedural`` (texture backgrounds), ``background_pool`` (a few decoded backgrounds reused),
``occluders``, ``effects`` (feathered edges, blur, noise), ``scene_writer`` (the BOP-like scene folder, labels
streamed) and ``label_checks``. Imports ``helpers.core`` and this folder only,
so ``core/`` plus this folder can be copied into a lab project.
"""

from .background_pool import BackgroundPool  # noqa: F401
from .backgrounds import IMAGE_EXTS, folder_backgrounds  # noqa: F401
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
)
from .cutout_selection import cutouts_from_scenes  # noqa: F401
from .cutouts import CutOut, load_cutout  # noqa: F401
from .effects import add_noise, blur, feathered_paste, noise_tile, sensor_effects  # noqa: F401
from .label_checks import affine_label_error, hull_background_fraction  # noqa: F401
from .occluders import draw_occluders  # noqa: F401
from .procedural import procedural_background, procedural_backgrounds  # noqa: F401
from .sample_backgrounds import SKIMAGE_PHOTOS, background_source, skimage_backgrounds  # noqa: F401
from .scene_writer import write_composite_scene  # noqa: F401
from .silhouettes import silhouette_hull, silhouette_region  # noqa: F401
