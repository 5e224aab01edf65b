"""Triangulate clicked keypoints from known camera poses: the closest point to N rays (the paper's Eq. 3).

Section III-C of the paper: a keypoint clicked in several frames of a video whose camera poses ``T_cam_marker``
are known defines one ray per frame, from the camera centre through the (undistorted) click. The rays never
meet exactly (click noise, pose and intrinsics errors), so the keypoint is the point closest to all of them in
the least-squares sense::

    Q = (sum_l (I - v_l v_l^T))^-1  sum_l (I - v_l v_l^T) T_l                                  (Eq. 3)

with ``T_l`` the camera centres and ``v_l`` the unit ray directions, all in the marker frame. Beyond the paper,
:mod:`.triangulation_quality` refuses bad clicks and ill-conditioned rays and gives each point its covariance.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..core.geometry import as_camera_matrix, as_points, as_transform, invert_T, pixel_rays

__all__ = ["triangulate_rays", "frame_camera", "click_rays", "triangulate_clicks"]


def triangulate_rays(origins, directions):
    """The point closest to N rays in the least-squares sense (Eq. 3) and its distance to each ray.

    ``origins`` (N, 3) camera centres ``T_l`` (m), ``directions`` (N, 3) ``v_l`` (normalised here): N >= 2 rays,
    not all parallel. Returns ``Q`` (3,) m and ``distances`` (N,) m from ``Q`` to each ray.
    """
    o = as_points(origins, "origins")
    d = as_points(directions, "directions")
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # (N, 3, 3): onto the plane perpendicular to ray l
    Q = np.linalg.solve(P.sum(axis=0), np.einsum("nij,nj->i", P, o))
    r = np.einsum("nij,nj->ni", P, Q[None] - o)
    return Q, np.linalg.norm(r, axis=1)


def _per_frame(value, fid: int, what: str):
    if isinstance(value, Mapping):
        if fid not in value:
            raise ValueError(f"frame {fid} has clicks but no {what}")
        return value[fid]
    return value


def frame_camera(T_cam_marker_by_frame: Mapping, K, dist, fid: int):
    """The camera of frame ``fid``: (T_cam_marker (4, 4) m, K (3, 3), dist (OpenCV coefficients) or None).

    ``T_cam_marker_by_frame``: frame id -> (4, 4) or None; ``K`` and ``dist``: one value for every frame or a
    mapping frame id -> value. Raises ValueError naming the frame where its pose, K or dist is missing.
    """
    T = T_cam_marker_by_frame.get(fid) if isinstance(T_cam_marker_by_frame, Mapping) else None
    if T is None:
        raise ValueError(f"clicks on frame {fid}, which has no camera pose (T_cam_marker); remove them or "
                         "estimate that frame's marker pose")
    T = as_transform(T, f"T_cam_marker of frame {fid}")
    Kf = as_camera_matrix(_per_frame(K, fid, "camera matrix K"), f"K of frame {fid}")
    return T, Kf, _per_frame(dist, fid, "distortion") if dist is not None else None


def click_rays(clicks, T_cam_marker_by_frame: Mapping, K, dist=None) -> dict[int, list]:
    """Every click as a ray in the marker frame: keypoint index -> [(frame id, origin (3,) m, unit direction (3,)),
    ...] in frame order.

    ``clicks``: ``io.Clicks`` or frame id -> {keypoint index: (u, v) px, on the image as captured};
    ``T_cam_marker_by_frame``, ``K``, ``dist`` as :func:`frame_camera`.
    """
    frames = clicks.frames if hasattr(clicks, "frames") else clicks
    rays: dict[int, list] = {}
    for fid, kps in sorted(frames.items()):
        T, Kf, df = frame_camera(T_cam_marker_by_frame, K, dist, int(fid))
        T_marker_cam = invert_T(T)
        for k, uv in sorted(kps.items()):
            o, d = pixel_rays(np.asarray(uv, dtype=np.float64).reshape(1, 2), Kf, df, T_marker_cam)
            rays.setdefault(int(k), []).append((int(fid), o[0], d[0]))
    return rays


def triangulate_clicks(clicks, T_cam_marker_by_frame: Mapping, K, dist=None) -> dict[int, np.ndarray]:
    """Every keypoint clicked in at least 2 frames, triangulated by Eq. 3: keypoint index -> ``Q`` (3,) m in the
    marker frame. Arguments as :func:`click_rays`."""
    points = {}
    for k, rays in sorted(click_rays(clicks, T_cam_marker_by_frame, K, dist).items()):
        if len(rays) >= 2:
            points[k] = triangulate_rays(np.stack([o for _, o, _ in rays]), np.stack([d for _, _, d in rays]))[0]
    return points
