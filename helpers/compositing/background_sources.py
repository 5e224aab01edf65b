"""Background sources beyond the paper's 2000 COCO photos from disk, none needing a download: scikit-image's
public-domain / CC0 sample photos, procedural textures (their clutter gives the distractors a real scene has), one
picked by name; and :class:`BackgroundPool`, so N composites decode about N / ``reuse`` images, memory flat in N."""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from .backgrounds import folder_backgrounds

__all__ = ["SKIMAGE_PHOTOS", "skimage_backgrounds", "procedural_background", "procedural_backgrounds",
           "background_source", "BackgroundPool"]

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


def procedural_background(rng: np.random.Generator, size) -> np.ndarray:
    """A random texture (H, W, 3) uint8 for ``size`` = (W, H): multi-octave color noise, optionally stripes or
    tiles, and clutter shapes; cheap (a few ms at 640x480)."""
    W, H = int(size[0]), int(size[1])
    img = np.zeros((H, W, 3), np.float32)
    for octave in range(int(rng.integers(2, 5))):
        cells = int(rng.integers(2, 6)) * (2**octave)
        grid = rng.uniform(0, 255, (cells, cells, 3)).astype(np.float32)
        img += 0.5**octave * cv2.resize(grid, (W, H), interpolation=cv2.INTER_CUBIC)
    img /= img.max() / 255.0 + 1e-6
    kind = int(rng.integers(3))
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    if kind == 1:  # stripes at a random angle and period
        th, period = rng.uniform(0, np.pi), rng.uniform(8, 60)
        s = 0.5 + 0.5 * np.sin((np.cos(th) * xx + np.sin(th) * yy) * (2 * np.pi / period))
        img = img * (0.5 + 0.5 * s[..., None])
    elif kind == 2:  # tiles
        t = int(rng.integers(12, 64))
        chk = ((xx // t + yy // t) % 2).astype(np.float32)
        img = img * (0.6 + 0.4 * chk[..., None])
    out = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(3, 12))):  # clutter: the distractors a real scene has
        color = tuple(int(c) for c in rng.integers(0, 256, 3))
        c = (int(rng.integers(0, W)), int(rng.integers(0, H)))
        r = int(rng.integers(5, max(6, min(W, H) // 5)))
        if rng.random() < 0.5:
            axes = (r, int(rng.integers(3, r + 4)))
            cv2.ellipse(out, c, axes, float(rng.uniform(0, 180)), 0, 360, color, -1, cv2.LINE_AA)
        else:
            pts = np.array(c) + rng.integers(-r, r + 1, (4, 2))
            cv2.fillPoly(out, [pts.astype(np.int32)], color, cv2.LINE_AA)
    return out


def procedural_backgrounds(size, seed: int = 0, stats: Counter | None = None):
    """Stream procedural textures (:func:`procedural_background`) 1-1.5x ``size``, forever, from ``seed``."""
    stats = Counter() if stats is None else stats
    W, H = int(size[0]), int(size[1])
    for i in itertools.count():
        rng = np.random.default_rng([int(seed), 107, i])
        z = float(rng.uniform(1.0, 1.5))
        stats["backgrounds_read"] += 1
        yield f"procedural_{i:06d}", procedural_background(rng, (int(np.ceil(W * z)), int(np.ceil(H * z))))
        i += 1


def background_source(spec, size, seed: int = 0, stats: Counter | None = None):
    """A background stream from ``spec``: a folder path, ``"skimage"`` or ``"procedural"``."""
    if str(spec) == "skimage":
        return skimage_backgrounds(size, seed=seed, stats=stats)
    if str(spec) == "procedural":
        return procedural_backgrounds(size, seed=seed, stats=stats)
    return folder_backgrounds(spec, size, seed=seed, stats=stats)


class BackgroundPool:
    """A few decoded backgrounds (``slots``) held at once, one replaced from the stream every ``reuse`` draws. The
    contents at draw ``i`` depend on ``i`` only (draws come in order 0, 1, 2, ...), so a composite is the same for a
    seed whatever N."""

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
