"""Backgrounds that need no download, beyond the paper's 2000 COCO photos: the public-domain / CC0 sample photos
inside scikit-image, and :func:`background_source`, which picks them, procedural textures or a folder by name."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .backgrounds import folder_backgrounds
from .procedural import procedural_backgrounds

__all__ = ["SKIMAGE_PHOTOS", "skimage_backgrounds", "background_source"]

#: Photos inside scikit-image (``skimage/data``), public domain or CC0 per ``skimage.data``'s docstrings.
SKIMAGE_PHOTOS = ("astronaut.png", "brick.png", "camera.png", "chelsea.png", "clock_motion.png", "coffee.png",
                  "coins.png", "grass.png", "gravel.png", "hubble_deep_field.jpg", "ihc.png", "retina.jpg",
                  "rocket.jpg")


def skimage_backgrounds(size, seed: int = 0, stats: Counter | None = None) -> Iterator[tuple[str, np.ndarray]]:
    """Stream :data:`SKIMAGE_PHOTOS` from the installed scikit-image (no download); grey ones become RGB."""
    import skimage.data

    folder = Path(skimage.data.__file__).parent
    files = [folder / n for n in SKIMAGE_PHOTOS if (folder / n).is_file()]
    if not files:
        raise ValueError(f"none of scikit-image's sample photos is in {folder}")
    yield from folder_backgrounds(files, size, seed=seed, stats=stats)


def background_source(spec, size, seed: int = 0, stats: Counter | None = None):
    """A background stream from ``spec``: a folder path, ``"skimage"`` or ``"procedural"``."""
    if str(spec) == "skimage":
        return skimage_backgrounds(size, seed=seed, stats=stats)
    if str(spec) == "procedural":
        return procedural_backgrounds(size, seed=seed, stats=stats)
    return folder_backgrounds(spec, size, seed=seed, stats=stats)
