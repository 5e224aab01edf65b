"""Image effects of a composite beyond the paper's paste: a feathered object edge, blur and sensor noise.

None moves a label: the keypoints, boxes and masks of a composite are those of the hard paste.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = ["feathered_paste", "blur", "noise_tile", "add_noise", "sensor_effects"]


def _odd_kernel(sigma: float) -> int:
    """Gaussian kernel width covering +-2 sigma: the rest of the Gaussian changes nothing in uint8."""
    return 2 * int(math.ceil(2 * sigma)) + 1


def feathered_paste(view: np.ndarray, rgb: np.ndarray, mask: np.ndarray, sigma: float) -> None:
    """Blend ``rgb`` (h, w, 3) uint8 over ``view`` (h, w, 3) uint8, in place, through the hard ``mask`` (h, w) uint8
    0/255 blurred by a Gaussian of ``sigma`` px; at least half opaque inside the mask, so the label stays the mask.
    ``sigma`` 0: the hard paste of the mask.
    """
    if sigma <= 0:
        cv2.copyTo(rgb, mask, view)
        return
    k = _odd_kernel(sigma)
    a = cv2.max(cv2.GaussianBlur(mask, (k, k), sigma), cv2.min(mask, 128))
    a3 = cv2.merge((a, a, a))
    fg = cv2.multiply(rgb, a3, scale=1 / 255)
    bg = cv2.multiply(view, cv2.bitwise_not(a3), scale=1 / 255)
    cv2.add(fg, bg, dst=view)


def blur(img: np.ndarray, sigma: float) -> None:
    """Gaussian blur of ``sigma`` px of an image (H, W, 3) uint8, in place (a defocused or moving camera)."""
    k = _odd_kernel(sigma)
    cv2.GaussianBlur(img, (k, k), sigma, dst=img)


#: Margin (px) of the noise tile around the image: a composite crops it at a random offset in [0, NOISE_MARGIN].
NOISE_MARGIN = 64


def noise_tile(seed: int, size) -> np.ndarray:
    """Gaussian noise (H + 64, W + 64, 3) uint8 centred at 128 (sigma 32) for images of ``size`` = (W, H).

    Drawn once per compositor and cropped at a random offset per image: no large random draw per composite.
    """
    W, H = int(size[0]), int(size[1])
    rng = np.random.default_rng([int(seed), 109])
    return np.clip(rng.normal(128, 32, (H + NOISE_MARGIN, W + NOISE_MARGIN, 3)), 0, 255).astype(np.uint8)


def add_noise(img: np.ndarray, tile: np.ndarray, sigma: float, offset) -> np.ndarray:
    """``img`` (H, W, 3) uint8 plus zero-mean noise of ``sigma`` (grey levels) cut from ``tile`` at ``offset``
    = (x, y) (see :func:`noise_tile`), saturated to 0-255."""
    H, W = img.shape[:2]
    x, y = int(offset[0]), int(offset[1])
    g = sigma / 32.0
    return cv2.addWeighted(img, 1.0, tile[y:y + H, x:x + W], g, -128.0 * g)


def sensor_effects(img: np.ndarray, cfg, tile: np.ndarray, rng: np.random.Generator):
    """Blur (probability ``cfg.p_blur``) then noise (``cfg.p_noise``) of ``img`` (H, W, 3) uint8, sigmas drawn
    from ``cfg.blur_sigma`` / ``cfg.noise_sigma`` (0 when not applied). Returns (image, blur_sigma, noise_sigma)."""
    blur_sigma = rng.uniform(*cfg.blur_sigma) if rng.random() < cfg.p_blur else 0.0
    if blur_sigma > 0:
        blur(img, blur_sigma)
    noise_sigma = rng.uniform(*cfg.noise_sigma) if rng.random() < cfg.p_noise else 0.0
    if noise_sigma > 0:
        ny, nx = int(rng.uniform(0, NOISE_MARGIN + 1)), int(rng.uniform(0, NOISE_MARGIN + 1))
        img = add_noise(img, tile, noise_sigma, (nx, ny))
    return img, blur_sigma, noise_sigma
