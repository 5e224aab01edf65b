"""Training-time augmentation, beyond the paper (which trains on the frames and composites as they are): color
jitter, random geometry of the hourglass's crops (:class:`CropAugment`) and a zoom and shift of the detector's
input (:func:`zoom_shift`). The draws come from the dataset's generator, seeded by (seed, epoch, index)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from .detector import DetectorConfig

__all__ = ["color_jitter", "CropAugment", "zoom_shift", "visible_part"]


def color_jitter(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Brightness, contrast, per-channel gain, Gaussian noise and (sometimes) blur on a uint8 RGB image (H, W, 3)."""
    x = img.astype(np.float32)
    mean = x.mean()
    contrast = 1 + rng.uniform(-0.3, 0.3)
    gain = (1 + rng.uniform(-0.25, 0.25)) * (1 + rng.uniform(-0.1, 0.1, 3))
    x = ((x - mean) * contrast + mean) * gain.astype(np.float32)
    if rng.random() < 0.3:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.5, 1.2))
    x += rng.normal(0, rng.uniform(0, 6), x.shape).astype(np.float32)
    return np.clip(x, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class CropAugment:
    """Random geometry of the training crops: in-plane rotation up to +-``rotation_deg``, zoom in ``scale``
    (min, max), centre shift up to +-``shift`` of the side."""

    rotation_deg: float = 20.0
    scale: tuple[float, float] = (0.8, 1.25)
    shift: float = 0.08

    def __post_init__(self):
        if not 0 < self.scale[0] <= self.scale[1]:
            raise ValueError(f"CropAugment.scale must be (min, max) with 0 < min <= max; got {self.scale}")
        for name in ("rotation_deg", "shift"):
            if getattr(self, name) < 0:
                raise ValueError(f"CropAugment.{name} must be >= 0; got {getattr(self, name)}")

    def draw(self, rng: np.random.Generator) -> dict:
        """Random arguments of :func:`~helpers.networks.detector.square_crop`: rotation (radians), scale, shift."""
        return {"rotation": np.deg2rad(rng.uniform(-1, 1) * self.rotation_deg),
                "scale": float(np.exp(rng.uniform(np.log(self.scale[0]), np.log(self.scale[1])))),
                "shift": tuple(rng.uniform(-self.shift, self.shift, 2))}


def visible_part(box, config: DetectorConfig) -> np.ndarray:
    """The part (x, y, w, h) of an input-pixel box inside the detector's input, as a detector would see it."""
    x1, y1 = np.clip(box[0], 0, config.in_w), np.clip(box[1], 0, config.in_h)
    x2, y2 = np.clip(box[0] + box[2], 0, config.in_w), np.clip(box[1] + box[3], 0, config.in_h)
    return np.array([x1, y1, x2 - x1, y2 - y1])


def zoom_shift(small: np.ndarray, box, config: DetectorConfig, rng: np.random.Generator):
    """The detector's input (in_h, in_w, 3) zoomed x0.8-1.25 about its centre and shifted by up to 15 % of its
    size (reflected at the edges); returns it and the visible part of the box (x, y, w, h, input px) moved along."""
    c = config
    s = float(np.exp(rng.uniform(np.log(0.8), np.log(1.25))))
    tx, ty = rng.uniform(-0.15, 0.15) * c.in_w, rng.uniform(-0.15, 0.15) * c.in_h
    cx, cy = c.in_w / 2, c.in_h / 2
    # edges: e' = s (e - c) + c + t, in the pixel-edge coordinate (centre + 0.5)
    A = np.array([[s, 0, (1 - s) * cx + tx + 0.5 * (s - 1)], [0, s, (1 - s) * cy + ty + 0.5 * (s - 1)]])
    small = cv2.warpAffine(small, A, (c.in_w, c.in_h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    x0, y0 = s * (box[0] - cx) + cx + tx, s * (box[1] - cy) + cy + ty
    # a box pushed off the edge shrinks as a detector would see it
    return small, visible_part([x0, y0, s * box[2], s * box[3]], c)
