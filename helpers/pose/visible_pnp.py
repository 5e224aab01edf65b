"""Beyond the paper: PnP on the keypoints that the object itself does not hide.

A network places a keypoint on the far side of the object less well than one it sees. On the twin's tuning videos
the hidden keypoints' layout comes out 1-5 % smaller than the truth, which pushes PnP's depth away, and the
network's confidence hardly tells hidden keypoints from visible ones (docs/results.md). The mesh does tell them
apart: ``pose_pnp_visible`` solves once on every keypoint (``keypoint_pose.pose_pnp``), casts a ray from that pose's
camera centre to each model keypoint (``self_occluded``), and refines that pose on those that no surface hides
(``refine_pose_huber``: a robust least-squares fit of their reprojection error, starting from the first pose), when
at least ``min_visible`` of them remain and they do not lie in one plane (one face of a box seen alone). On the
twin's tuning videos refining from the first pose beat a second RANSAC solve on the unhidden keypoints, 60.8
against 57.1 % ADD-0.1d (docs/results.md).
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.optimize import least_squares

from ..core.geometry import (
    T_from_rvec_tvec,
    as_camera_matrix,
    as_dist,
    project_points,
    rvec_tvec_from_T,
    transform_points,
)
from ..core.raycast import RayCaster
from .keypoint_pose import PoseResult, as_keypoint_pixels, as_model_keypoints, pose_pnp, usable_keypoints

__all__ = ["SELF_OCCLUSION_M", "MIN_VISIBLE", "PLANAR_RATIO", "HUBER_PX", "as_ray_caster", "self_occluded",
           "coplanar", "refine_pose_huber", "pose_pnp_visible"]

#: A keypoint is hidden when the mesh lies more than this in front of it along the camera's ray, metres (as the
#: labels' visibility, ``labeling.visibility.SELF_OCCLUSION_EPS``: a keypoint on the surface is not hidden by it)
SELF_OCCLUSION_M = 0.003
#: Fewest unhidden keypoints for the refinement (6 pose parameters; a margin for noise); fewer keep the first pose
MIN_VISIBLE = 6
#: Unhidden keypoints count as coplanar when the smallest singular value of their centred model points is below
#: this fraction of the largest (then the first pose is kept)
PLANAR_RATIO = 0.05
#: The refinement's Huber scale, px: a reprojection error beyond it weighs linearly, not squared (an outlier pulls
#: less); about the RANSAC threshold's half (``pose_pnp``'s 6 px)
HUBER_PX = 3.0
#: The residual of a keypoint that a trial pose puts behind the camera, px (it has no pixel)
BEHIND_PX = 1e4


def as_ray_caster(mesh) -> RayCaster:
    """A ``core.raycast.RayCaster`` of the model: ``mesh`` itself when it is one, else one built from a
    trimesh.Trimesh (metres, object frame). Build it once per object: a scene's frames share it."""
    if isinstance(mesh, RayCaster):
        return mesh
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"mesh must be a trimesh.Trimesh or a RayCaster; got {type(mesh).__name__}")
    return RayCaster(mesh)


def self_occluded(T_cam_obj, model_kp, caster: RayCaster, eps: float = SELF_OCCLUSION_M) -> np.ndarray:
    """Which model keypoints (N, 3) m (object frame) the mesh hides from a camera at pose ``T_cam_obj`` (4, 4):
    (N,) bool, True where the ray from the camera centre meets a surface more than ``eps`` m before the keypoint."""
    T = np.asarray(T_cam_obj, dtype=np.float64)
    P = as_model_keypoints(model_kp)
    centre = -T[:3, :3].T @ T[:3, 3]  # the camera centre in the object frame
    ray = P - centre
    dist = np.linalg.norm(ray, axis=1)
    hit = caster.first_hit(np.repeat(centre[None], len(P), axis=0), ray / dist[:, None])
    return hit < dist - eps


def coplanar(P) -> bool:
    """True when model points (M, 3) lie (nearly) in one plane: ``PLANAR_RATIO`` of their spread, or fewer than 4."""
    P = np.asarray(P, dtype=np.float64)
    if len(P) < 4:
        return True
    s = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
    return bool(s[0] < 1e-9 or s[2] / s[0] < PLANAR_RATIO)


def refine_pose_huber(T_cam_obj, uv, model_kp, K, dist=None, huber_px: float = HUBER_PX) -> np.ndarray:
    """The pose (4, 4) near ``T_cam_obj`` that minimises the Huber-robust reprojection error of model keypoints
    (M, 3) m onto pixels ``uv`` (M, 2) as captured, all finite; ``K`` (3, 3), ``dist`` OpenCV's or None.

    ``scipy.optimize.least_squares`` (trust-region reflective, ``loss="huber"``) over the 6 pose parameters
    (rvec, tvec), from ``T_cam_obj``; a residual beyond ``huber_px`` counts linearly, a keypoint behind the camera
    as ``BEHIND_PX``.
    """
    if not float(huber_px) > 0:
        raise ValueError(f"huber_px must be > 0; got {huber_px}")
    K, dist = as_camera_matrix(K), as_dist(dist)
    uv, P = np.asarray(uv, dtype=np.float64), as_model_keypoints(model_kp)
    rvec, tvec = rvec_tvec_from_T(T_cam_obj)

    def residuals(x):
        T = T_from_rvec_tvec(x[:3], x[3:])
        r = (project_points(transform_points(T, P), K, dist, behind="nan") - uv).ravel()
        return np.where(np.isfinite(r), r, BEHIND_PX)  # a trial pose with a keypoint behind the camera: far off

    sol = least_squares(residuals, np.concatenate([rvec, tvec]), loss="huber", f_scale=float(huber_px))
    return T_from_rvec_tvec(sol.x[:3], sol.x[3:])


def pose_pnp_visible(uv, model_kp, K, caster: RayCaster, dist=None, conf=None, min_visible: int = MIN_VISIBLE,
                     eps: float = SELF_OCCLUSION_M, huber_px: float = HUBER_PX, **pnp_kwargs) -> PoseResult:
    """PnP on every keypoint, then that pose refined on the keypoints it leaves unhidden by the mesh.

    uv (N, 2) px as captured (NaN = missing), model_kp (N, 3) m, K (3, 3), ``caster`` the model's RayCaster
    (``as_ray_caster``), dist, conf (N,) and ``pnp_kwargs`` as ``pose_pnp`` takes them. Returns the refined
    PoseResult (method "pnp-<solver>-visible"; ``inliers``: the unhidden keypoints within ``pose_pnp``'s
    ``reprojection_error_px`` of the refined pose), or the first solve's when it failed, when fewer than
    ``min_visible`` usable keypoints are unhidden or they are ``coplanar``, or when the refined pose puts one of them
    behind the camera. ``info["n_hidden"]``: the keypoints the first pose hides; ``info["visible_pass"]``: whether
    the refined pose was returned.
    """
    if int(min_visible) < 4:
        raise ValueError(f"min_visible must be >= 4 (PnP needs four keypoints); got {min_visible}")
    uv = as_keypoint_pixels(uv)
    first = pose_pnp(uv, model_kp, K, dist=dist, conf=conf, **pnp_kwargs)
    if not first.ok:
        return first
    hidden = self_occluded(first.T_cam_obj, model_kp, caster, eps)
    first.info.update(n_hidden=int(hidden.sum()), visible_pass=False)
    model = as_model_keypoints(model_kp)
    seen = usable_keypoints(uv, model, conf, pnp_kwargs.get("min_conf", 0.0)) & ~hidden
    if seen.sum() < int(min_visible) or coplanar(model[seen]):
        return first
    T = refine_pose_huber(first.T_cam_obj, uv[seen], model[seen], K, dist, huber_px)
    P = transform_points(T, model[seen])
    if np.any(P[:, 2] <= 0):
        return first
    err = np.linalg.norm(project_points(P, K, dist) - uv[seen], axis=1)
    inliers = np.zeros(len(uv), dtype=bool)
    inliers[np.flatnonzero(seen)[err <= float(pnp_kwargs.get("reprojection_error_px", 6.0))]] = True
    rms = float(np.sqrt(np.mean(err[inliers[seen]] ** 2))) if inliers.any() else float("nan")
    info = {"rms_px": rms, "n_usable": first.info.get("n_usable"), "n_inliers": int(inliers.sum()),
            "n_hidden": int(hidden.sum()), "visible_pass": True}
    return PoseResult(T, inliers, True, "", f"{first.method}-visible", info)
