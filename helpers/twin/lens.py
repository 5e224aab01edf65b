"""The twin camera's lens: the ray through each pixel of the distorted image, and projection with the part of the
image plane where OpenCV's lens polynomial can be trusted.

Images are rendered *as captured*: each pixel's ray goes through the undistorted direction of that pixel, so the
images carry the lens distortion that ``cam_dist`` in scene_camera.json describes. OpenCV's polynomial folds
back far outside the field of view, so a point whose normalised radius exceeds the image corners' (plus 10 %)
is flagged rather than projected with it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..core.camera import Camera
from ..core.geometry import project_points, undistort_pixels

__all__ = ["pixel_directions", "valid_radius", "lens_projection"]


def _key(camera: Camera) -> tuple:
    """What the pixel rays depend on, hashable: K, dist, width, height."""
    K = np.ascontiguousarray(camera.K, dtype=np.float64)
    dist = b"" if camera.dist is None else np.ascontiguousarray(camera.dist, dtype=np.float64).tobytes()
    return K.tobytes(), dist, int(camera.width), int(camera.height)


@lru_cache(maxsize=4)
def _directions(K: bytes, dist: bytes, width: int, height: int) -> np.ndarray:
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    D = np.frombuffer(dist, dtype=np.float64) if dist else None
    xy = undistort_pixels(np.stack([u.ravel(), v.ravel()], 1), np.frombuffer(K, dtype=np.float64).reshape(3, 3), D)
    d = np.concatenate([xy, np.ones((len(xy), 1))], 1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d.astype(np.float32)
    d.setflags(write=False)
    return d


def pixel_directions(camera: Camera) -> np.ndarray:
    """Unit ray directions (H*W, 3) float32 in the camera frame through each pixel centre of the distorted image,
    row by row (pixel (u, v) is row ``v * width + u``). Cached per camera; read-only."""
    return _directions(*_key(camera))


@lru_cache(maxsize=4)
def _radius(key: tuple) -> float:
    d = _directions(*key)
    return float(1.1 * np.max(np.hypot(d[:, 0] / d[:, 2], d[:, 1] / d[:, 2])))


def valid_radius(camera: Camera) -> float:
    """Largest normalised radius (x/z, y/z) the image sees (at its corners), +10 %: beyond it the lens model is
    not trusted."""
    return _radius(_key(camera))


def lens_projection(P_cam, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points (N, 3), metres; returns pixels (N, 2) and a mask (N,) of the points the lens
    model covers.

    Points behind the camera or outside the valid radius (where OpenCV's polynomial folds back) are projected
    with the pinhole model and flagged False: their pixels lie beyond the image border in the right direction.
    """
    P = np.asarray(P_cam, dtype=np.float64).reshape(-1, 3)
    z = P[:, 2]
    front = z > 1e-6
    zz = np.where(front, z, 1e-6)
    x, y = P[:, 0] / zz, P[:, 1] / zz
    ok = front & (np.hypot(x, y) < valid_radius(camera))
    K = np.asarray(camera.K, dtype=np.float64)
    uv = np.stack([K[0, 0] * x + K[0, 2], K[1, 1] * y + K[1, 2]], 1)
    if ok.any():
        uv[ok] = project_points(P[ok], K, camera.dist)
    return uv, ok
