"""Procedural background textures: color noise, stripes or tiles, and clutter shapes, drawn from a seed.

Beyond the paper, which pasted on COCO photos: textures need no download, and their clutter gives the distractors
a real scene has.
"""

from __future__ import annotations

from collections import Counter

import cv2
import numpy as np

__all__ = ["procedural_background", "procedural_backgrounds"]


def procedural_background(rng: np.random.Generator, size) -> np.ndarray:
    """A random texture (H, W, 3) uint8 for ``size`` = (W, H): multi-octave color noise, optionally stripes or
    tiles, and clutter shapes; cheap (a few ms at 640x480)."""
    W, H = int(size[0]), int(size[1])
    img = np.zeros((H, W, 3), np.float32)
    amp = 1.0
    for octave in range(int(rng.integers(2, 5))):
        cells = int(rng.integers(2, 6)) * (2**octave)
        grid = rng.uniform(0, 255, (cells, cells, 3)).astype(np.float32)
        img += amp * cv2.resize(grid, (W, H), interpolation=cv2.INTER_CUBIC)
        amp *= 0.5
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
    i = 0
    while True:
        rng = np.random.default_rng([int(seed), 107, i])
        z = float(rng.uniform(1.0, 1.5))
        stats["backgrounds_read"] += 1
        yield f"procedural_{i:06d}", procedural_background(rng, (int(np.ceil(W * z)), int(np.ceil(H * z))))
        i += 1
