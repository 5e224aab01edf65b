"""Beyond the paper: the checks ``pose_horn`` adds around the paper's spectral rejection and Horn fit.

The paper rejects the outliers once and fits Horn's method to the rest. Here (``pose_horn`` with ``reject``):

* ``consistent_set``: a consistent set too small for the keypoints (noisier than the scales assume) is sought
  again with the rejection's scales doubled, then quadrupled;
* ``refit_inliers``: Horn again on every point close to the fit;
* ``verify_2d``: hidden keypoints lifted onto the object's near side can agree with each other by chance, so the
  pose is checked against the 2D keypoints (``keypoint_agreement``); when too few agree, the poses of other
  consistent sets compete; below VERIFY_MIN_FRACTION ``pose_horn`` fails.
"""

from __future__ import annotations

import numpy as np

from ..core.geometry import project_points, transform_points
from .refinement import MAD_TO_STD

__all__ = ["consistent_set", "refit_inliers", "keypoint_agreement", "verify_2d"]

#: consistent_set: the set must hold MIN_CONSISTENT points and MIN_CONSISTENT_FRACTION of those with a depth.
MIN_CONSISTENT, MIN_CONSISTENT_FRACTION = 4, 0.2
#: verify_2d: below VERIFY_FRACTION of the keypoints within verify_px, VERIFY_ALTERNATIVES other consistent sets
#: (and the first less one point each) are tried; below VERIFY_MIN_FRACTION the frame fails.
VERIFY_FRACTION, VERIFY_MIN_FRACTION, VERIFY_ALTERNATIVES = 0.75, 0.4, 6
#: refit_inliers: points within 3 robust std of the inliers' residuals, clipped to this range (m), are refitted.
REFIT_RANGE_M = (0.003, 0.008)


def consistent_set(find, n_depth: int) -> np.ndarray:
    """The inlier mask (N,) bool of ``find(widen)`` (the rejection with its scales times ``widen``) at widen 1,
    else 2, else 4: the first with enough points among the ``n_depth`` keypoints with a depth."""
    need = max(MIN_CONSISTENT, int(np.ceil(MIN_CONSISTENT_FRACTION * n_depth)))
    for widen in (1.0, 2.0, 4.0):
        inl = find(widen)
        if inl.sum() >= need:
            break
    return inl


def refit_inliers(T_cam_obj, inliers, fit, model_pts, obs, valid, point_sigma_m, rounds: int = 2):
    """Horn again on the points (N,) closer to the fit than three robust std of the inliers' residuals (clipped to
    REFIT_RANGE_M, widened by each point's 3 ``point_sigma_m``), ``rounds`` times at most; ``fit(mask)`` gives a
    pose or None. ``model_pts``, ``obs`` (N, 3) m, ``valid`` (N,) bool. Returns (T_cam_obj, inliers)."""
    T, inl = T_cam_obj, inliers
    for _ in range(rounds if T is not None else 0):
        res = np.full(len(obs), np.inf)
        res[valid] = np.linalg.norm(transform_points(T, model_pts[valid]) - obs[valid], axis=1)
        thr = np.clip(3.0 * MAD_TO_STD * np.median(res[inl]), *REFIT_RANGE_M)
        new = valid & (res < np.hypot(thr, 3.0 * point_sigma_m))
        T_new = None if np.array_equal(new, inl) else fit(new)
        if T_new is None:
            break
        T, inl = T_new, new
    return T, inl


def keypoint_agreement(T_cam_obj, model_pts, uv, K, dist, verify_px: float) -> int:
    """How many keypoints ``uv`` (M, 2) px the pose reprojects from ``model_pts`` (M, 3) within ``verify_px``;
    -1 for no pose."""
    if T_cam_obj is None:
        return -1
    uv_ = project_points(transform_points(T_cam_obj, model_pts), K, dist, behind="nan")
    return int(np.count_nonzero(np.linalg.norm(uv_ - uv, axis=1) < verify_px))


def verify_2d(T_cam_obj, inliers, first, fit, ranked, n_depth: int, model_pts, uv, K, dist, verify_px: float):
    """The pose's agreement with the keypoints ``uv`` (M, 2) px (``keypoint_agreement`` of ``model_pts`` (M, 3)).

    Under VERIFY_FRACTION of M the first agreeing most wins among the pose with its ``inliers`` (N,), ``first``
    (the pose and inliers before ``refit_inliers``), and ``fit(mask)`` (a pose or None) of other consistent sets:
    ``ranked(k)``, the rejection walked from the eigenvector's k-th point (k <= VERIFY_ALTERNATIVES, below
    ``n_depth``), and the first set less one point each (one wrong point bends the whole fit). Returns
    (T_cam_obj, inliers, agreement).
    """
    args = (model_pts, uv, K, dist, verify_px)
    agree = keypoint_agreement(T_cam_obj, *args)
    if agree >= VERIFY_FRACTION * len(uv):
        return T_cam_obj, inliers, agree
    sets = [ranked(k) for k in range(min(VERIFY_ALTERNATIVES, n_depth - 1) + 1)]
    inl_first = first[1]
    if inl_first.sum() >= 5:
        sets += [inl_first & (np.arange(len(inl_first)) != i) for i in np.flatnonzero(inl_first)]
    candidates = [(T_cam_obj, inliers), first] + [(fit(c), c) for c in sets]
    return max([(T, inl, keypoint_agreement(T, *args)) for T, inl in candidates], key=lambda c: c[2])
