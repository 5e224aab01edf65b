"""Object masks and boxes in the image: the paper's convex-hull mask of projected model vertices, and BOP's
``[x, y, w, h]`` boxes (pixels) of points and of masks."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["hull_mask", "mask_bbox", "bbox_xywh"]


def hull_mask(uv, image_size: tuple[int, int]) -> np.ndarray:
    """The paper's object mask: the filled convex hull (H, W) bool of projected model vertices ``uv`` (N, 2) px.

    ``image_size`` is (width, height). Non-finite rows (points behind the camera) are dropped and the rest
    rounded to whole pixels; fewer than 3 points give an empty mask.
    """
    w, h = image_size
    m = np.zeros((h, w), dtype=np.uint8)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    uv = uv[np.isfinite(uv).all(axis=1)]
    if uv.shape[0] >= 3:
        hull = cv2.convexHull(np.round(uv).astype(np.int32).reshape(-1, 1, 2))
        cv2.fillPoly(m, [hull.reshape(-1, 2)], 1)
    return m.astype(bool)


def mask_bbox(mask) -> list[int]:
    """Tight box ``[x, y, w, h]`` (px) of the non-zero pixels of ``mask`` (H, W); ``[-1, -1, -1, -1]`` if empty."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask must be (H, W); got {m.shape}")
    m8 = m.astype(np.uint8, copy=False)
    if cv2.countNonZero(m8) == 0:
        return [-1, -1, -1, -1]
    return [int(v) for v in cv2.boundingRect(m8)]


def bbox_xywh(uv, image_size: tuple[int, int] | None = None) -> list[float]:
    """Box ``[x, y, w, h]`` (px) spanned by points ``uv`` (N, 2), non-finite rows dropped.

    Clipped to the image when ``image_size`` (width, height) is given (BOP's bbox_visib side; bbox_obj is
    unclipped); ``[-1, -1, -1, -1]`` when no point is left or the box lies outside the image.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    uv = uv[np.isfinite(uv).all(axis=1)]
    if uv.shape[0] == 0:
        return [-1, -1, -1, -1]
    x0, y0 = uv.min(axis=0)
    x1, y1 = uv.max(axis=0)
    if image_size is not None:
        w, h = image_size
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
        if x1 < x0 or y1 < y0:
            return [-1, -1, -1, -1]
    return [float(x0), float(y0), float(x1 - x0), float(y1 - y0)]
