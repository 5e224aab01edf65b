"""Checks of a paste's labels, beyond the paper: how far keypoints sit from where the warp moves their pixels,
and how much background the paper's hull mask pastes along with the object."""

from __future__ import annotations

import cv2
import numpy as np

from .compositor import transform_keypoints

__all__ = ["affine_label_error", "hull_background_fraction"]


def hull_background_fraction(hull, silhouette) -> float:
    """Fraction of the hull's pixels that are not the object (the background the paper's hull pastes along)."""
    hull = np.asarray(hull) > 0
    n = int(hull.sum())
    if n == 0:
        raise ValueError("hull mask is empty")
    return float((hull & ~(np.asarray(silhouette) > 0)).sum()) / n


def affine_label_error(uv_src, A, out_size, sigma: float = 2.0) -> np.ndarray:
    """How far each transformed keypoint is from where ``cv2.warpAffine`` moves its pixels (px, (N,)).

    A Gaussian spot (``sigma`` px) is drawn at each source keypoint ``uv_src`` (N, 2), warped by ``A`` (2x3) into
    an ``out_size`` = (W, H) image exactly as the compositor warps the cut-out, and its centroid compared with
    ``A`` applied to the keypoint. Keypoints whose spot leaves the image get NaN. A check of the convention
    (pixel centres at integers) that any paste pipeline can run on its own matrices.
    """
    uv = np.asarray(uv_src, dtype=np.float64).reshape(-1, 2)
    A = np.asarray(A, dtype=np.float64)
    W, H = int(out_size[0]), int(out_size[1])
    uv_dst = transform_keypoints(uv, A)
    r = int(np.ceil(4 * sigma))
    R = int(np.ceil(4 * sigma * np.abs(np.linalg.det(A[:, :2])) ** 0.5)) + 2  # the spot's radius after the warp
    out = np.full(len(uv), np.nan)
    for j, ((u, v), (ud, vd)) in enumerate(zip(uv, uv_dst, strict=True)):
        x0, y0 = int(np.floor(u)) - r, int(np.floor(v)) - r
        ys, xs = np.mgrid[y0:y0 + 2 * r + 2, x0:x0 + 2 * r + 2]
        spot = np.exp(-((xs - u) ** 2 + (ys - v) ** 2) / (2 * sigma**2)).astype(np.float32)
        X0, Y0 = int(np.floor(ud)) - R, int(np.floor(vd)) - R
        if X0 < 0 or Y0 < 0 or X0 + 2 * R + 2 > W or Y0 + 2 * R + 2 > H:
            continue
        # spot patch at (x0, y0) -> output patch at (X0, Y0): the same matrix with both offsets folded in
        Ap = np.c_[A[:, :2], A[:, :2] @ (x0, y0) + A[:, 2] - (X0, Y0)]
        w = cv2.warpAffine(spot, Ap, (2 * R + 2, 2 * R + 2))  # bilinear, zero border: the compositor's warp
        yy, xx = np.mgrid[0:2 * R + 2, 0:2 * R + 2]
        cu, cv = (w * xx).sum() / w.sum() + X0, (w * yy).sum() / w.sum() + Y0
        out[j] = float(np.hypot(cu - ud, cv - vd))
    return out
