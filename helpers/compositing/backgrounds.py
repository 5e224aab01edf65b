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

__all__ = ["IMAGE_EXTS", "SKIMAGE_PHOTOS", "folder_backgrounds", "skimage_backgrounds", "background_source",
           "BackgroundPool"]

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")

#: Photos inside scikit-image (``skimage/data``), public domain or CC0 per ``skimage.data``'s docstrings.
SKIMAGE_PHOTOS = ("astronaut.png", "brick.png", "camera.png", "chelsea.png", "clock_motion.png", "coffee.png",
                  "coins.png", "grass.png", "gravel.png", "hubble_deep_field.jpg", "ihc.png", "retina.jpg",
                  "rocket.jpg")

_MIN_SIDE = 32  # px: smaller files are skipped


def folder_backgrounds(paths, size, seed: int = 0, stats: Counter | None = None) -> Iterator[tuple[str, np.ndarray]]:
    """Stream (name, RGB uint8 image) from a folder (searched recursively) or a list of files, forever.

    Files come in a seeded random order, reshuffled each pass. Each image is resized, aspect kept, to cover
    ``size`` = (W, H) at a random 1-1.5x of the covering scale (the compositor then crops it). Counted in
    ``stats``: ``backgrounds_read``, ``backgrounds_upscaled`` and, each file once, ``backgrounds_unreadable``
    and ``backgrounds_small`` (a side under 32 px), which are skipped. Raises FileNotFoundError for a missing
    folder and ValueError for a folder without images, or when a whole pass finds no readable image.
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
        files, where = [Path(p) for p in paths], "the background list"
        if not files:
            raise ValueError("the background list is empty")
    W, H = int(size[0]), int(size[1])
    skipped: dict[Path, str] = {}
    n_pass = n_read = 0
    while True:
        good = 0
        for j in np.random.default_rng([int(seed), 101, n_pass]).permutation(len(files)):
            p = files[int(j)]
            if p in skipped:
                continue
            # BGR, swapped to RGB only after resizing: a large photo costs one copy
            img = cv2.imread(str(p), cv2.IMREAD_COLOR) if p.is_file() else None
            why = "unreadable" if img is None else "small" if min(img.shape[:2]) < _MIN_SIDE else None
            if why:
                skipped[p] = why
                stats[f"backgrounds_{why}"] += 1
                continue
            good += 1
            n_read += 1
            stats["backgrounds_read"] += 1
            h, w = img.shape[:2]
            cover = max(W / w, H / h)
            if cover > 1:
                stats["backgrounds_upscaled"] += 1
            s = cover * float(np.random.default_rng([int(seed), 103, n_read]).uniform(1.0, 1.5))
            new = (max(W, int(np.ceil(w * s))), max(H, int(np.ceil(h * s))))
            img = cv2.resize(img, new, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
            yield p.name, cv2.cvtColor(img, cv2.COLOR_BGR2RGB, dst=img)
        if good == 0:
            n_bad = list(skipped.values()).count("unreadable")
            raise ValueError(f"no readable background image in {where}: {n_bad} unreadable, {len(skipped) - n_bad} "
                             f"smaller than {_MIN_SIDE} px, of {len(files)} files")
        n_pass += 1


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


class BackgroundPool:
    """A few decoded backgrounds (``slots``) held at once, one replaced from the stream every ``reuse`` draws.

    So N composites decode about N / ``reuse`` photos, whatever N. The contents at draw ``i`` depend on ``i``
    only (draws come in order 0, 1, 2, ...), so a composite is the same for a seed whatever N.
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
                self.slots[(self._last // self.reuse - 1) % len(self.slots)] = self._next()
        # int(uniform(0, n)) rather than integers(n): every draw of a composite takes one double of its stream
        return self.slots[int(rng.uniform(0, len(self.slots)))]
