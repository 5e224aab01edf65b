"""Beyond the paper: Horn's method on the keypoints that the object itself does not hide.

The depth at a hidden keypoint's pixel is the near surface's, not the keypoint's. Back-projected (Eq. 1-2), the
hidden keypoints form one rigid layout shifted towards the camera by the object's thickness, and when they
outnumber the visible ones that agree, the spectral rejection keeps them: on the twin's videos most frames that
HORN+ICP+COLOR misses sit 46-65 mm too near the camera with Horn's inliers nearly all hidden keypoints
(docs/results.md). ``pose_horn_visible`` runs the pipeline's Horn (``horn_checks.pose_horn_checked``) once, finds
the keypoints that pose hides (``visible_pnp.self_occluded``: the rotation is right even when the depth is not), and
runs it again on the others when at least ``min_visible`` remain.
"""

from __future__ import annotations

import numpy as np

from ..core.raycast import RayCaster
from .horn_checks import pose_horn_checked
from .keypoint_pose import PoseResult, as_keypoint_pixels, as_model_keypoints, usable_keypoints
from .visible_pnp import MIN_VISIBLE, SELF_OCCLUSION_M, self_occluded

__all__ = ["pose_horn_visible"]


def pose_horn_visible(uv, depth_m, K, model_kp, caster: RayCaster, dist=None, conf=None,
                      min_visible: int = MIN_VISIBLE, eps: float = SELF_OCCLUSION_M, **horn_kwargs) -> PoseResult:
    """Horn twice: on every keypoint, then on those that the first pose leaves unhidden by the mesh.

    uv (N, 2) px (NaN = missing), depth_m (H, W) metres, K (3, 3), model_kp (N, 3) m, ``caster`` the model's
    RayCaster (``visible_pnp.as_ray_caster``), dist, conf (N,) and ``horn_kwargs`` as ``pose_horn_checked`` takes
    them. Returns the second solve's PoseResult (method "horn+<reject>-visible"), or the first's when it failed,
    when fewer than ``min_visible`` usable keypoints are unhidden, or when the second solve fails.
    ``info["n_hidden"]``: the keypoints the first pose hides; ``info["visible_pass"]``: whether the second solve's
    pose was returned.
    """
    if int(min_visible) < 3:
        raise ValueError(f"min_visible must be >= 3 (Horn needs three points); got {min_visible}")
    uv = as_keypoint_pixels(uv)
    first = pose_horn_checked(uv, depth_m, K, model_kp, dist=dist, conf=conf, **horn_kwargs)
    if not first.ok:
        return first
    hidden = self_occluded(first.T_cam_obj, model_kp, caster, eps)
    first.info.update(n_hidden=int(hidden.sum()), visible_pass=False)
    seen = usable_keypoints(uv, as_model_keypoints(model_kp), conf, horn_kwargs.get("min_conf", 0.0)) & ~hidden
    if seen.sum() < int(min_visible):
        return first
    unhidden = uv.copy()
    unhidden[hidden] = np.nan
    second = pose_horn_checked(unhidden, depth_m, K, model_kp, dist=dist, conf=conf, **horn_kwargs)
    if not second.ok:
        return first
    second.method = f"{second.method}-visible"
    second.info.update(n_hidden=int(hidden.sum()), visible_pass=True)
    return second
