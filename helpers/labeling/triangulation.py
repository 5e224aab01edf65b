"""Triangulate clicked keypoints from known camera poses: the closest point to N rays (the paper's Eq. 3).

Section III-C of the paper: a keypoint clicked in several frames of a video whose camera poses ``T_cam_marker``
are known defines one ray per frame, from the camera centre through the (undistorted) click. The rays never
meet exactly (click noise, pose and intrinsics errors), so the keypoint is the point closest to all of them in
the least-squares sense::

    Q = (sum_l (I - v_l v_l^T))^-1  sum_l (I - v_l v_l^T) T_l                                  (Eq. 3)

with ``T_l`` the camera centres and ``v_l`` the unit ray directions, all in the marker frame. Beyond the paper
(:mod:`.triangulation_quality`): bad clicks and ill-conditioned rays are refused, and each point gets its
covariance.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..core.geometry import as_camera_matrix, as_transform, invert_T, pixel_rays, project_points, transform_points
from .triangulation_quality import MIN_RAY_ANGLE_DEG, check_click, check_rays, ray_angles_deg, triangulation_covariance

__all__ = ["MIN_RAY_ANGLE_DEG", "TriangulatedKeypoint", "ClickTriangulation", "ray_angles_deg", "triangulate_rays",
           "triangulation_covariance", "triangulate_clicks"]


def triangulate_rays(origins, directions, min_angle_deg: float = MIN_RAY_ANGLE_DEG):
    """The point closest to N rays in the least-squares sense (Eq. 3) and its distance to each ray.

    ``origins`` (N, 3) camera centres ``T_l`` (m, N >= 2), ``directions`` (N, 3) ``v_l`` (normalised here);
    raises if the widest angle between any two rays is below ``min_angle_deg``.
    Returns ``Q`` (3,) m and ``distances`` (N,) m from ``Q`` to each ray.
    """
    o, d = check_rays(origins, directions, min_angle_deg)
    P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # (N, 3, 3): onto the plane perpendicular to ray l
    Q = np.linalg.solve(P.sum(axis=0), np.einsum("nij,nj->i", P, o))
    r = np.einsum("nij,nj->ni", P, Q[None] - o)
    return Q, np.linalg.norm(r, axis=1)


@dataclass
class TriangulatedKeypoint:
    """One keypoint triangulated from clicks.

    ``point`` (3,) and ``covariance`` (3, 3) in the marker frame (m, m^2); ``frames`` the clicked frame ids,
    ``ray_distances`` (n,) m and ``reprojection_px`` (n,) the residual of each click against ``point``.
    """

    index: int
    point: np.ndarray
    covariance: np.ndarray
    frames: list[int]
    ray_distances: np.ndarray
    reprojection_px: np.ndarray
    widest_angle_deg: float


@dataclass
class ClickTriangulation:
    """``points``: keypoint index -> TriangulatedKeypoint; ``skipped``: keypoint index -> why it was not."""

    points: dict[int, TriangulatedKeypoint] = field(default_factory=dict)
    skipped: dict[int, str] = field(default_factory=dict)

    def indices(self) -> np.ndarray:
        return np.array(sorted(self.points), dtype=int)

    def stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(indices (M,), points (M, 3), covariances (M, 3, 3)) in index order."""
        idx = self.indices()
        if idx.size == 0:
            return idx, np.zeros((0, 3)), np.zeros((0, 3, 3))
        return idx, np.stack([self.points[i].point for i in idx]), np.stack([self.points[i].covariance for i in idx])


def _per_frame(value, fid: int, what: str):
    if isinstance(value, Mapping):
        if fid not in value:
            raise ValueError(f"frame {fid} has clicks but no {what}")
        return value[fid]
    return value


def triangulate_clicks(clicks, T_cam_marker_by_frame: Mapping, K, dist=None, sigma_px: float = 2.0,
                       min_angle_deg: float = MIN_RAY_ANGLE_DEG, image_size: tuple[int, int] | None = None,
                       strict: bool = True) -> ClickTriangulation:
    """Triangulate every clicked keypoint in the marker frame (a :class:`ClickTriangulation`).

    ``clicks``: ``io.Clicks`` or frame id -> {keypoint index: (u, v) px, on the image as captured};
    ``T_cam_marker_by_frame``: frame id -> (4, 4) m or None; ``K`` (3, 3) and ``dist`` (OpenCV coefficients or
    None), each also as a mapping frame id -> value; ``sigma_px`` the click noise for the covariance;
    ``image_size`` (width, height): clicks outside raise. ``strict``: raise on a keypoint with fewer than 2
    views or near-parallel rays, else record it in ``skipped``.
    """
    frames = clicks.frames if hasattr(clicks, "frames") else clicks
    if not isinstance(frames, Mapping) or not frames:
        raise ValueError("clicks hold no frames")
    rays: dict[int, list] = {}
    for fid, kps in sorted(frames.items()):
        fid = int(fid)
        T = T_cam_marker_by_frame.get(fid) if isinstance(T_cam_marker_by_frame, Mapping) else None
        if T is None:
            raise ValueError(f"clicks on frame {fid}, which has no camera pose (T_cam_marker); remove them or "
                             "estimate that frame's marker pose")
        T_marker_cam = invert_T(as_transform(T, f"T_cam_marker of frame {fid}"))
        Kf = as_camera_matrix(_per_frame(K, fid, "camera matrix K"), f"K of frame {fid}")
        df = _per_frame(dist, fid, "distortion") if dist is not None else None
        for k, uv in sorted(kps.items()):
            uv = check_click(uv, fid, k, image_size)  # beyond the paper: a finite pair inside the image
            o, d = pixel_rays(uv[None], Kf, df, T_marker_cam)
            rays.setdefault(int(k), []).append((fid, o[0], d[0], uv, Kf, df, T))
    out = ClickTriangulation()
    for k, rs in sorted(rays.items()):
        fids = [r[0] for r in rs]
        if len(rs) < 2:
            msg = f"keypoint {k} is clicked in only {len(rs)} frame ({fids[0]}); it needs at least 2 views"
            if strict:
                raise ValueError(msg)
            out.skipped[k] = msg
            continue
        O = np.stack([r[1] for r in rs])
        D = np.stack([r[2] for r in rs])
        try:
            Q, dists = triangulate_rays(O, D, min_angle_deg=min_angle_deg)
        except ValueError as e:
            if strict:
                raise ValueError(f"keypoint {k} (frames {fids}): {e}") from None
            out.skipped[k] = f"keypoint {k} (frames {fids}): {e}"
            continue
        focal = np.mean([0.5 * (r[4][0, 0] + r[4][1, 1]) for r in rs])
        cov = triangulation_covariance(O, D, Q, sigma_px=sigma_px, focal_px=focal)
        reproj = np.array([np.linalg.norm(project_points(transform_points(r[6], Q), r[4], r[5])[0] - r[3]) for r in rs])
        out.points[k] = TriangulatedKeypoint(index=k, point=Q, covariance=cov, frames=fids, ray_distances=dists,
                                             reprojection_px=reproj, widest_angle_deg=float(ray_angles_deg(D).max()))
    return out
