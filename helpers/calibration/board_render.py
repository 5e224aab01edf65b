"""Synthetic checkerboard images with a known camera: for tests and experiments with a known answer."""

from __future__ import annotations

import numpy as np

from ..core.geometry import as_camera_matrix, undistort_pixels
from .board import parse_pattern

__all__ = ["render_board_image"]


def render_board_image(K, T_cam_marker, pattern=(9, 6), square: float = 0.025, image_size=(640, 480), dist=None,
                       supersample: int = 3, first_square: str = "black", margin_squares: float = 1.0,
                       background: int = 128) -> np.ndarray:
    """Render a checkerboard seen by a camera: a grayscale uint8 image (h, w).

    The board has (cols + 1) x (rows + 1) squares around its inner corners (corner (col, row) at
    ``(col, row, 0) * square`` in the marker frame), a white margin of ``margin_squares`` squares, and the
    square inside corner 0 colored ``first_square``. Each pixel is undistorted with ``dist``, its ray cut with
    the board plane, and the board's color there averaged over ``supersample``^2 sub-pixels, so lens
    distortion and anti-aliasing are exact up to the sub-pixel grid.
    """
    cols, rows = parse_pattern(pattern)
    K = as_camera_matrix(K)
    T = np.asarray(T_cam_marker, dtype=np.float64)
    w, h = (int(x) for x in image_size)
    s = int(supersample)
    # Sub-pixel centres of the output pixels (OpenCV: integer coordinates at pixel centres).
    offs = (np.arange(s) + 0.5) / s - 0.5
    us = (np.arange(w)[:, None] + offs[None, :]).reshape(-1)
    vs = (np.arange(h)[:, None] + offs[None, :]).reshape(-1)
    uu, vv = np.meshgrid(us, vs)
    uv = np.stack([uu.reshape(-1), vv.reshape(-1)], axis=1)
    xy = undistort_pixels(uv, K, dist)
    rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
    # Ray in the marker frame: origin o, direction r; the board is z = 0.
    R, t = T[:3, :3], T[:3, 3]
    o = -R.T @ t
    r = rays @ R  # (R.T @ ray) for every ray
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -o[2] / r[:, 2]
    X = o[0] + lam * r[:, 0]
    Y = o[1] + lam * r[:, 1]
    valid = np.isfinite(lam) & (lam > 0)
    i = np.floor(X / square)  # square index: square (0, 0) spans corners (0, 0)..(1, 1)
    j = np.floor(Y / square)
    on_squares = valid & (i >= -1) & (i <= cols - 1) & (j >= -1) & (j <= rows - 1)
    m = margin_squares
    on_board = (valid & (X >= -(1 + m) * square) & (X <= (cols + m) * square)
                & (Y >= -(1 + m) * square) & (Y <= (rows + m) * square))
    dark_first = first_square == "black"
    even = ((i + j) % 2) == 0
    black = on_squares & (even == dark_first)
    val = np.full(uv.shape[0], float(background))
    val[on_board] = 255.0
    val[black] = 0.0
    img = val.reshape(h, s, w, s).mean(axis=(1, 3))
    return np.clip(np.round(img), 0, 255).astype(np.uint8)
