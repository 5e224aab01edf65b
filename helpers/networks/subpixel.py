"""Sub-pixel keypoints, beyond the paper's integer heatmap peak: a second-order Taylor step on the log-heatmap at
the argmax (Zhang et al., "DARK", 2020), exact for a Gaussian peak. :func:`decode_heatmaps_subpixel` is the
decoder the pipeline runs (:mod:`.inference`); :func:`~helpers.networks.hourglass.decode_heatmaps` is the paper's."""

from __future__ import annotations

import cv2
import numpy as np

from .hourglass import decode_heatmaps, heatmap_array

__all__ = ["decode_heatmaps_subpixel", "taylor_step"]


def decode_heatmaps_subpixel(heatmaps, blur_sigma: float = 0.0) -> np.ndarray:
    """Keypoints (..., K, 3) from heatmaps (..., K, H, W) (array or tensor): x, y in heatmap px and the confidence.

    The paper's integer argmax (:func:`~helpers.networks.hourglass.decode_heatmaps`), then the sub-pixel step of
    :func:`taylor_step` (after smoothing by ``blur_sigma`` heatmap px), except at the border; the confidence is the
    map's maximum.
    """
    hm = heatmap_array(heatmaps)
    out = decode_heatmaps(hm)
    H, W = hm.shape[-2:]
    flat, peaks = hm.reshape(-1, H, W), out.reshape(-1, 3)
    x, y = peaks[:, 0].astype(np.int64), peaks[:, 1].astype(np.int64)
    i = np.nonzero((x >= 1) & (x <= W - 2) & (y >= 1) & (y <= H - 2))[0]
    if i.size:
        peaks[i, :2] += taylor_step(flat[i], x[i], y[i], blur_sigma)
    return peaks.reshape(out.shape)


def taylor_step(maps: np.ndarray, x: np.ndarray, y: np.ndarray, blur_sigma: float = 0.0) -> np.ndarray:
    """Steps (N, 2) dx, dy in heatmap px, within +-0.5, from the integer peaks x, y (N,) of ``maps`` (N, H, W).

    Solves ``H d = -g`` with the gradient g and Hessian H of ``log(map)`` at the peak by central differences (the
    peaks must lie at least one pixel inside the border); where H is not negative definite the step is 0.
    ``blur_sigma`` > 0 (heatmap px) smooths the maps first, which makes a network's ragged peaks closer to
    Gaussians (DARK's "modulation").
    """
    m = np.stack([cv2.GaussianBlur(hm, (0, 0), blur_sigma) for hm in maps]) if blur_sigma > 0 else maps

    def L(dy, dx):
        return np.log(np.maximum(m[np.arange(len(m)), y + dy, x + dx], 1e-10))

    c0 = L(0, 0)
    gx = 0.5 * (L(0, 1) - L(0, -1))
    gy = 0.5 * (L(1, 0) - L(-1, 0))
    hxx = L(0, 1) - 2 * c0 + L(0, -1)
    hyy = L(1, 0) - 2 * c0 + L(-1, 0)
    hxy = 0.25 * (L(1, 1) - L(1, -1) - L(-1, 1) + L(-1, -1))
    det = hxx * hyy - hxy**2
    ok = (hxx < 0) & (det > 1e-12)
    safe = np.where(ok, det, 1.0)
    dx = -(hyy * gx - hxy * gy) / safe
    dy = -(hxx * gy - hxy * gx) / safe
    ok &= np.isfinite(dx) & np.isfinite(dy)
    return np.clip(np.where(ok[:, None], np.stack([dx, dy], -1), 0.0), -0.5, 0.5)
