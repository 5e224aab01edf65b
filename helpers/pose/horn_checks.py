"""Beyond the paper: the Horn estimator the pipeline runs, ``pose_horn_checked``, and the checks it adds.

The paper (``keypoint_pose.pose_horn``) reads the depth at each keypoint's pixel, rejects the outliers once and
fits Horn's method to the rest. ``pose_horn_checked`` calls the same pieces and adds:

* a sub-pixel depth read (``refinement.keypoint_depths``) and a per-point scale: a pixel error moves a lifted
  point along the ray by the depth slope, so each point gets its own sigma and Horn weight;
* ``consistent_set``: a consistent set too small for the keypoints (noisier than the scales assume) is sought
  again with the rejection's scales doubled, then quadrupled;
* ``refit_inliers``: Horn again on every point close to the fit;
* ``verify_2d``: hidden keypoints lifted onto the object's near side can agree with each other by chance, so the
  pose is checked against the 2D keypoints (``keypoint_agreement``); when too few agree, the poses of other
  consistent sets (``restarted_sets``) compete; below VERIFY_MIN_FRACTION the frame fails;
* ``refinement.refine_horn_rgbd``: Gauss-Newton on every usable keypoint's pixel and the inliers' depths.
"""

from __future__ import annotations

import numpy as np

from ..core.geometry import as_camera_matrix, as_dist, project_points, transform_points
from ..core.procrustes import horn
from .keypoint_pose import (
    PoseResult,
    as_keypoint_pixels,
    as_model_keypoints,
    collinear,
    consistency_affinity,
    eigen_order,
    failed_pose,
    fit_horn,
    greedy_inliers,
    lift_keypoints,
    spectral_inliers,
    usable_keypoints,
)
from .refinement import MAD_TO_STD, keypoint_depths, refine_horn_rgbd

__all__ = ["consistent_set", "refit_inliers", "keypoint_agreement", "restarted_sets", "verify_2d",
           "pose_horn_checked"]

#: consistent_set: the set must hold MIN_CONSISTENT points and MIN_CONSISTENT_FRACTION of those with a depth.
MIN_CONSISTENT, MIN_CONSISTENT_FRACTION = 4, 0.2
#: verify_2d: below VERIFY_FRACTION of the keypoints within verify_px, VERIFY_ALTERNATIVES other consistent sets
#: (and the first less one point each) are tried; below VERIFY_MIN_FRACTION the frame fails.
VERIFY_FRACTION, VERIFY_MIN_FRACTION, VERIFY_ALTERNATIVES = 0.75, 0.4, 6
#: refit_inliers: points within 3 robust std of the inliers' residuals, clipped to this range (m), are refitted.
REFIT_RANGE_M = (0.003, 0.008)


def consistent_set(obs, model, valid, sigma_m: float, point_sigma_m, method: str, seed: int) -> np.ndarray:
    """The inlier mask (N,) bool of ``spectral_inliers`` with its scales ``sigma_m`` and ``point_sigma_m`` (N,)
    times 1, else 2, else 4: the first with enough points among the ``valid`` (N,) keypoints, those with a depth."""
    need = max(MIN_CONSISTENT, int(np.ceil(MIN_CONSISTENT_FRACTION * int(valid.sum()))))
    for widen in (1.0, 2.0, 4.0):
        inl = spectral_inliers(obs, model, valid, widen * sigma_m, widen * point_sigma_m, method, seed)
        if inl.sum() >= need:
            break
    return inl


def _refit(model_pts, obs, weight):
    """Horn on a refit's points, or None; they lie within mm of a rigid fit, so only the model's spread is checked."""
    if len(model_pts) < 3 or collinear(model_pts):
        return None
    try:
        return horn(model_pts, obs, weight)
    except ValueError:
        return None


def refit_inliers(T_cam_obj, inliers, *, model_pts, obs, valid, weight, point_sigma_m, rounds: int = 2):
    """Horn again on the points (N,) closer to the fit than three robust std of the inliers' residuals (clipped to
    REFIT_RANGE_M, widened by each point's 3 ``point_sigma_m``), ``rounds`` times at most, while the set changes
    and its fit succeeds. ``model_pts``, ``obs`` (N, 3) m, ``valid`` (N,) bool, ``weight`` (N,) Horn's weights.
    Returns (T_cam_obj, inliers)."""
    T, inl = T_cam_obj, inliers
    for _ in range(rounds if T is not None else 0):
        res = np.full(len(obs), np.inf)
        res[valid] = np.linalg.norm(transform_points(T, model_pts[valid]) - obs[valid], axis=1)
        thr = np.clip(3.0 * MAD_TO_STD * np.median(res[inl]), *REFIT_RANGE_M)
        new = valid & (res < np.hypot(thr, 3.0 * point_sigma_m))
        T_new = None if np.array_equal(new, inl) else _refit(model_pts[new], obs[new], weight[new])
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


def restarted_sets(obs, model, valid, sigma_m: float, point_sigma_m, n_starts: int) -> list[np.ndarray]:
    """Other consistent sets: the eigenvector order of ``spectral_inliers`` (``method="eigen"``) with its k-th
    point moved to the front, for k = 0 (the plain pass) to ``n_starts``, then ``greedy_inliers``. obs, model
    (N, 3) m (NaN = unknown), ``valid`` (N,) bool, scales as ``consistency_affinity``. Returns masks (N,)."""
    ok = valid & np.isfinite(obs).all(axis=1) & np.isfinite(model).all(axis=1)
    idx = np.flatnonzero(ok)
    if idx.size < 3:  # as spectral_inliers: too few points to reject any
        return [ok]
    A = consistency_affinity(obs[idx], model[idx], sigma_m, np.asarray(point_sigma_m, dtype=np.float64)[idx])
    order = eigen_order(A)
    sets = []
    for k in range(min(n_starts, idx.size - 1) + 1):
        mask = np.zeros(len(obs), dtype=bool)
        mask[idx[greedy_inliers(A, np.r_[order[k], np.delete(order, k)])]] = True
        sets.append(mask)
    return sets


def verify_2d(T_cam_obj, inliers, *, first, model_pts, obs, valid, weight, sigma_m: float, point_sigma_m, uv, use,
              K, dist, verify_px: float):
    """The pose's agreement with the usable (``use`` (N,)) keypoints ``uv`` (N, 2) px (``keypoint_agreement``).

    Under VERIFY_FRACTION of them the first agreeing most wins among the pose with its ``inliers`` (N,), ``first``
    (the pose and inliers before ``refit_inliers``), and the Horn fits (``fit_horn``) of other consistent sets:
    ``restarted_sets`` up to VERIFY_ALTERNATIVES and the first set less one point each (one wrong point bends the
    whole fit). ``model_pts``, ``obs`` (N, 3) m, ``valid``, ``weight``, ``sigma_m``, ``point_sigma_m``: as
    ``pose_horn_checked`` has them. Returns (T_cam_obj, inliers, agreement).
    """
    args = (model_pts[use], uv[use], K, dist, verify_px)
    agree = keypoint_agreement(T_cam_obj, *args)
    if agree >= VERIFY_FRACTION * len(args[1]):
        return T_cam_obj, inliers, agree
    sets = restarted_sets(obs, model_pts, valid, sigma_m, point_sigma_m, VERIFY_ALTERNATIVES)
    inl_first = first[1]
    if inl_first.sum() >= 5:
        sets += [inl_first & (np.arange(len(inl_first)) != i) for i in np.flatnonzero(inl_first)]
    candidates = [(T_cam_obj, inliers), first] + [(fit_horn(model_pts[c], obs[c], weight[c])[0], c) for c in sets]
    return max([(T, inl, keypoint_agreement(T, *args)) for T, inl in candidates], key=lambda c: c[2])


def pose_horn_checked(uv, depth_m, K, model_kp, dist=None, conf=None, reject: str | None = "eigen",
                      sigma_m: float = 0.005, keypoint_noise_px: float = 1.0, depth_noise_m: float = 0.001,
                      verify_px: float | None = 10.0, refine: bool = True, min_conf: float = 0.0,
                      seed: int = 0) -> PoseResult:
    """The pose by back-projection, outlier rejection and Horn's method, with the checks of this module: what the
    pipeline runs (``estimate.estimate_pose``).

    The keypoints are lifted with the sub-pixel depth of ``refinement.keypoint_depths`` (``lift_keypoints``,
    Eq. 1-2). With ``reject`` ("eigen" or "sklearn"): a pixel error of ``keypoint_noise_px`` moves a lifted point
    by ``keypoint_noise_px * hypot(z / fx, depth slope per px)``, its own sigma, which widens its affinity scale
    and lowers its Horn weight to ``conf / (depth_noise_m^2 + sigma^2)``; ``consistent_set`` runs the rejection
    (``spectral_inliers``), ``fit_horn`` fits, ``refit_inliers`` refits, and with ``verify_px`` ``verify_2d``
    checks the pose against the 2D keypoints; with ``refine``, ``refinement.refine_horn_rgbd`` fits every usable
    pixel and the inliers' depths. ``reject=None``: Horn on every keypoint with a depth, weighted by ``conf``.

    uv : (N, 2) px (NaN = missing); depth_m : (H, W) metres registered to the image (0 = none); model_kp (N, 3) m;
    conf : (N,) or None (below ``min_conf`` unused); seed : for ``reject="sklearn"``. Returns a PoseResult;
    ``info["rms_m"]`` is the RMS 3D residual of the inliers.
    """
    name = "horn" + (f"+{reject}" if reject else "")
    K, dist, uv, model = as_camera_matrix(K), as_dist(dist), as_keypoint_pixels(uv), as_model_keypoints(model_kp)
    n = uv.shape[0]
    if model.shape[0] != n:
        return failed_pose(n, f"mismatched model: {n} keypoints in the image but {model.shape[0]} on the model", name)
    if reject not in (None, "eigen", "sklearn"):
        raise ValueError(f"reject must be 'eigen', 'sklearn' or None; got {reject!r}")
    use = usable_keypoints(uv, model, conf, min_conf)
    n_use = int(use.sum())
    if n_use < 3:
        return failed_pose(n, f"fewer than 3 usable keypoints ({n_use})", name, n_usable=n_use)
    uv_use = np.where(use[:, None], uv, np.nan)
    z, slope = keypoint_depths(uv_use, depth_m)
    obs, valid = lift_keypoints(uv_use, z, K, dist)
    counts = {"n_usable": n_use, "n_depth": int(valid.sum())}
    if not valid.any():
        return failed_pose(n, "all depths invalid at the keypoints", name, **counts)
    if valid.sum() < 3:
        return failed_pose(n, f"fewer than 3 keypoints with a valid depth ({int(valid.sum())})", name, **counts)
    weight = np.ones(n) if conf is None else np.clip(np.nan_to_num(np.asarray(conf, float).reshape(-1)), 1e-6, None)
    # sideways z px / f, along the ray the depth slope of the surface (a grazing surface turns a pixel into cm)
    point_sigma = keypoint_noise_px * np.hypot(np.where(valid, obs[:, 2], 0.0) / K[0, 0], slope)
    if reject is None:
        inl = valid
        T, why = fit_horn(model[inl], obs[inl], weight[inl])
    else:
        weight = weight / (depth_noise_m**2 + point_sigma**2)
        inl = consistent_set(obs, model, valid, sigma_m, point_sigma, reject, seed)
        T, why = fit_horn(model[inl], obs[inl], weight[inl])
        first = (T, inl)
        T, inl = refit_inliers(T, inl, model_pts=model, obs=obs, valid=valid, weight=weight, point_sigma_m=point_sigma)
        if verify_px is not None:
            T, inl, agree = verify_2d(T, inl, first=first, model_pts=model, obs=obs, valid=valid, weight=weight,
                                      sigma_m=sigma_m, point_sigma_m=point_sigma, uv=uv, use=use, K=K, dist=dist,
                                      verify_px=verify_px)
            if T is not None and agree < VERIFY_MIN_FRACTION * n_use:
                reason = f"pose disagrees with the 2D keypoints ({agree} of {n_use} within {verify_px} px)"
                return failed_pose(n, reason, name, **counts)
            counts["n_agree_2d"] = agree
    if T is None:
        return failed_pose(n, why, name, **{k: counts[k] for k in ("n_usable", "n_depth")})
    if T[2, 3] <= 0:
        return failed_pose(n, "Horn solution puts the object behind the camera", name)
    T_r = None
    if refine and reject is not None and inl.sum() >= 3:
        # every usable keypoint's pixel, the inliers' depths (the others' depth is that of whatever hides them)
        T_r = refine_horn_rgbd(T, model[use], uv[use], K, dist, np.where(inl[use], obs[use, 2], np.nan),
                               np.hypot(depth_noise_m, keypoint_noise_px * slope[use]), keypoint_noise_px)
        T = T if T_r is None else T_r
    rms = float(np.sqrt(np.mean(np.sum((transform_points(T, model[inl]) - obs[inl]) ** 2, axis=1))))
    info = {"rms_m": rms, **counts, "n_inliers": int(inl.sum()), "refined": T_r is not None}
    return PoseResult(T, inl.copy(), True, "", name, info)
