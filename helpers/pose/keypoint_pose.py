"""The object pose from 2D keypoints (paper Section III-E): PnP-RANSAC (``pose_pnp``: EPnP in
``cv2.solvePnPRansac``, then LM), or ``pose_horn``: keypoints lifted to 3D with the depth at their pixels (Eq. 1-2,
``backproject_keypoints``), those that break the rigid-body distances rejected (``consistency_affinity``,
``spectral_inliers``) and Horn's closed form (``helpers.core.procrustes.horn``) on the rest.

This module is the paper's method alone. What the pipeline runs adds a sub-pixel depth read, retries, a refit, a
2D check and an RGB-D refinement: ``horn_checks.pose_horn_checked``, built from the pieces here.

No solver raises on bad data: a ``PoseResult`` with ``ok`` False says why; only programming errors raise
``ValueError``.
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

__all__ = ["PoseResult", "PNP_METHODS", "DEGENERATE_RATIO", "GATE_SIGMAS", "AGREE_FRACTION", "failed_pose",
           "as_keypoint_pixels", "as_model_keypoints", "usable_keypoints", "collinear", "pose_pnp", "nearest_pixels",
           "pixel_depths", "lift_keypoints", "backproject_keypoints", "consistency_affinity", "eigen_order",
           "greedy_inliers", "spectral_inliers", "fit_horn", "pose_horn"]

#: PnP solvers by name; OpenCV's flags, never their numbers.
PNP_METHODS: dict[str, int] = {"epnp": cv2.SOLVEPNP_EPNP, "sqpnp": cv2.SOLVEPNP_SQPNP, "ippe": cv2.SOLVEPNP_IPPE,
                               "iterative": cv2.SOLVEPNP_ITERATIVE}

#: Smallest ratio of the second to the first singular value of centred points before they count as collinear
#: (a rotation about that line would be undetermined).
DEGENERATE_RATIO = 1e-3
#: The greedy pass of the rejection: a pair agrees when |d_obs - d_model| is within GATE_SIGMAS of its sigma; a
#: point is kept when it agrees with AGREE_FRACTION of the points kept before it.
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


def usable_keypoints(uv: np.ndarray, model: np.ndarray, conf, min_conf: float) -> np.ndarray:
    """The keypoints (N,) bool a solver may use: finite pixel ``uv`` (N, 2) and model point (N, 3), and with
    ``conf`` (N,) a confidence of at least ``min_conf``."""
    ok = np.isfinite(uv).all(axis=1) & np.isfinite(model).all(axis=1)
    if conf is not None:
        c = np.asarray(conf, dtype=np.float64).reshape(-1)
        if c.shape[0] != uv.shape[0]:
            raise ValueError(f"conf must have one value per keypoint ({uv.shape[0]}); got {c.shape[0]}")
        ok &= np.isfinite(c) & (c >= min_conf)
    return ok


def collinear(P: np.ndarray) -> bool:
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
    idx = np.flatnonzero(usable_keypoints(uv, model, conf, min_conf))
    if idx.size < 4:
        why = "NaN keypoints" if np.any(~np.isfinite(uv)) else "low confidence"
        return failed_pose(n, f"fewer than 4 usable keypoints ({idx.size}; {why})", name, n_usable=int(idx.size))
    obj, img = np.ascontiguousarray(model[idx]), np.ascontiguousarray(uv[idx])
    if collinear(obj):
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
    if collinear(obj[inl]):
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


def nearest_pixels(uv, shape):
    """The nearest pixel centre of each keypoint ``uv`` (N, 2) px (NaN = missing) in an image of ``shape`` (H, W):
    row (N,) and column (N,) int64, and inside (N,) bool, False off the image and for a missing keypoint."""
    uv = np.asarray(uv, dtype=np.float64)
    H, W = shape[:2]
    finite = np.isfinite(uv).all(axis=1)
    # clipped first, so a huge coordinate cannot overflow the integer conversion
    col = np.rint(np.clip(np.where(finite, uv[:, 0], -1.0), -1.0, W)).astype(np.int64)
    row = np.rint(np.clip(np.where(finite, uv[:, 1], -1.0), -1.0, H)).astype(np.int64)
    return row, col, finite & (col >= 0) & (col < W) & (row >= 0) & (row < H)


def pixel_depths(uv, depth_m) -> np.ndarray:
    """The keypoints' depth ``T_z`` of Eq. 1-2: the depth image ``depth_m`` (H, W) metres, registered to the image,
    at each keypoint's nearest pixel (where its ray meets the point cloud). uv : (N, 2) px (NaN = missing). Returns
    (N,) metres; NaN off the image, for a missing keypoint and where the image has no depth (0 or NaN)."""
    uv = as_keypoint_pixels(uv)
    D = np.asarray(depth_m)
    if D.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image in metres; got shape {D.shape}")
    row, col, inside = nearest_pixels(uv, D.shape)
    z = np.full(uv.shape[0], np.nan)
    z[inside] = D[row[inside], col[inside]]
    z[~(z > 0)] = np.nan
    return z


def lift_keypoints(uv, z_m, K, dist=None):
    """Eq. 1-2: the 3D keypoints in the camera frame from pixels ``uv`` (N, 2) px (NaN = missing) and their depths
    ``z_m`` (N,) metres along the optical axis (NaN or 0 = none).

    ``X = Z (u - cx) / fx``, ``Y = Z (v - cy) / fy`` (``geometry.backproject``) on the undistorted pixel. Returns
    points (N, 3) metres (NaN where invalid, never zero-filled) and valid (N,) bool.
    """
    uv, K, dist = as_keypoint_pixels(uv), as_camera_matrix(K), as_dist(dist)
    z = np.asarray(z_m, dtype=np.float64).reshape(-1)
    if z.shape[0] != uv.shape[0]:
        raise ValueError(f"z must have one depth per keypoint ({uv.shape[0]}); got {z.shape[0]}")
    valid = np.isfinite(uv).all(axis=1) & np.isfinite(z) & (z > 0)
    pts = np.full((uv.shape[0], 3), np.nan)
    if valid.any():
        pix = uv[valid]
        if dist is not None:  # where an ideal camera would see the ray through the distorted pixel
            pix = project_points(np.column_stack([undistort_pixels(pix, K, dist), np.ones(len(pix))]), K)
        pts[valid] = backproject(pix, z[valid], K)
    return pts, valid


def backproject_keypoints(uv, depth_m, K, dist=None):
    """3D keypoints in the camera frame from pixels and a depth image (Eq. 1-2): ``lift_keypoints`` with the depth
    at each keypoint's pixel (``pixel_depths``).

    uv : (N, 2) px (NaN = missing); depth_m : (H, W) metres registered to the image, 0 or NaN = none. Returns
    points (N, 3) metres (NaN where invalid, never zero-filled) and valid (N,) bool.
    """
    return lift_keypoints(uv, pixel_depths(uv, depth_m), K, dist)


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


def eigen_order(A) -> np.ndarray:
    """The points (M,) by decreasing magnitude of their entry in the principal eigenvector of the affinity ``A``
    (M, M) (Leordeanu & Hebert 2005: its large entries mark the dominant consistent set)."""
    return np.argsort(-np.abs(np.linalg.eigh(A)[1][:, -1]), kind="stable")


def greedy_inliers(A, order) -> list[int]:
    """The greedy pass of ``spectral_inliers``: the points of the affinity ``A`` (M, M) walked in ``order`` (M,),
    each kept when its distances to AGREE_FRACTION of those kept before it match the model's within GATE_SIGMAS
    sigma. Returns the kept indices, in the order kept."""
    agrees = A > np.exp(-(GATE_SIGMAS**2))  # |d_obs - d_model| < GATE_SIGMAS sigma_ij
    kept: list[int] = []
    for i in order:
        if not kept or agrees[i, kept].sum() >= AGREE_FRACTION * len(kept):
            kept.append(int(i))
    return kept


def spectral_inliers(obs, model, valid=None, sigma_m: float = 0.005, point_sigma_m=None, method: str = "eigen",
                     seed: int = 0) -> np.ndarray:
    """Inlier mask (N,) of 3D keypoint matches that agree with one rigid motion.

    The affinity of ``consistency_affinity`` is ordered by its principal eigenvector (``method="eigen"``,
    ``eigen_order``), or split by scikit-learn's ``SpectralClustering`` into two groups, keeping the one of larger
    total affinity (``"sklearn"``); ``greedy_inliers`` then walks the points in that order. obs, model : (N, 3),
    NaN where unknown; valid : (N,) bool or None; sigma_m, point_sigma_m (N,) : as ``consistency_affinity``.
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
    if method == "eigen":
        order = eigen_order(A)
    else:
        from sklearn.cluster import SpectralClustering

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "graph is not fully connected" is expected when outliers exist
            labels = SpectralClustering(n_clusters=2, affinity="precomputed", random_state=seed,
                                        assign_labels="discretize").fit_predict(A + np.eye(len(A)) + 1e-6)
        members = np.flatnonzero(labels == np.argmax([A[np.ix_(labels == c, labels == c)].sum() for c in (0, 1)]))
        order = members[np.argsort(-A[np.ix_(members, members)].sum(axis=1), kind="stable")]
    mask[idx[greedy_inliers(A, order)]] = True
    return mask


def fit_horn(model_pts, obs, weight=None):
    """Horn's closed form (``procrustes.horn``): T_cam_obj (4, 4) that moves the model points (M, 3) onto the
    observed ones (M, 3), metres, weighted by ``weight`` (M,) or alike. Returns (T_cam_obj, "") or (None, reason)
    for fewer than 3 points or collinear ones (the rotation about their line is undetermined)."""
    if len(model_pts) < 3:
        return None, f"fewer than 3 inliers ({len(model_pts)})"
    if collinear(model_pts) or collinear(obs):
        return None, "collinear inliers"
    try:
        return horn(model_pts, obs, weight), ""
    except ValueError:  # procrustes.horn's own collinearity check
        return None, "collinear inliers"


def pose_horn(uv, depth_m, K, model_kp, dist=None, conf=None, reject: str | None = "eigen", sigma_m: float = 0.005,
              min_conf: float = 0.0, seed: int = 0) -> PoseResult:
    """The pose by back-projection, outlier rejection and Horn's method (the paper's "Orthogonal Procrustes
    analysis based on 3D keypoints"): ``backproject_keypoints`` lifts the usable keypoints to 3D with the depth at
    their pixels (Eq. 1-2), ``spectral_inliers`` keeps the rigidly consistent ones at the scale ``sigma_m`` metres
    (``reject`` "eigen" or "sklearn"; None: all with a depth) and ``horn`` fits the model keypoints to them,
    weighted by ``conf``.

    uv : (N, 2) px (NaN = missing); depth_m : (H, W) metres registered to the image (0 = none); model_kp (N, 3) m;
    conf : (N,) or None (below ``min_conf`` unused); seed : for ``reject="sklearn"``. Returns a PoseResult;
    ``info["rms_m"]`` is the RMS 3D residual of the inliers. (The pipeline runs ``horn_checks.pose_horn_checked``.)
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
    obs, valid = backproject_keypoints(np.where(use[:, None], uv, np.nan), depth_m, K, dist)
    counts = {"n_usable": n_use, "n_depth": int(valid.sum())}
    if not valid.any():
        return failed_pose(n, "all depths invalid at the keypoints", name, **counts)
    if valid.sum() < 3:
        return failed_pose(n, f"fewer than 3 keypoints with a valid depth ({int(valid.sum())})", name, **counts)
    inl = valid if reject is None else spectral_inliers(obs, model, valid, sigma_m, method=reject, seed=seed)
    weight = np.ones(n) if conf is None else np.clip(np.nan_to_num(np.asarray(conf, float).reshape(-1)), 1e-6, None)
    T, why = fit_horn(model[inl], obs[inl], weight[inl])
    if T is None:
        return failed_pose(n, why, name, **counts)
    if T[2, 3] <= 0:
        return failed_pose(n, "Horn solution puts the object behind the camera", name)
    rms = float(np.sqrt(np.mean(np.sum((transform_points(T, model[inl]) - obs[inl]) ** 2, axis=1))))
    return PoseResult(T, inl.copy(), True, "", name, {"rms_m": rms, **counts, "n_inliers": int(inl.sum())})
