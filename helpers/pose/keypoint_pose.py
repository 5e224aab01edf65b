"""The object pose from 2D keypoints (paper Section III-E): PnP-RANSAC (``pose_pnp``: EPnP in
``cv2.solvePnPRansac``, then LM), or ``pose_horn``: keypoints lifted to 3D from the depth image (Eq. 1-2,
``backproject_keypoints``), those that break the rigid-body distances rejected (``consistency_affinity``,
``spectral_inliers``) and Horn's closed form (``helpers.core.procrustes.horn``) on the rest. What ``pose_horn``
adds beyond the paper lives in ``horn_checks`` (retries, refit, 2D check) and ``refinement``.

No solver raises on bad data: a ``PoseResult`` with ``ok`` False says why; only programming errors raise
``ValueError``. ``cli.estimate_pose`` runs either on one frame, then ICP and the color turn.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..core.geometry import (
    T_from_rvec_tvec,
    as_camera_matrix,
    as_dist,
    backproject,
    project_points,
    transform_points,
    undistort_pixels,
)
from ..core.procrustes import horn
from .horn_checks import VERIFY_MIN_FRACTION, consistent_set, refit_inliers, verify_2d
from .refinement import keypoint_depths, refine_horn_rgbd

__all__ = ["PoseResult", "PNP_METHODS", "DEGENERATE_RATIO", "pose_pnp", "backproject_keypoints",
           "consistency_affinity", "spectral_inliers", "pose_horn"]

#: PnP solvers by name; OpenCV's flags, never their numbers.
PNP_METHODS: dict[str, int] = {"epnp": cv2.SOLVEPNP_EPNP, "sqpnp": cv2.SOLVEPNP_SQPNP, "ippe": cv2.SOLVEPNP_IPPE,
                               "iterative": cv2.SOLVEPNP_ITERATIVE}

#: Smallest ratio of the second to the first singular value of centred points before they count as collinear
#: (a rotation about that line would be undetermined).
DEGENERATE_RATIO = 1e-3
#: spectral_inliers: a pair agrees when |d_obs - d_model| is within GATE_SIGMAS of its sigma; a point is kept when
#: it agrees with AGREE_FRACTION of the points kept before it.
GATE_SIGMAS, AGREE_FRACTION = 2.0, 0.8


@dataclass
class PoseResult:
    """What a solver found: ``T_cam_obj`` (4, 4) metres or None, ``inliers`` (N,) bool, ``ok``, ``reason``,
    ``info`` (``rms_px`` or ``rms_m``, ``n_usable``, ``n_inliers``). Unpacks as ``T_cam_obj, inliers``."""

    T_cam_obj: np.ndarray | None
    inliers: np.ndarray
    ok: bool
    reason: str = ""
    method: str = ""
    info: dict = field(default_factory=dict)

    def __iter__(self):
        return iter((self.T_cam_obj, self.inliers))

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))


def failed_pose(n: int, reason: str, method: str, **info) -> PoseResult:
    """A PoseResult without a pose for ``n`` keypoints: ``ok`` False, no inliers, ``reason`` says why."""
    return PoseResult(None, np.zeros(n, dtype=bool), False, reason, method, dict(info))


def as_keypoint_pixels(uv) -> np.ndarray:
    """Pixels (N, 2) float64 that may hold NaN (missing keypoints); OpenCV's (N, 1, 2) is flattened."""
    a = np.asarray(uv, dtype=np.float64)
    if a.ndim == 3 and a.shape[1:] == (1, 2):
        a = a.reshape(-1, 2)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ValueError(f"uv must have shape (N, 2) (or (N, 3) as u, v, visible); got {a.shape}")
    return a[:, :2]


def as_model_keypoints(model_kp) -> np.ndarray:
    """Model keypoints (N, 3) float64, metres in the object frame, from an array or an ``io.Keypoints``."""
    a = np.asarray(getattr(model_kp, "points", model_kp), dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"model_kp must have shape (N, 3) (metres, object frame); got {a.shape}")
    return a


def _usable(uv: np.ndarray, model: np.ndarray, conf, min_conf: float) -> np.ndarray:
    ok = np.isfinite(uv).all(axis=1) & np.isfinite(model).all(axis=1)
    if conf is not None:
        c = np.asarray(conf, dtype=np.float64).reshape(-1)
        if c.shape[0] != uv.shape[0]:
            raise ValueError(f"conf must have one value per keypoint ({uv.shape[0]}); got {c.shape[0]}")
        ok &= np.isfinite(c) & (c >= min_conf)
    return ok


def _degenerate(P: np.ndarray) -> bool:
    """True when points (M, 3) are (nearly) collinear or coincident."""
    if P.shape[0] < 3:
        return True
    s = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
    return bool(s[0] < 1e-9 or s[1] / s[0] < DEGENERATE_RATIO)


def pose_pnp(uv, model_kp, K, dist=None, conf=None, method: str = "epnp", refine: bool = True,
             reprojection_error_px: float = 6.0, iterations: int = 200, confidence: float = 0.999,
             min_conf: float = 0.0, seed: int = 0) -> PoseResult:
    """The pose by PnP inside RANSAC (the paper's "PnP approach based on 2D keypoints").

    uv : (N, 2) px as captured (distorted), NaN = missing; model_kp : (N, 3) m, object frame (or ``io.Keypoints``);
    conf (N,) or None (below ``min_conf`` unused); method : "epnp" (the paper's), "sqpnp", "ippe" (planar) or
    "iterative"; ``refine``: ``cv2.solvePnPRefineLM`` on the inliers; ``seed`` makes RANSAC reproducible.
    Returns a PoseResult; ``info["rms_px"]`` is the reprojection RMS on the inliers.
    """
    name = f"pnp-{method}"
    if method not in PNP_METHODS:
        raise ValueError(f"method must be one of {sorted(PNP_METHODS)}; got {method!r}")
    K, dist, uv, model = as_camera_matrix(K), as_dist(dist), as_keypoint_pixels(uv), as_model_keypoints(model_kp)
    n = uv.shape[0]
    if model.shape[0] != n:
        return failed_pose(n, f"mismatched model: {n} keypoints in the image but {model.shape[0]} on the model", name)
    idx = np.flatnonzero(_usable(uv, model, conf, min_conf))
    if idx.size < 4:
        why = "NaN keypoints" if np.any(~np.isfinite(uv)) else "low confidence"
        return failed_pose(n, f"fewer than 4 usable keypoints ({idx.size}; {why})", name, n_usable=int(idx.size))
    obj, img = np.ascontiguousarray(model[idx]), np.ascontiguousarray(uv[idx])
    if _degenerate(obj):
        return failed_pose(n, "degenerate model keypoints: collinear", name, n_usable=int(idx.size))
    dist_cv = np.zeros(5) if dist is None else dist
    cv2.setRNGSeed(int(seed))
    try:
        ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, K, dist_cv, iterationsCount=int(iterations),
                                                 reprojectionError=float(reprojection_error_px),
                                                 confidence=float(confidence), flags=PNP_METHODS[method])
    except cv2.error as e:
        return failed_pose(n, f"solvePnPRansac failed: {str(e).strip().splitlines()[-1]}", name, n_usable=int(idx.size))
    if not ok or inl is None or len(inl) < 4:
        return failed_pose(n, "RANSAC found no consensus of >= 4 keypoints", name, n_usable=int(idx.size))
    inl = np.asarray(inl).reshape(-1)
    if _degenerate(obj[inl]):
        return failed_pose(n, "collinear inliers", name, n_usable=int(idx.size))
    if refine:
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], K, dist_cv, rvec, tvec)
    try:
        T = T_from_rvec_tvec(rvec.reshape(3), tvec.reshape(3))
    except ValueError as e:
        return failed_pose(n, f"PnP returned an invalid pose: {e}", name)
    P = transform_points(T, obj[inl])
    if np.any(P[:, 2] <= 0):
        return failed_pose(n, "PnP solution puts inlier keypoints behind the camera", name, n_usable=int(idx.size))
    rms = float(np.sqrt(np.mean(np.sum((project_points(P, K, dist) - img[inl]) ** 2, axis=1))))
    inliers = np.zeros(n, dtype=bool)
    inliers[idx[inl]] = True
    info = {"rms_px": rms, "n_usable": int(idx.size), "n_inliers": int(inl.size)}
    return PoseResult(T, inliers, True, "", name, info)


def backproject_keypoints(uv, depth_m, K, dist=None, return_slope: bool = False):
    """3D keypoints in the camera frame from pixels and a depth image (Eq. 1-2).

    The depth at each keypoint comes from its pixel window (``refinement.keypoint_depths``: a plane fitted
    through the window, sub-pixel); then ``X = Z (u - cx) / fx``, ``Y = Z (v - cy) / fy`` (``geometry.backproject``)
    on the undistorted pixel. uv : (N, 2) px (NaN = missing); depth_m : (H, W) metres registered to the image,
    0 or NaN = none. Returns points (N, 3) metres (NaN where invalid, never zero-filled), valid (N,) bool; with
    ``return_slope`` also the depth slope (N,) m/px, which turns a pixel error into depth.
    """
    uv, K, dist = as_keypoint_pixels(uv), as_camera_matrix(K), as_dist(dist)
    D = np.asarray(depth_m)
    if D.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image in metres; got shape {D.shape}")
    z, slope = keypoint_depths(uv, D)
    n = uv.shape[0]
    valid = np.isfinite(z) & (z > 0)
    pts = np.full((n, 3), np.nan)
    if valid.any():
        pix = uv[valid]
        if dist is not None:  # where an ideal camera would see the ray through the distorted pixel
            pix = project_points(np.column_stack([undistort_pixels(pix, K, dist), np.ones(len(pix))]), K)
        pts[valid] = backproject(pix, z[valid], K)
    return (pts, valid, slope) if return_slope else (pts, valid)


def _pairwise(P: np.ndarray) -> np.ndarray:
    return np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)


def consistency_affinity(obs, model, sigma_m: float = 0.01, point_sigma_m=None) -> np.ndarray:
    """Pairwise rigid-consistency affinity (M, M): ``A_ij = exp(-(|d_obs_ij - d_model_ij| / sigma_ij)^2)``.

    ``d_obs_ij``: distance between observed points i and j (M, 3), ``d_model_ij``: between their model keypoints,
    metres. A rigid motion keeps every distance, so correct matches agree (A near 1) while a wrong point disagrees
    with almost all others. ``sigma_ij = sqrt(sigma_m^2 + s_i^2 + s_j^2)`` with ``point_sigma_m`` s (M,) or 0.
    The diagonal is 0.
    """
    P, Q = np.asarray(obs, dtype=np.float64), np.asarray(model, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"obs and model must be matching (M, 3) arrays; got {P.shape} and {Q.shape}")
    if not sigma_m > 0:
        raise ValueError(f"sigma must be > 0 metres; got {sigma_m}")
    s = np.zeros(P.shape[0]) if point_sigma_m is None else np.asarray(point_sigma_m, dtype=np.float64).reshape(-1)
    if s.shape[0] != P.shape[0]:
        raise ValueError(f"point_sigma must have one value per point ({P.shape[0]}); got {s.shape[0]}")
    sigma = np.sqrt(sigma_m**2 + s[:, None] ** 2 + s[None, :] ** 2)
    A = np.exp(-(((_pairwise(P) - _pairwise(Q)) / sigma) ** 2))
    np.fill_diagonal(A, 0.0)
    return A


def spectral_inliers(obs, model, valid=None, sigma_m: float = 0.005, point_sigma_m=None, method: str = "eigen",
                     seed: int = 0, start_rank: int = 0) -> np.ndarray:
    """Inlier mask (N,) of 3D keypoint matches that agree with one rigid motion.

    The affinity of ``consistency_affinity`` is ordered by its principal eigenvector (``method="eigen"``, Leordeanu
    & Hebert 2005: its large entries mark the dominant consistent set), or split by scikit-learn's
    ``SpectralClustering`` into two groups, keeping the one of larger total affinity (``"sklearn"``). A greedy pass
    walks the points in that order (``start_rank`` k > 0: from the eigenvector's k-th point on, for
    ``horn_checks.verify_2d``) and keeps a point whose distances to AGREE_FRACTION of those kept match the model's
    within GATE_SIGMAS sigma. obs, model : (N, 3), NaN where unknown; valid : (N,) bool or None.
    """
    P, Q = np.asarray(obs, dtype=np.float64), np.asarray(model, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"obs and model must be matching (N, 3) arrays; got {P.shape} and {Q.shape}")
    if method not in ("eigen", "sklearn"):
        raise ValueError(f"method must be 'eigen' or 'sklearn'; got {method!r}")
    ok = np.isfinite(P).all(axis=1) & np.isfinite(Q).all(axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool).reshape(-1)
    idx = np.flatnonzero(ok)
    mask = np.zeros(P.shape[0], dtype=bool)
    if idx.size < 3:
        mask[idx] = True
        return mask
    ps = None if point_sigma_m is None else np.asarray(point_sigma_m, dtype=np.float64).reshape(-1)[idx]
    A = consistency_affinity(P[idx], Q[idx], sigma_m, ps)
    order = np.argsort(-np.abs(np.linalg.eigh(A)[1][:, -1]), kind="stable")
    if method == "sklearn":
        from sklearn.cluster import SpectralClustering

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "graph is not fully connected" is expected when outliers exist
            labels = SpectralClustering(n_clusters=2, affinity="precomputed", random_state=seed,
                                        assign_labels="discretize").fit_predict(A + np.eye(len(A)) + 1e-6)
        members = np.flatnonzero(labels == np.argmax([A[np.ix_(labels == c, labels == c)].sum() for c in (0, 1)]))
        order = members[np.argsort(-A[np.ix_(members, members)].sum(axis=1), kind="stable")]
    elif start_rank:
        order = np.r_[order[start_rank], np.delete(order, start_rank)]
    agrees = A > np.exp(-(GATE_SIGMAS**2))  # |d_obs - d_model| < GATE_SIGMAS sigma_ij
    kept: list[int] = []
    for i in order:
        if not kept or agrees[i, kept].sum() >= AGREE_FRACTION * len(kept):
            kept.append(int(i))
    mask[idx[kept]] = True
    return mask


def pose_horn(uv, depth_m, K, model_kp, dist=None, conf=None, reject: str | None = "eigen", sigma_m: float = 0.005,
              keypoint_noise_px: float = 1.0, depth_noise_m: float = 0.001, verify_px: float | None = 10.0,
              refine: bool = True, min_conf: float = 0.0, seed: int = 0) -> PoseResult:
    """The pose by back-projection, outlier rejection and Horn's method (the paper's "Orthogonal Procrustes
    analysis based on 3D keypoints"): ``backproject_keypoints`` lifts the usable keypoints to 3D (Eq. 1-2),
    ``spectral_inliers`` keeps the rigidly consistent ones (``reject`` "eigen" or "sklearn"; None: all with a
    depth) and ``horn`` fits the model keypoints to them, weighted by ``conf``.

    Beyond the paper, with ``reject``: a pixel error of ``keypoint_noise_px`` moves a lifted point by
    ``keypoint_noise_px * hypot(z / fx, depth slope per px)``, its own sigma, which widens its affinity scale and
    lowers its Horn weight to ``1 / (depth_noise_m^2 + sigma^2)``; ``horn_checks`` retries the rejection at wider
    scales, refits, and with ``verify_px`` checks the pose against the 2D keypoints; with ``refine``,
    ``refinement.refine_horn_rgbd`` fits every usable pixel and the inliers' depths.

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
    use = _usable(uv, model, conf, min_conf)
    n_use = int(use.sum())
    if n_use < 3:
        return failed_pose(n, f"fewer than 3 usable keypoints ({n_use})", name, n_usable=n_use)
    obs, valid, slope = backproject_keypoints(np.where(use[:, None], uv, np.nan), depth_m, K, dist, return_slope=True)
    counts = {"n_usable": n_use, "n_depth": int(valid.sum())}
    if not valid.any():
        return failed_pose(n, "all depths invalid at the keypoints", name, **counts)
    if valid.sum() < 3:
        return failed_pose(n, f"fewer than 3 keypoints with a valid depth ({int(valid.sum())})", name, **counts)
    weight = np.ones(n) if conf is None else np.clip(np.nan_to_num(np.asarray(conf, float).reshape(-1)), 1e-6, None)
    # sideways z px / f, along the ray the depth slope of the surface (a grazing surface turns a pixel into cm)
    point_sigma = keypoint_noise_px * np.hypot(np.where(valid, obs[:, 2], 0.0) / K[0, 0], slope)

    def fit(mask, check_obs=True):  # a refit's points lie within mm of a rigid fit: no need to check them
        if mask.sum() < 3:
            return None, f"fewer than 3 inliers ({int(mask.sum())})"
        if _degenerate(model[mask]) or (check_obs and _degenerate(obs[mask])):
            return None, "collinear inliers"
        try:
            return horn(model[mask], obs[mask], weight[mask]), ""
        except ValueError:  # procrustes.horn's own collinearity check
            return None, "collinear inliers"

    if reject is None:
        T, why = fit(valid)
        inl = valid
    else:
        weight = weight / (depth_noise_m**2 + point_sigma**2)
        inl = consistent_set(lambda w: spectral_inliers(obs, model, valid, w * sigma_m, w * point_sigma, reject, seed),
                             counts["n_depth"])
        T, why = fit(inl)
        first = (T, inl)
        T, inl = refit_inliers(T, inl, lambda m: fit(m, check_obs=False)[0], model, obs, valid, point_sigma)
        if verify_px is not None:
            T, inl, agree = verify_2d(T, inl, first, lambda m: fit(m)[0],
                                      lambda k: spectral_inliers(obs, model, valid, sigma_m, point_sigma, start_rank=k),
                                      counts["n_depth"], model[use], uv[use], K, dist, verify_px)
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
    return PoseResult(T, inl.copy(), True, "", name, {"rms_m": rms, **counts, "n_inliers": int(inl.sum()),
                                                      "refined": T_r is not None})
