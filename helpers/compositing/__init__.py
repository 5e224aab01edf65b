"""Stage 4 (paper Section III-C): cut the labelled object out and paste it on background photos.

The paper's modules: ``cutouts`` (the object of a labelled frame inside the paper's hull, ``mask_hull/`` or the
projected model vertices: ``load_cutout``), ``backgrounds`` (photos streamed from disk) and ``compositor`` (the
paste's affine, the keypoint transform, the color jitter; ``Compositor``: the hard paste at a random rotation,
scale and position with the exact keypoints, boxes and masks of the composite). They import ``helpers.core`` and
each other only.

Beyond the paper, each importing the paper's modules: ``silhouettes`` (cut-outs from silhouette masks, the exact
visible one or a silhouette's hull: ``load_silhouette_cutout``), ``cutout_selection`` (the frames of whole scenes,
thinned, unusable ones skipped), ``background_sources`` (scikit-image photos, procedural textures, a source picked
by name, a pool of a few decoded backgrounds reused), ``effects`` (occluders, feathered edges, blur, noise, and
``EffectsCompositor``, the compositor with them and the pool), ``lookalikes`` (unlabelled pieces of the object's
own pixels on the backgrounds, so a detector learns its shape, not its colours: ``LookalikeCompositor``),
``label_checks``, and ``scene_writer`` (the
BOP-like scene of composites, labels streamed). ``cli`` is ``python -m helpers composite``: it runs
``cutouts_from_scenes``, ``EffectsCompositor`` (``LookalikeCompositor`` with ``--lookalikes``) and
``write_composite_scene``. Imports ``helpers.core`` and this
folder only, so ``core/`` plus this folder can be copied into a lab project.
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
from .cutouts import CutOut, cut_out, hull_region, labelled_frame, load_cutout, read_mask  # noqa: F401
from .effects import (  # noqa: F401
    EffectsCompositor,
    EffectsConfig,
    add_noise,
    blur,
    draw_occluders,
    feathered_paste,
    noise_tile,
    sensor_effects,
)
from .label_checks import affine_label_error, hull_background_fraction  # noqa: F401
from .lookalikes import LookalikeCompositor, LookalikeConfig, draw_lookalikes, jigsaw, palette_patch  # noqa: F401
from .scene_writer import write_composite_scene  # noqa: F401
from .silhouettes import load_silhouette_cutout, silhouette_hull, silhouette_region  # noqa: F401
