"""Backgrounds streamed from disk, never all in memory: any folder of photos (the paper used 2000 COCO images),
the public-domain / CC0 sample photos inside scikit-image, or procedural textures; a small pool holds a few.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from .procedural import procedural_backgrounds

__all__ = [
    "IMAGE_EXTS",
    "SKIMAGE_PHOTOS",
    "folder_backgrounds",
    "skimage_backgrounds",
    "background_source",
    "BackgroundPool",
]

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")

#: Photos shipped inside scikit-image (``skimage/data``), all public domain or CC0 per their docstrings in
#: ``skimage.data``; read from the installed package, never downloaded.
SKIMAGE_PHOTOS = (
    "astronaut.png",
    "brick.png",
    "camera.png",
    "chelsea.png",
    "clock_motion.png",
    "coffee.png",
    "coins.png",
    "grass.png",
    "gravel.png",
    "hubble_deep_field.jpg",
    "ihc.png",
    "retina.jpg",
    "rocket.jpg",
)


def _fit_background(img: np.ndarray, size, zoom: float, stats: Counter) -> np.ndarray:
    """Resize so the image covers ``size`` = (W, H) at ``zoom`` (>= 1) times the covering scale, aspect kept."""
    W, H = int(size[0]), int(size[1])
    h, w = img.shape[:2]
    cover = max(W / w, H / h)
    if cover > 1:
        stats["backgrounds_upscaled"] += 1
    s = cover * zoom
    new = (max(W, int(np.ceil(w * s))), max(H, int(np.ceil(h * s))))
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    return cv2.resize(img, new, interpolation=interp)


def folder_backgrounds(
    paths, size, seed: int = 0, stats: Counter | None = None, min_side: int = 32, zoom=(1.0, 1.5)
) -> Iterator[tuple[str, np.ndarray]]:
    """Stream backgrounds from a folder (or an explicit list of files), forever, one decoded image at a time.

    Files are visited in a seeded random order, reshuffled each pass. Unreadable files are skipped and counted
    (``stats["backgrounds_unreadable"]``, each file once), as are images with a side under ``min_side`` px
    (``backgrounds_small``). Each image is resized so it covers the output ``size`` = (W, H) at a random 1-1.5x
    of the covering scale (upscaled when smaller than the output, counted in ``backgrounds_upscaled``; never
    stretched); the compositor then takes a random crop. Yields (name, RGB uint8 image).

    Raises FileNotFoundError for a missing folder and ValueError for a folder without images, or when a whole
    pass finds no readable image.
    """
    stats = Counter() if stats is None else stats
    if isinstance(paths, (str, Path)):
        folder = Path(paths)
        if not folder.is_dir():
            raise FileNotFoundError(f"background folder {folder} does not exist")
        files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_EXTS and p.is_file())
        where = str(folder)
        if not files:
            raise ValueError(f"background folder {folder} holds no images (looked for {', '.join(IMAGE_EXTS)})")
    else:
        files = [Path(p) for p in paths]
        where = "the background list"
        if not files:
            raise ValueError("the background list is empty")
    bad: set[str] = set()
    small: set[str] = set()
    n_pass = n_read = 0
    while True:
        order = np.random.default_rng([int(seed), 101, n_pass]).permutation(len(files))
        good = 0
        for j in order:
            p = files[int(j)]
            if str(p) in bad or str(p) in small:
                continue
            # BGR, swapped to RGB only after resizing: a large photo costs one copy
            img = cv2.imread(str(p), cv2.IMREAD_COLOR) if p.is_file() else None
            if img is None:
                bad.add(str(p))
                stats["backgrounds_unreadable"] += 1
                continue
            if min(img.shape[:2]) < min_side:
                small.add(str(p))
                stats["backgrounds_small"] += 1
                continue
            good += 1
            n_read += 1
            stats["backgrounds_read"] += 1
            z = float(np.random.default_rng([int(seed), 103, n_read]).uniform(*zoom))
            fitted = _fit_background(img, size, z, stats)
            del img
            yield p.name, cv2.cvtColor(fitted, cv2.COLOR_BGR2RGB, dst=fitted)
        if good == 0:
            raise ValueError(
                f"no readable background image in {where}: {len(bad)} unreadable, {len(small)} smaller than "
                f"{min_side} px, of {len(files)} files"
            )
        n_pass += 1


def skimage_backgrounds(size, seed: int = 0, stats: Counter | None = None) -> Iterator[tuple[str, np.ndarray]]:
    """Stream the public-domain/CC0 photos shipped inside scikit-image (:data:`SKIMAGE_PHOTOS`), read from the
    installed package's data folder (no download); grayscale ones become 3-channel."""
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


class BackgroundPool:
    """A few decoded backgrounds held at once, one replaced from the stream every ``reuse`` draws.

    So N composites decode about N / ``reuse`` photos and memory stays at ``slots`` images whatever N is. The
    contents at draw ``i`` depend on ``i`` only (draws must come in order 0, 1, 2, ...), so a composite is the
    same for a seed whatever N.
    """

    def __init__(self, stream: Iterator[tuple[str, np.ndarray]], slots: int = 8, reuse: int = 4):
        if slots < 1 or reuse < 1:
            raise ValueError(f"slots and reuse must be >= 1; got {slots}, {reuse}")
        self.stream = iter(stream)
        self.slots = [self._next() for _ in range(int(slots))]
        self.reuse = int(reuse)
        self._last = 0

    def _next(self) -> tuple[str, np.ndarray]:
        try:
            return next(self.stream)
        except StopIteration:
            raise ValueError("the background stream ended: give an endless one (the sources here cycle)") from None

    def draw(self, i: int, rng: np.random.Generator) -> tuple[str, np.ndarray]:
        """Background (name, image) for composite ``i``, picked by ``rng`` among the slots."""
        if i < self._last:
            raise ValueError(f"draws must come in order; asked for {i} after {self._last}")
        while self._last < i:
            self._last += 1
            if self._last % self.reuse == 0:
                k = (self._last // self.reuse - 1) % len(self.slots)
                self.slots[k] = self._next()
        # int(uniform(0, n)) rather than integers(n): every draw of a composite takes one double of its stream
        return self.slots[int(rng.uniform(0, len(self.slots)))]

