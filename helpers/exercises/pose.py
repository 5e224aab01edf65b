"""Graders for notebook 06 (pose from keypoints): Eq. 1-2 and the rigid-consistency affinity matrix."""

from __future__ import annotations

import numpy as np

from ..core import geometry
from ..pose import keypoint_pose as pose
from ._common import run_check

__all__ = ["check_backproject", "check_consistency_affinity"]


def check_backproject(fn) -> bool:
    """``fn(uv, z, K)`` must return the camera-frame points (N, 3) of pixels ``uv`` (N, 2) at depths ``z`` (N,)
    (metres along the optical axis) for an ideal pinhole camera ``K``: Eq. 1-2."""
    rng = np.random.default_rng(60)
    cases = []
    for fx, fy, cx, cy in ((600.0, 600.0, 320.0, 240.0), (572.4, 573.6, 325.3, 242.0), (900.0, 880.0, 610.0, 355.0)):
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        uv = rng.uniform([0, 0], [2 * cx, 2 * cy], (6, 2))
        cases.append((uv, rng.uniform(0.3, 2.0, 6), K))
    return run_check("backproject", fn, lambda uv, z, K: geometry.backproject(uv, z, K), cases)


def check_consistency_affinity(fn) -> bool:
    """``fn(obs, model, sigma)`` must return the (M, M) affinity
    ``A_ij = exp(-(|d_obs_ij - d_model_ij| / sigma)^2)`` with a zero diagonal."""
    rng = np.random.default_rng(61)
    cases = []
    for m in (4, 7, 12):
        model = rng.uniform(-0.1, 0.1, (m, 3))
        T = geometry.make_T(geometry.R_from_rpy(*rng.uniform(-3, 3, 3)), [0.0, 0.0, 0.7])
        obs = geometry.transform_points(T, model) + rng.normal(scale=0.003, size=(m, 3))
        obs[0] += 0.05  # one outlier
        cases.append((obs, model, 0.01))
    return run_check("consistency_affinity", fn, lambda o, m, s: pose.consistency_affinity(o, m, s), cases)
