"""Stage 4 (paper Section III-C): cut the labelled object out and paste it on background photos.

The paper's path: ``cutouts`` (the hull-masked object of a labelled frame), ``backgrounds`` (photos streamed
from disk) and ``compositor`` (the paste's affine, the keypoint transform, the color jitter, the composite).
Beyond the paper: ``cutout_selection`` (the frames of whole scenes, thinned, unusable ones skipped),
``silhouettes`` (cut-outs from silhouette masks), ``background_sources`` (scikit-image photos, procedural textures,
a source picked by name, a pool of a few decoded backgrounds reused), ``effects`` (occluders, feathered edges,
blur, noise) and ``label_checks``; ``cli`` is ``python -m helpers composite`` and the scene it writes (the BOP-like
scene folder, labels streamed). Imports ``helpers.core`` and this folder only, so ``core/`` plus this folder can
be copied into a lab project.
"""

from .background_sources import (  # noqa: F401
    SKIMAGE_PHOTOS,
    BackgroundPool,
    background_source,
    procedural_background,
    procedural_backgrounds,
    skimage_backgrounds,
)
from .backgrounds import IMAGE_EXTS, folder_backgrounds  # noqa: F401
from .cli import main, write_composite_scene  # noqa: F401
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
from .effects import add_noise, blur, draw_occluders, feathered_paste, noise_tile, sensor_effects  # noqa: F401
from .label_checks import affine_label_error, hull_background_fraction  # noqa: F401
from .silhouettes import silhouette_hull, silhouette_region  # noqa: F401
