"""Beyond the paper: how well a keypoint is triangulated (Eq. 3), before and after.

Before: bad clicks refused, so a bad click file fails naming the frame and the keypoint instead of giving a wrong
pose (:func:`check_click`, :func:`check_clicked_keypoints`), and ill-conditioned rays (:func:`check_rays`). After:
the point's first-order covariance from the click noise (:func:`triangulation_covariance`) and each click's
residual. :func:`triangulate_clicks_checked` and :func:`fit_T_marker_obj_checked` are the paper's triangulation
and Horn fit with both, as the label step runs them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..core.geometry import as_points, project_points, transform_points
from ..core.procrustes import horn
from .triangulation import click_rays, frame_camera, triangulate_rays

__all__ = ["MIN_RAY_ANGLE_DEG", "check_click", "check_clicked_keypoints", "ray_angles_deg", "check_rays",
           "triangulation_covariance", "triangulate_rays_checked", "TriangulatedKeypoint", "ClickTriangulation",
           "triangulate_clicks_checked", "fit_T_marker_obj_checked"]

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


def triangulate_rays_checked(origins, directions, min_angle_deg: float = MIN_RAY_ANGLE_DEG):
    """:func:`.triangulation.triangulate_rays` (Eq. 3) of rays that pass :func:`check_rays`: ValueError for fewer
    than 2 rays, mismatched shapes, or a widest angle between any two rays below ``min_angle_deg``."""
    check_rays(origins, directions, min_angle_deg)
    return triangulate_rays(origins, directions)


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


def triangulate_clicks_checked(clicks, T_cam_marker_by_frame: Mapping, K, dist=None, sigma_px: float = 2.0,
                               min_angle_deg: float = MIN_RAY_ANGLE_DEG, image_size: tuple[int, int] | None = None,
                               strict: bool = True) -> ClickTriangulation:
    """The paper's :func:`.triangulation.triangulate_clicks` with checks and quality (a :class:`ClickTriangulation`).

    Arguments as there (:func:`.triangulation.click_rays`); ``sigma_px`` the click noise for the covariance;
    ``image_size`` (width, height): clicks outside raise. ``strict``: raise on a keypoint with fewer than 2
    views or near-parallel rays, else record it in ``skipped``.
    """
    frames = clicks.frames if hasattr(clicks, "frames") else clicks
    if not isinstance(frames, Mapping) or not frames:
        raise ValueError("clicks hold no frames")
    checked = {int(fid): {int(k): check_click(uv, int(fid), k, image_size) for k, uv in sorted(kps.items())}
               for fid, kps in sorted(frames.items())}
    rays_by_kp = click_rays(checked, T_cam_marker_by_frame, K, dist)
    cams = {f: frame_camera(T_cam_marker_by_frame, K, dist, f) for f in checked}
    out = ClickTriangulation()
    for k, rays in sorted(rays_by_kp.items()):
        fids = [fid for fid, _, _ in rays]
        if len(rays) < 2:
            msg = f"keypoint {k} is clicked in only {len(rays)} frame ({fids[0]}); it needs at least 2 views"
            if strict:
                raise ValueError(msg)
            out.skipped[k] = msg
            continue
        O = np.stack([o for _, o, _ in rays])
        D = np.stack([d for _, _, d in rays])
        try:
            Q, dists = triangulate_rays_checked(O, D, min_angle_deg=min_angle_deg)
        except ValueError as e:
            if strict:
                raise ValueError(f"keypoint {k} (frames {fids}): {e}") from None
            out.skipped[k] = f"keypoint {k} (frames {fids}): {e}"
            continue
        views = [(checked[f][k], *cams[f]) for f in fids]  # (click, T_cam_marker, K, dist) of each view
        focal = np.mean([0.5 * (Kf[0, 0] + Kf[1, 1]) for _, _, Kf, _ in views])
        cov = triangulation_covariance(O, D, Q, sigma_px=sigma_px, focal_px=focal)
        reproj = np.array([np.linalg.norm(project_points(transform_points(T, Q), Kf, df)[0] - uv)
                           for uv, T, Kf, df in views])
        out.points[k] = TriangulatedKeypoint(index=k, point=Q, covariance=cov, frames=fids, ray_distances=dists,
                                             reprojection_px=reproj, widest_angle_deg=float(ray_angles_deg(D).max()))
    return out


def fit_T_marker_obj_checked(clicks, cameras: Mapping, model_keypoints, sigma_px: float = 2.0,
                             image_size: tuple[int, int] | None = None, min_angle_deg: float = MIN_RAY_ANGLE_DEG):
    """The paper's :func:`.labels.fit_T_marker_obj` (Eq. 3, then Horn) on checked clicks.

    ``clicks``: ``io.Clicks`` or frame id -> {keypoint index: (u, v)}; ``cameras``: frame id -> io.Camera;
    ``model_keypoints`` (N, 3) m. Returns ``T_marker_obj`` (4, 4) and the ClickTriangulation (keypoints with < 2
    views or parallel rays in ``skipped``). Raises ValueError naming the frame / keypoint for clicks on frames
    without a pose, keypoint indices outside the model, clicks outside the image, or fewer than 3 (or collinear)
    triangulated keypoints.
    """
    frames = clicks.frames if hasattr(clicks, "frames") else clicks
    P_model = np.asarray(model_keypoints, dtype=np.float64)
    check_clicked_keypoints(frames, cameras, P_model.shape[0])
    T_by, Ks = {f: c.T_cam_marker for f, c in cameras.items()}, {f: c.K for f, c in cameras.items()}
    tri = triangulate_clicks_checked(frames, T_by, Ks, {f: c.dist for f, c in cameras.items()}, sigma_px=sigma_px,
                                     min_angle_deg=min_angle_deg, image_size=image_size, strict=False)
    idx, Q, _ = tri.stacked()
    if idx.size < 3:
        why = "; ".join(tri.skipped.values()) or "too few keypoints clicked"
        raise ValueError(f"only {idx.size} keypoints could be triangulated ({idx.tolist()}); Horn's method needs "
                         f"at least 3 non-collinear ones. {why}")
    try:
        T = horn(P_model[idx], Q)
    except ValueError as e:
        raise ValueError(f"triangulated keypoints {idx.tolist()}: {e}") from None
    return T, tri
