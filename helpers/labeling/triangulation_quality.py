"""Beyond the paper: how well a keypoint is triangulated (Eq. 3), before and after.

Before: bad clicks refused, so a bad click file fails naming the frame and the keypoint instead of giving a wrong
pose (:func:`check_click`, :func:`check_clicked_keypoints`), and ill-conditioned rays (:func:`check_rays`). After:
the point's first-order covariance from the click noise (:func:`triangulation_covariance`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..core.geometry import as_points

__all__ = ["MIN_RAY_ANGLE_DEG", "check_click", "check_clicked_keypoints", "ray_angles_deg", "check_rays",
           "triangulation_covariance"]

#: Default conditioning limit: rays whose widest pairwise angle is below this are "near-parallel".
MIN_RAY_ANGLE_DEG = 2.0


def check_click(uv, fid: int, k, image_size: tuple[int, int] | None = None) -> np.ndarray:
    """Click ``uv`` of keypoint ``k`` in frame ``fid`` as a (2,) float64 px; ValueError unless it is a finite pair
    inside the ``image_size`` (width, height) image (pixel centres at integers, edges at -0.5)."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1)
    if uv.shape != (2,) or not np.all(np.isfinite(uv)):
        raise ValueError(f"frame {fid} keypoint {k}: click must be a finite (u, v) pair; got {uv.tolist()}")
    if image_size is not None:
        w, h = image_size
        if not (-0.5 <= uv[0] <= w - 0.5 and -0.5 <= uv[1] <= h - 0.5):
            raise ValueError(f"frame {fid} keypoint {k}: click ({uv[0]:.1f}, {uv[1]:.1f}) is outside the "
                             f"{w}x{h} image")
    return uv


def check_clicked_keypoints(frames: Mapping, cameras: Mapping, n_kp: int) -> None:
    """ValueError unless every clicked frame (frame id -> {keypoint index: (u, v)}) is one of ``cameras`` and every
    keypoint index is one of the model's ``n_kp``."""
    for fid, kps in frames.items():
        if int(fid) not in cameras:
            raise ValueError(f"clicks on frame {fid}, which is not in the scene's scene_camera.json")
        for k in kps:
            if not 0 <= int(k) < n_kp:
                raise ValueError(f"frame {fid}: keypoint index {k} is outside the model's {n_kp} keypoints "
                                 f"(0..{n_kp - 1})")


def ray_angles_deg(directions) -> np.ndarray:
    """Pairwise angles (N, N) in degrees between ray directions (N, 3) (normalised here)."""
    d = as_points(directions, "directions")
    n = np.linalg.norm(d, axis=1)
    if np.any(n < 1e-12):
        raise ValueError(f"directions must be non-zero; direction {int(np.argmin(n))} has zero length")
    d = d / n[:, None]
    return np.degrees(np.arccos(np.clip(d @ d.T, -1.0, 1.0)))


def check_rays(origins, directions, min_angle_deg: float = MIN_RAY_ANGLE_DEG) -> tuple[np.ndarray, np.ndarray]:
    """``origins`` (N, 3) and unit ``directions`` (N, 3) of N >= 2 rays whose widest pairwise angle is at least
    ``min_angle_deg``; ValueError otherwise."""
    o = as_points(origins, "origins")
    d = as_points(directions, "directions")
    if o.shape != d.shape:
        raise ValueError(f"origins and directions must have the same shape; got {o.shape} and {d.shape}")
    if o.shape[0] < 2:
        raise ValueError(f"at least 2 rays are needed to triangulate a point; got {o.shape[0]}")
    ang = ray_angles_deg(d)
    np.fill_diagonal(ang, -1.0)
    widest = float(ang.max())
    if widest < min_angle_deg:
        i, j = np.unravel_index(int(np.argmax(ang)), ang.shape)
        raise ValueError(
            f"rays are (near-)parallel: the widest angle between any two rays is {widest:.3f} deg "
            f"(rays {i} and {j}) < min_angle_deg = {min_angle_deg:g}; the depth along them is undetermined — "
            "annotate frames with more distinct viewpoints"
        )
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def triangulation_covariance(origins, directions, point, sigma_px: float, focal_px: float) -> np.ndarray:
    """First-order covariance (3, 3), m^2, of the Eq. 3 point from independent click noise on each ray.

    A click with pixel noise ``sigma_px`` and focal length ``focal_px`` displaces ray l perpendicular to itself
    by ``sigma_l = sigma_px * r_l / focal_px`` at range ``r_l``; Eq. 3 then has the sandwich covariance
    ``A^-1 (sum_l sigma_l^2 P_l) A^-1`` with ``A = sum_l P_l`` and ``P_l = I - v_l v_l^T``.
    """
    o = as_points(origins, "origins")
    d = as_points(directions, "directions")
    Q = as_points(point, "point")[0]
    sigma_m = float(sigma_px) * np.linalg.norm(Q[None] - o, axis=1) / float(focal_px)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    A_inv = np.linalg.inv(P.sum(axis=0))
    return A_inv @ np.einsum("n,nij->ij", sigma_m**2, P) @ A_inv
