"""The checkerboard: its size in inner corners, its corners in the marker frame, and the gray image OpenCV reads.

Marker frame (GUIDE): inner corner (col, row) sits at ``(col, row, 0) * square`` metres, z into the board, listed
row by row (col runs fastest), the order of OpenCV's detectors.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["IMAGE_SUFFIXES", "parse_pattern", "board_object_points", "to_gray"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def parse_pattern(text) -> tuple[int, int]:
    """``"9x6"`` (or a pair) -> (cols, rows) of inner corners; both must be integers >= 2."""
    is_text = isinstance(text, str)
    parts = text.lower().replace("*", "x").split("x") if is_text else text
    try:
        cols, rows = (int(p) for p in parts)
    except (TypeError, ValueError):
        want = "look like '9x6' (inner corners cols x rows)" if is_text else "be two integers (cols, rows)"
        raise ValueError(f"pattern must {want}; got {text!r}") from None
    if cols < 2 or rows < 2:
        raise ValueError(f"pattern needs at least 2x2 inner corners; got {cols}x{rows}")
    return cols, rows


def board_object_points(pattern=(9, 6), square: float = 0.025) -> np.ndarray:
    """Inner corners of a checkerboard in the marker frame, (cols * rows, 3) metres, in detection order (above)."""
    cols, rows = parse_pattern(pattern)
    if not square > 0:
        raise ValueError(f"square must be > 0 (metres); got {square}")
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float64)
    return np.concatenate([grid * float(square), np.zeros((grid.shape[0], 1))], axis=1)


def to_gray(image) -> np.ndarray:
    """An (H, W) uint8 image for OpenCV's detectors from (H, W), (H, W, 3) RGB or (H, W, 4) RGBA.

    Non-uint8 gray images are stretched to 0..255.
    """
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_RGBA2GRAY)
    if img.ndim != 2:
        raise ValueError(f"image must be (H, W) or (H, W, 3); got shape {img.shape}")
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return img
