"""Beyond the paper: PnP on the keypoints that the object itself does not hide.

A network places a keypoint on the far side of the object less well than one it sees. On the twin's tuning videos
the hidden keypoints' layout comes out 1-5 % smaller than the truth, which pushes PnP's depth away, and the
network's confidence hardly tells hidden keypoints from visible ones (docs/results.md). The mesh does tell them
apart: ``pose_pnp_visible`` solves once on every keypoint (``keypoint_pose.pose_pnp``), casts a ray from that pose's
camera centre to each model keypoint (``self_occluded``), and solves again on those that no surface hides, when at
least ``min_visible`` of them remain and they do not lie in one plane (one face of a box seen alone: EPnP's
planar case, where RANSAC may find no consensus or a mirrored pose).
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..core.raycast import RayCaster
from .keypoint_pose import PoseResult, as_keypoint_pixels, as_model_keypoints, pose_pnp, usable_keypoints

__all__ = ["SELF_OCCLUSION_M", "MIN_VISIBLE", "PLANAR_RATIO", "as_ray_caster", "self_occluded", "coplanar",
           "pose_pnp_visible"]

#: A keypoint is hidden when the mesh lies more than this in front of it along the camera's ray, metres (as the
#: labels' visibility, ``labeling.visibility.SELF_OCCLUSION_EPS``: a keypoint on the surface is not hidden by it)
SELF_OCCLUSION_M = 0.003
#: Fewest unhidden keypoints for the second solve (PnP needs 4; RANSAC wants a margin); fewer keep the first pose
MIN_VISIBLE = 6
#: Unhidden keypoints count as coplanar when the smallest singular value of their centred model points is below
#: this fraction of the largest (then the first pose is kept)
PLANAR_RATIO = 0.05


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


def pose_pnp_visible(uv, model_kp, K, caster: RayCaster, dist=None, conf=None, min_visible: int = MIN_VISIBLE,
                     eps: float = SELF_OCCLUSION_M, **pnp_kwargs) -> PoseResult:
    """PnP twice: on every keypoint, then on those the first pose leaves unhidden by the mesh.

    uv (N, 2) px as captured (NaN = missing), model_kp (N, 3) m, K (3, 3), ``caster`` the model's RayCaster
    (``as_ray_caster``), dist, conf (N,) and ``pnp_kwargs`` as ``pose_pnp`` takes them. Returns the second solve's
    PoseResult (method "pnp-<solver>-visible"), or the first's when it failed, when fewer than ``min_visible``
    usable keypoints are unhidden or they are ``coplanar``, or when the second solve fails.
    ``info["n_hidden"]``: the keypoints the first pose hides; ``info["visible_pass"]``: whether the second solve's
    pose was returned.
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
    usable_seen = usable_keypoints(uv, model, conf, pnp_kwargs.get("min_conf", 0.0)) & ~hidden
    if usable_seen.sum() < int(min_visible) or coplanar(model[usable_seen]):
        return first
    seen = uv.copy()
    seen[hidden] = np.nan
    second = pose_pnp(seen, model_kp, K, dist=dist, conf=conf, **pnp_kwargs)
    if not second.ok:
        return first
    second.method = f"{second.method}-visible"
    second.info.update(n_hidden=int(hidden.sum()), visible_pass=True)
    return second
