"""Held-out textures for the twin's test videos: procedural, seeded, and used by nothing else.

The training and tuning videos dress the table and the surroundings in scikit-image's photos, the same photos
the compositing stage pastes behind the cut-outs, so a figure measured on them says little about a scene the
networks have never seen. The test videos (``test_*`` in :data:`.samples.SAMPLE_SCENES`) use these textures
instead: drawn here from their name's seed, never read from a photo, never used for training or tuning.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["HELD_OUT_TEXTURES", "held_out_texture"]

#: name -> (kind, linear RGB base color); every name starts with "heldout_", so a setting says what it uses.
HELD_OUT_TEXTURES = {
    "heldout_slate": ("noise", (0.16, 0.19, 0.24)),
    "heldout_terrazzo": ("speckle", (0.62, 0.58, 0.52)),
    "heldout_tiles": ("tiles", (0.55, 0.30, 0.22)),
    "heldout_plaid": ("plaid", (0.45, 0.08, 0.08)),
    "heldout_cork": ("speckle", (0.42, 0.26, 0.12)),
    "heldout_mosaic": ("cells", (0.30, 0.45, 0.55)),
    "heldout_concrete": ("noise", (0.40, 0.40, 0.38)),
    "heldout_burlap": ("weave", (0.50, 0.40, 0.22)),
    "heldout_linoleum": ("cells", (0.25, 0.42, 0.20)),
    "heldout_stripes": ("plaid", (0.15, 0.22, 0.45)),
}


def _noise(rng: np.random.Generator, size: int, sigma: float) -> np.ndarray:
    """Smooth unit-variance noise (size, size), Gaussian-blurred white noise of scale ``sigma`` px."""
    n = cv2.GaussianBlur(rng.standard_normal((size, size)).astype(np.float32), (0, 0), sigma,
                         borderType=cv2.BORDER_REFLECT)
    return (n - n.mean()) / (n.std() + 1e-9)


def held_out_texture(name: str, size: int = 512) -> np.ndarray:
    """The held-out texture ``name`` (a key of :data:`HELD_OUT_TEXTURES`): linear RGB float32 (size, size, 3) in
    [0, 1], the same for a name on every run (seeded by the name)."""
    if name not in HELD_OUT_TEXTURES:
        raise ValueError(f"unknown held-out texture {name!r}; known: {sorted(HELD_OUT_TEXTURES)}")
    kind, base = HELD_OUT_TEXTURES[name]
    rng = np.random.default_rng([sum(map(ord, name)), 0x4E1D])
    base = np.asarray(base, np.float32)
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    hue = 0.5 + 0.5 * rng.random(3).astype(np.float32)  # a second color the pattern mixes in
    if kind == "noise":  # mottled stone: two scales of noise
        g = 1 + 0.25 * _noise(rng, size, 30) + 0.10 * _noise(rng, size, 2)
        mix = np.zeros((size, size), np.float32)
    elif kind == "speckle":  # chips of another color in a fine-grained matrix
        g = 1 + 0.08 * _noise(rng, size, 1.5)
        mix = (_noise(rng, size, 3) > 1.3).astype(np.float32)
    elif kind == "tiles":  # square tiles of varying shade, light grout between them
        n = int(rng.integers(6, 10))
        shade = rng.uniform(0.75, 1.25, (n, n)).astype(np.float32)
        i, j = np.minimum((y * n).astype(int), n - 1), np.minimum((x * n).astype(int), n - 1)
        g = shade[i, j] * (1 + 0.05 * _noise(rng, size, 2))
        fy, fx = (y * n) % 1, (x * n) % 1
        mix = ((np.minimum(fy, 1 - fy) < 0.04) | (np.minimum(fx, 1 - fx) < 0.04)).astype(np.float32)
        hue = np.full(3, 0.8, np.float32)
    elif kind == "plaid":  # crossing bands of two periods
        p1, p2 = rng.integers(4, 9), rng.integers(12, 24)
        g = 1 + 0.2 * np.sin(2 * np.pi * p2 * x) * np.sin(2 * np.pi * p2 * y) + 0.04 * _noise(rng, size, 1)
        mix = 0.5 * ((np.sin(2 * np.pi * p1 * x) > 0.6).astype(np.float32) + (np.sin(2 * np.pi * p1 * y) > 0.6))
    elif kind == "cells":  # irregular patches, each its own shade (nearest of jittered seeds)
        n = int(rng.integers(5, 9))
        small = rng.uniform(0.7, 1.3, (n, n)).astype(np.float32)
        g = cv2.resize(small, (size, size), interpolation=cv2.INTER_NEAREST)
        warp = (6 * _noise(rng, size, 12)).astype(np.float32)
        gx, gy = np.meshgrid(np.arange(size, dtype=np.float32), np.arange(size, dtype=np.float32))
        g = cv2.remap(g, gx + warp, gy + warp.T, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REFLECT)
        mix = (g > 1.15).astype(np.float32)
    else:  # "weave": a coarse over-under thread pattern
        p = int(rng.integers(40, 70))
        g = 1 + 0.3 * np.sign(np.sin(2 * np.pi * p * x)) * np.sin(2 * np.pi * p * y) + 0.06 * _noise(rng, size, 1)
        mix = np.zeros((size, size), np.float32)
    rgb = g[..., None] * base * (1 - mix[..., None]) + mix[..., None] * hue * 0.7
    return np.ascontiguousarray(np.clip(rgb, 0, 1).astype(np.float32))
