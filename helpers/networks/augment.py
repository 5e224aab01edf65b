"""Training-time augmentation, beyond the paper (which trains on the frames and composites as they are): color
jitter, random geometry of the hourglass's crops (:class:`CropAugment`), a zoom and shift of the detector's input
(:func:`zoom_shift`) and second-pass windows (:func:`~helpers.networks.zoom.zoomed_sample`).

:class:`AugmentedKeypointDataset` and :class:`AugmentedDetectionDataset` are the datasets of :mod:`.data` with
these draws, the ones the training command line trains on. The draws come from generators seeded by (seed, epoch,
index) (:func:`sample_rng`), so a seed gives the same samples in any order and on any number of processes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .data import DetectionDataset, KeypointDataset
from .detector import DetectorConfig, square_crop
from .hourglass import HourglassConfig
from .zoom import visible_part, zoomed_sample

__all__ = ["color_jitter", "CropAugment", "zoom_shift", "sample_rng", "AugmentedKeypointDataset",
           "AugmentedDetectionDataset"]

#: an item's color jitter draws from the generator of index ``index + COLOR_STREAM``, its geometry from the one of
#: ``index``: the product of two primes (about 8e9) is far beyond any dataset's size, so no item's color stream is
#: another item's geometry stream
COLOR_STREAM = 7919 * 1000003


def sample_rng(seed: int, epoch: int, index: int) -> np.random.Generator:
    """The generator of one sample's random draws: seeded by (seed, epoch, index)."""
    return np.random.default_rng([int(seed), int(epoch), int(index)])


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


class AugmentedKeypointDataset(KeypointDataset):
    """:class:`~helpers.networks.data.KeypointDataset` with each crop zoomed, shifted and rotated as ``geometry``
    (a :class:`CropAugment`) says, and color-jittered, which also trains the network for a detector's imprecise
    boxes. Each epoch (``set_epoch``) draws anew from ``seed``."""

    def __init__(self, items, config: HourglassConfig, seed: int = 0, progress: bool = False,
                 geometry: CropAugment | None = None):
        self.seed = int(seed)
        self.geometry = geometry or CropAugment()
        super().__init__(items, config, progress)

    def __getitem__(self, index: int) -> dict:
        c = self.config
        jitter = self.geometry.draw(sample_rng(self.seed, self.epoch, index))
        A = square_crop(self.items[index].bbox, c.in_size, c.margin, **jitter)  # frame -> crop
        img = color_jitter(self.crop(index, A), sample_rng(self.seed, self.epoch, index + COLOR_STREAM))
        return self.sample(index, img, A)


class AugmentedDetectionDataset(DetectionDataset):
    """:class:`~helpers.networks.data.DetectionDataset` with, on 60 % of the samples, a zoom x0.8-1.25 about the
    centre and a shift of up to 15 % of the frame (:func:`zoom_shift`), and color jitter on all. With
    ``config.zoom`` > 0, ``ZOOM_FRACTION`` of the samples are second-pass windows instead
    (:func:`~helpers.networks.zoom.zoomed_sample`). Each epoch (``set_epoch``) draws anew from ``seed``."""

    #: with ``config.zoom`` > 0, the fraction of training samples that are second-pass windows
    ZOOM_FRACTION = 0.5
    #: the fraction of the other samples that are zoomed and shifted
    ZOOM_SHIFT_FRACTION = 0.6

    def __init__(self, items, config: DetectorConfig, seed: int = 0, progress: bool = False):
        self.seed = int(seed)
        super().__init__(items, config, progress)

    def __getitem__(self, index: int) -> dict:
        c = self.config
        small, box = self.input_and_box(index)
        rng = sample_rng(self.seed, self.epoch, index)
        if c.zoom > 0 and rng.random() < self.ZOOM_FRACTION:
            small, box = zoomed_sample(self.frame(index), self.items[index].bbox, c, rng)
        elif rng.random() < self.ZOOM_SHIFT_FRACTION:
            small, box = zoom_shift(small, box, c, rng)
        small = color_jitter(small, sample_rng(self.seed, self.epoch, index + COLOR_STREAM))
        return self.sample(index, small, box)
