"""The object pose from 2D keypoints (paper Section III-E): PnP-RANSAC, or back-projection + spectral outlier
rejection + Horn's method.

Two routes from the keypoints ``uv`` (N, 2) found in an image to ``T_cam_obj`` (4, 4):

* ``pose_pnp``: EPnP inside OpenCV's RANSAC (``cv2.solvePnPRansac``), then Levenberg-Marquardt on the inliers.
* ``pose_horn``: where a depth image exists, each keypoint is lifted to 3D (Eq. 1-2, ``backproject_keypoints``),
  points that break the rigid-body distances are rejected (``consistency_affinity``, ``spectral_inliers``), and
  Horn's closed form (``helpers.core.procrustes.horn``) aligns the model keypoints to the rest.

``estimate_pose`` runs either on one frame, optionally followed by ICP (``refinement``) and the turn about the
long axis from the mesh's colors (``color_turn``).

No solver raises on bad data: each returns a ``PoseResult`` whose ``ok`` is False and whose ``reason`` says why
(too few keypoints, NaN keypoints, all depths invalid, collinear inliers, a model with another number of
keypoints). A ``PoseResult`` unpacks as ``T_cam_obj, inliers = pose_pnp(...)``; ``T_cam_obj`` is None on failure.
Only programming errors (a K that is not a camera matrix, say) raise ``ValueError``.
"""

from __future__ import annotations

import time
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
    rotation_error_deg,
    transform_points,
    undistort_pixels,
)
from ..core.procrustes import horn
from .color_turn import ColoredSurface, refine_roll_color
from .refinement import depth_points_near, refine_icp, refine_rgbd

__all__ = ["PoseResult", "PNP_METHODS", "DEGENERATE_RATIO", "pose_pnp", "backproject_keypoints",
           "consistency_affinity", "spectral_inliers", "pose_horn", "estimate_pose"]

#: PnP solvers by name; OpenCV's flags, never their numbers.
PNP_METHODS: dict[str, int] = {"epnp": cv2.SOLVEPNP_EPNP, "sqpnp": cv2.SOLVEPNP_SQPNP, "ippe": cv2.SOLVEPNP_IPPE,
                               "iterative": cv2.SOLVEPNP_ITERATIVE}

#: Smallest ratio of the second to the first singular value of centred points before they count as collinear
#: (a rotation about that line would be undetermined).
DEGENERATE_RATIO = 1e-3
#: spectral_inliers: a pair agrees when |d_obs - d_model| is within GATE_SIGMAS of its sigma; a point is kept when
#: it agrees with AGREE_FRACTION of the points kept before it.
GATE_SIGMAS = 2.0
AGREE_FRACTION = 0.8
#: pose_horn: the consistent set must hold MIN_CONSISTENT points and MIN_CONSISTENT_FRACTION of those with a depth,
#: else the rejection is rerun with its scales doubled, then quadrupled (keypoints noisier than assumed).
MIN_CONSISTENT, MIN_CONSISTENT_FRACTION = 4, 0.2
#: pose_horn's refit: points within 3 robust std of the inliers' residuals, clipped to this range (m), are refitted.
REFIT_RANGE_M = (0.003, 0.008)
#: pose_horn's check against the 2D keypoints: below VERIFY_FRACTION reprojecting within verify_px, other
#: consistent sets (VERIFY_ALTERNATIVES of them, and the first less one point each) are tried; below
#: VERIFY_MIN_FRACTION the frame fails.
VERIFY_FRACTION, VERIFY_MIN_FRACTION, VERIFY_ALTERNATIVES = 0.75, 0.4, 6
#: pose_horn keeps refine_rgbd's pose only when it moves the closed form's by less than this (m, degrees).
REFINE_MAX_MOVE = (0.05, 20.0)
MAD_TO_STD = 1.4826  # a median absolute deviation times this is a robust standard deviation


@dataclass
class PoseResult:
    """What a solver found: ``T_cam_obj`` (4, 4) metres or None, ``inliers`` (N,) bool, ``ok``, ``reason``.

    ``info`` holds figures such as ``rms_px`` (PnP reprojection RMS on inliers) or ``rms_m`` (Horn residual),
    ``n_usable`` and ``n_inliers``. Iterating gives ``(T_cam_obj, inliers)``.
    """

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


def _fail(n: int, reason: str, method: str, **info) -> PoseResult:
    return PoseResult(None, np.zeros(n, dtype=bool), False, reason, method, dict(info))


def _as_uv(uv) -> np.ndarray:
    """Pixels (N, 2) float64 that may hold NaN (missing keypoints); OpenCV's (N, 1, 2) is flattened."""
    a = np.asarray(uv, dtype=np.float64)
    if a.ndim == 3 and a.shape[1:] == (1, 2):
        a = a.reshape(-1, 2)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ValueError(f"uv must have shape (N, 2) (or (N, 3) as u, v, visible); got {a.shape}")
    return a[:, :2]


def _as_model(model_kp) -> np.ndarray:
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


# --------------------------------------------------------------------------- PnP


def pose_pnp(uv, model_kp, K, dist=None, conf=None, method: str = "epnp", refine: bool = True,
             reprojection_error_px: float = 6.0, iterations: int = 200, confidence: float = 0.999,
             min_conf: float = 0.0, seed: int = 0) -> PoseResult:
    """The pose by PnP inside RANSAC (the paper's "PnP approach based on 2D keypoints").

    Parameters
    ----------
    uv : (N, 2) keypoint pixels as captured (distorted); NaN rows are missing keypoints.
    model_kp : (N, 3) model keypoints, metres, object frame (or a ``helpers.core.io.Keypoints``).
    K : (3, 3) camera matrix; dist : OpenCV distortion coefficients or None.
    conf : (N,) per-keypoint confidences or None; keypoints below ``min_conf`` are not used.
    method : "epnp" (default, the paper's), "sqpnp", "ippe" (planar models only) or "iterative".
    refine : Levenberg-Marquardt (``cv2.solvePnPRefineLM``) on the RANSAC inliers.
    reprojection_error_px : RANSAC inlier threshold; iterations, confidence : RANSAC's.
    seed : seeds OpenCV's RNG so RANSAC is reproducible.

    Returns
    -------
    PoseResult with ``T_cam_obj`` (4, 4) and ``inliers`` (N,) bool; ``info["rms_px"]`` on the inliers.
    """
    name = f"pnp-{method}"
    if method not in PNP_METHODS:
        raise ValueError(f"method must be one of {sorted(PNP_METHODS)}; got {method!r}")
    K, dist, uv, model = as_camera_matrix(K), as_dist(dist), _as_uv(uv), _as_model(model_kp)
    n = uv.shape[0]
    if model.shape[0] != n:
        return _fail(n, f"mismatched model: {n} keypoints in the image but {model.shape[0]} on the model", name)
    idx = np.flatnonzero(_usable(uv, model, conf, min_conf))
    if idx.size < 4:
        why = "NaN keypoints" if np.any(~np.isfinite(uv)) else "low confidence"
        return _fail(n, f"fewer than 4 usable keypoints ({idx.size}; {why})", name, n_usable=int(idx.size))
    obj, img = np.ascontiguousarray(model[idx]), np.ascontiguousarray(uv[idx])
    if _degenerate(obj):
        return _fail(n, "degenerate model keypoints: collinear", name, n_usable=int(idx.size))
    dist_cv = np.zeros(5) if dist is None else dist
    cv2.setRNGSeed(int(seed))
    try:
        ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, K, dist_cv, iterationsCount=int(iterations),
                                                 reprojectionError=float(reprojection_error_px),
                                                 confidence=float(confidence), flags=PNP_METHODS[method])
    except cv2.error as e:
        return _fail(n, f"solvePnPRansac failed: {str(e).strip().splitlines()[-1]}", name, n_usable=int(idx.size))
    if not ok or inl is None or len(inl) < 4:
        return _fail(n, "RANSAC found no consensus of >= 4 keypoints", name, n_usable=int(idx.size))
    inl = np.asarray(inl).reshape(-1)
    if _degenerate(obj[inl]):
        return _fail(n, "collinear inliers", name, n_usable=int(idx.size))
    if refine:
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], K, dist_cv, rvec, tvec)
    try:
        T = T_from_rvec_tvec(rvec.reshape(3), tvec.reshape(3))
    except ValueError as e:
        return _fail(n, f"PnP returned an invalid pose: {e}", name)
    P = transform_points(T, obj[inl])
    if np.any(P[:, 2] <= 0):
        return _fail(n, "PnP solution puts inlier keypoints behind the camera", name, n_usable=int(idx.size))
    rms = float(np.sqrt(np.mean(np.sum((project_points(P, K, dist) - img[inl]) ** 2, axis=1))))
    inliers = np.zeros(n, dtype=bool)
    inliers[idx[inl]] = True
    info = {"rms_px": rms, "n_usable": int(idx.size), "n_inliers": int(inl.size)}
    return PoseResult(T, inliers, True, "", name, info)


# --------------------------------------------------------------------------- back-projection (Eq. 1-2)


def backproject_keypoints(uv, depth_m, K, dist=None, window_px: int = 2, agg: str = "plane",
                          min_valid_fraction: float = 0.3, depth_range_m: tuple[float, float] = (0.05, 10.0),
                          edge_tol_m: float = 0.01, return_slope: bool = False):
    """3D keypoints in the camera frame from pixels and a depth image (Eq. 1-2).

    The depth at each keypoint comes from the valid depths (within ``depth_range_m``) in a (2 window_px + 1)^2
    pixel window: by default (``agg="plane"``) a least-squares plane ``z = a + b du + c dv`` through the window
    pixels within ``edge_tol_m`` of the window's median (so a depth edge does not bend it), evaluated at the
    keypoint's sub-pixel position; or the median (``"median"``), the nearest (``"min"``) or the centre value
    (``"center"``). A keypoint whose window has fewer than ``min_valid_fraction`` valid depths, or that lies outside
    the image, is invalid (its point is NaN), never zero-filled. Then ``helpers.core.geometry.backproject``:
    ``X = Z (u - cx) / fx``, ``Y = Z (v - cy) / fy`` (Eq. 1-2), on the pixel undistorted first when ``dist`` is
    given (the depth image must be registered to the color image, as BOP's are).

    Parameters
    ----------
    uv : (N, 2) pixels (NaN = missing); depth_m : (H, W) metres along the optical axis, 0 or NaN = none.
    K : (3, 3); dist : distortion of the image the pixels were found in, or None.

    Returns
    -------
    points : (N, 3) metres, NaN where invalid; valid : (N,) bool; with ``return_slope`` also slope (N,): the
    fitted plane's depth change in metres per pixel (0 where no plane fits), which turns a pixel error into depth.
    """
    uv, K, dist = _as_uv(uv), as_camera_matrix(K), as_dist(dist)
    D = np.asarray(depth_m)
    if D.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image in metres; got shape {D.shape}")
    if agg not in ("plane", "median", "min", "center"):
        raise ValueError(f"agg must be 'plane', 'median', 'min' or 'center'; got {agg!r}")
    n, (H, W) = uv.shape[0], D.shape
    z, slope = np.full(n, np.nan), np.zeros(n)
    finite = np.isfinite(uv).all(axis=1)
    # the nearest pixel centre (clipped first, so a huge coordinate cannot overflow the integer conversion)
    col = np.rint(np.clip(np.where(finite, uv[:, 0], -1.0), -1.0, W)).astype(np.int64)
    row = np.rint(np.clip(np.where(finite, uv[:, 1], -1.0), -1.0, H)).astype(np.int64)
    idx = np.flatnonzero(finite & (col >= 0) & (col < W) & (row >= 0) & (row < H))
    dv, du = (a.reshape(-1) for a in np.mgrid[-window_px:window_px + 1, -window_px:window_px + 1])
    rr, cc = row[idx, None] + dv, col[idx, None] + du  # (M, P) window pixels, row by row
    on = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)  # pixels off the image count as invalid
    patch = np.where(on, D[np.clip(rr, 0, H - 1), np.clip(cc, 0, W - 1)].astype(np.float64), np.nan)
    with np.errstate(invalid="ignore"):
        patch[~((patch >= depth_range_m[0]) & (patch <= depth_range_m[1]))] = np.nan
    good = np.isfinite(patch)
    if agg == "center":
        z[idx] = patch[:, du.size // 2]
    else:
        keep = good.mean(axis=1) >= max(min_valid_fraction, 1e-12)
        sub, p = idx[keep], patch[keep]
        z[sub] = np.nanmin(p, axis=1) if agg == "min" else np.nanmedian(p, axis=1)
        # the plane through the pixels near the median: its value at the keypoint and its slope
        A = np.column_stack([np.ones(du.size), du, dv])  # (P, 3)
        w = (np.abs(np.nan_to_num(p, nan=np.inf) - z[sub, None]) <= edge_tol_m).astype(np.float64)
        normal = (A.T[None] * w[:, None, :]) @ A  # (M, 3, 3) normal matrices of the weighted fits
        rhs = (A.T[None] * w[:, None, :]) @ np.nan_to_num(p)[..., None]  # (M, 3, 1)
        n_px = w.sum(axis=1)
        # a plane needs pixels spread in both directions: a well-conditioned normal matrix
        fits = (n_px >= 6) & (np.linalg.det(normal) > 1e-3 * n_px**3)
        if fits.any():
            a, gu, gv = np.linalg.solve(normal[fits], rhs[fits])[..., 0].T
            slope[sub[fits]] = np.hypot(gu, gv)
            if agg == "plane":
                z[sub[fits]] = a + gu * (uv[sub[fits], 0] - col[sub[fits]]) + gv * (uv[sub[fits], 1] - row[sub[fits]])
    valid = np.isfinite(z) & (z > 0)
    pts = np.full((n, 3), np.nan)
    if valid.any():
        pix = uv[valid]
        if dist is not None:  # where an ideal camera would see the ray through the distorted pixel
            pix = project_points(np.column_stack([undistort_pixels(pix, K, dist), np.ones(len(pix))]), K)
        pts[valid] = backproject(pix, z[valid], K)
    return (pts, valid, slope) if return_slope else (pts, valid)


# --------------------------------------------------------------------------- spectral outlier rejection


def _pairwise(P: np.ndarray) -> np.ndarray:
    return np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)


def consistency_affinity(obs, model, sigma_m: float = 0.01, point_sigma_m=None) -> np.ndarray:
    """Pairwise rigid-consistency affinity (M, M): ``A_ij = exp(-(|d_obs_ij - d_model_ij| / sigma_ij)^2)``.

    ``d_obs_ij`` is the distance between observed points i and j (M, 3), ``d_model_ij`` between the matching
    model keypoints, both metres. A rigid motion keeps every distance, so correct matches are mutually
    consistent (A near 1) while a wrong point disagrees with almost all others. The diagonal is 0.
    ``sigma_ij = sigma_m``, or with ``point_sigma_m`` (M,) (each observed point's own uncertainty, m)
    ``sqrt(sigma_m^2 + point_sigma_m_i^2 + point_sigma_m_j^2)``.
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

    The affinity of ``consistency_affinity`` is clustered by its principal eigenvector (``method="eigen"``,
    Leordeanu & Hebert 2005: the eigenvector's large entries mark the dominant mutually consistent set), or by
    scikit-learn's ``SpectralClustering(affinity="precomputed")`` into two groups, keeping the one with the larger
    total affinity (``method="sklearn"``). A greedy pass then walks the points in that order (``start_rank`` k > 0:
    from the eigenvector's k-th point on, an alternative consistent set) and keeps a point when its distances to
    at least AGREE_FRACTION of the points kept so far match the model's within GATE_SIGMAS of the pair's sigma.

    Parameters
    ----------
    obs : (N, 3) observed points (camera frame), NaN where unknown; model : (N, 3) model keypoints.
    valid : (N,) bool or None (finite rows). sigma_m, point_sigma_m : as in ``consistency_affinity``.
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


# --------------------------------------------------------------------------- Horn


def pose_horn(uv, depth_m, K, model_kp, dist=None, conf=None, reject: str | None = "eigen", sigma_m: float = 0.005,
              keypoint_noise_px: float = 1.0, depth_noise_m: float = 0.001, verify_px: float | None = 10.0,
              refine: bool = True, min_conf: float = 0.0, seed: int = 0) -> PoseResult:
    """The pose by back-projection, outlier rejection and Horn's method (the paper's "Orthogonal Procrustes
    analysis based on 3D keypoints").

    1. ``backproject_keypoints`` lifts each usable keypoint to 3D (Eq. 1-2). A pixel error of
       ``keypoint_noise_px`` moves the lifted point by ``keypoint_noise_px * hypot(z / fx, depth slope per px)``:
       each point's own sigma, which widens its affinity scale and thresholds and lowers its Horn weight
       ``1 / (depth_noise_m^2 + sigma^2)``.
    2. ``spectral_inliers`` keeps the rigidly consistent points (``reject`` "eigen" or "sklearn"; None: every
       point with a depth, the ablation without rejection); a set smaller than MIN_CONSISTENT (or
       MIN_CONSISTENT_FRACTION of the points) is sought again with the scales doubled, then quadrupled.
    3. ``helpers.core.procrustes.horn`` fits the model keypoints to them (weighted by ``conf`` where given); then
       the points closer to that fit than three robust std of the inliers' residuals (within REFIT_RANGE_M)
       become the inliers and Horn runs again, twice at most.
    4. With ``verify_px``, the pose must reproject VERIFY_FRACTION of the usable 2D keypoints (hidden ones too)
       within ``verify_px`` px; when it does not, the other consistent sets are fitted and the best-agreeing pose
       kept; below VERIFY_MIN_FRACTION the frame fails rather than return a pose that contradicts the image.
    5. With ``refine``, ``refinement.refine_rgbd`` fits every usable keypoint's pixel and the inliers' depths,
       each with its own noise, as PnP's LM step refines EPnP (kept when it moves the pose by < REFINE_MAX_MOVE).

    Parameters
    ----------
    uv : (N, 2) keypoint pixels (NaN = missing); depth_m : (H, W) metres registered to the image (0 = none).
    K, dist : the image's camera; model_kp : (N, 3) metres, object frame.
    conf : (N,) confidences or None: below ``min_conf`` unused, otherwise Horn's weights.
    sigma_m : the affinity scale of ``spectral_inliers``; seed : for ``reject="sklearn"``.

    Returns
    -------
    PoseResult; ``info["rms_m"]`` is the RMS 3D residual of the inliers.
    """
    name = "horn" + (f"+{reject}" if reject else "")
    K, dist, uv, model = as_camera_matrix(K), as_dist(dist), _as_uv(uv), _as_model(model_kp)
    n = uv.shape[0]
    if model.shape[0] != n:
        return _fail(n, f"mismatched model: {n} keypoints in the image but {model.shape[0]} on the model", name)
    if reject not in (None, "eigen", "sklearn"):
        raise ValueError(f"reject must be 'eigen', 'sklearn' or None; got {reject!r}")
    use = _usable(uv, model, conf, min_conf)
    n_use = int(use.sum())
    if n_use < 3:
        return _fail(n, f"fewer than 3 usable keypoints ({n_use})", name, n_usable=n_use)
    obs, valid, slope = backproject_keypoints(np.where(use[:, None], uv, np.nan), depth_m, K, dist, return_slope=True)
    counts = {"n_usable": n_use, "n_depth": int(valid.sum())}
    if not valid.any():
        return _fail(n, "all depths invalid at the keypoints", name, **counts)
    if valid.sum() < 3:
        return _fail(n, f"fewer than 3 keypoints with a valid depth ({int(valid.sum())})", name, **counts)
    weight = np.ones(n) if conf is None else np.clip(np.nan_to_num(np.asarray(conf, float).reshape(-1)), 1e-6, None)
    # sideways z px / f, along the ray the depth slope of the surface (a grazing surface turns a pixel into cm)
    point_sigma = keypoint_noise_px * np.hypot(np.where(valid, obs[:, 2], 0.0) / K[0, 0], slope)

    def fit(mask, check_obs=True):
        # (a refit keeps points within millimetres of a rigid fit: its observed set is as (non-)collinear as the
        # model's)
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
        need = max(MIN_CONSISTENT, int(np.ceil(MIN_CONSISTENT_FRACTION * valid.sum())))
        for widen in (1.0, 2.0, 4.0):
            inl = spectral_inliers(obs, model, valid, widen * sigma_m, widen * point_sigma, reject, seed)
            if inl.sum() >= need:
                break
        T, why = fit(inl)
        T_first, inl_first = T, inl
        for _ in range(2 if T is not None else 0):  # the refit
            res = np.full(n, np.inf)
            res[valid] = np.linalg.norm(transform_points(T, model[valid]) - obs[valid], axis=1)
            thr = np.clip(3.0 * MAD_TO_STD * np.median(res[inl]), *REFIT_RANGE_M)
            new = valid & (res < np.hypot(thr, 3.0 * point_sigma))
            T_new = None if np.array_equal(new, inl) else fit(new, check_obs=False)[0]
            if T_new is None:
                break
            T, inl = T_new, new
        if verify_px is not None:
            def agreement(T_):  # how many usable keypoints the pose reprojects within verify_px
                if T_ is None:
                    return -1
                uv_ = project_points(transform_points(T_, model[use]), K, dist, behind="nan")
                return int(np.count_nonzero(np.linalg.norm(uv_ - uv[use], axis=1) < verify_px))

            agree = agreement(T)
            if agree < VERIFY_FRACTION * n_use:
                sets = [spectral_inliers(obs, model, valid, sigma_m, point_sigma, start_rank=k)
                        for k in range(min(VERIFY_ALTERNATIVES, int(valid.sum()) - 1) + 1)]
                if inl_first.sum() >= 5:  # the first set less one point each: one wrong point bends the whole fit
                    sets += [inl_first & (np.arange(n) != i) for i in np.flatnonzero(inl_first)]
                for T_c, c in [(T_first, inl_first)] + [(fit(c)[0], c) for c in sets]:
                    a = agreement(T_c)
                    if a > agree:
                        T, inl, agree, why = T_c, c, a, ""
            if T is not None and agree < VERIFY_MIN_FRACTION * n_use:
                return _fail(n, f"pose disagrees with the 2D keypoints ({agree} of {n_use} within {verify_px} px)",
                             name, **counts)
            counts["n_agree_2d"] = agree
    if T is None:
        return _fail(n, why, name, **{k: counts[k] for k in ("n_usable", "n_depth")})
    if T[2, 3] <= 0:
        return _fail(n, "Horn solution puts the object behind the camera", name)
    refined = False
    if refine and reject is not None and inl.sum() >= 3:
        # every usable keypoint's pixel, the inliers' depths (the others' depth is that of whatever hides them);
        # the pixels' std from their robust scatter about Horn's pose where that exceeds keypoint_noise_px
        xy = undistort_pixels(uv[use], K, dist)
        X = transform_points(T, model[use])
        with np.errstate(divide="ignore", invalid="ignore"):
            r_px = np.abs((X[:, :2] / X[:, 2:3] - xy) * K[0, 0])
        r_px = r_px[np.isfinite(r_px)]
        s_px = max(keypoint_noise_px, MAD_TO_STD * np.median(r_px)) if r_px.size else keypoint_noise_px
        T_r = refine_rgbd(T, model[use], xy, np.where(inl[use], obs[use, 2], np.nan), s_px / K[0, 0],
                          np.hypot(depth_noise_m, keypoint_noise_px * slope[use]))
        moved_m, moved_deg = np.linalg.norm(T_r[:3, 3] - T[:3, 3]), rotation_error_deg(T[:3, :3], T_r[:3, :3])
        if T_r[2, 3] > 0 and moved_m < REFINE_MAX_MOVE[0] and moved_deg < REFINE_MAX_MOVE[1]:
            T, refined = T_r, True
    rms = float(np.sqrt(np.mean(np.sum((transform_points(T, model[inl]) - obs[inl]) ** 2, axis=1))))
    return PoseResult(T, inl.copy(), True, "", name, {"rms_m": rms, **counts, "n_inliers": int(inl.sum()),
                                                      "refined": refined})


# --------------------------------------------------------------------------- one frame, both routes


def estimate_pose(uv, K, model_kp, method: str = "pnp", depth=None, dist=None, conf=None, icp: bool = False,
                  model_points=None, reject: str | None = "eigen", seed: int = 0, color: ColoredSurface | None = None,
                  image=None, **kwargs) -> PoseResult:
    """One frame: ``method`` "pnp" or "horn" (needs ``depth``, metres), optionally + ICP (needs depth and
    ``model_points`` (M, 3), object frame). ICP's outcome is in ``info["icp"]``; a failed ICP keeps the pose.
    With ``color`` (a ``ColoredSurface``) and ``image`` (H, W, 3) RGB, the pose is then turned about the long axis
    by ``refine_roll_color`` (``info["color"]``) and, with ``icp``, ICP runs once more. ``kwargs`` go to
    ``pose_pnp`` or ``pose_horn``. ``info["time_s"]`` is the solver's time, ``info["icp_time_s"]`` ICP's and the
    color step's."""
    t0 = time.perf_counter()
    if method == "pnp":
        res = pose_pnp(uv, model_kp, K, dist, conf, seed=seed, **kwargs)
    elif method == "horn":
        if depth is None:
            return _fail(len(_as_uv(uv)), "no depth image for Horn's method", "horn")
        res = pose_horn(uv, depth, K, model_kp, dist, conf, reject=reject, seed=seed, **kwargs)
    else:
        raise ValueError(f"method must be 'pnp' or 'horn'; got {method!r}")
    res.info["time_s"] = time.perf_counter() - t0
    if not res.ok:
        return res
    if icp and (depth is None or model_points is None):
        raise ValueError("icp=True needs depth and model_points")
    if color is not None and image is None:
        raise ValueError("color refinement needs the image")
    t1 = time.perf_counter()

    def run_icp(key):
        r = refine_icp(res.T_cam_obj, model_points, depth_points_near(depth, K, res.T_cam_obj, model_points, dist))
        res.info[key] = {"ok": r.ok, "reason": r.reason, "cost": r.cost, "n_points": r.n_points}
        if r.ok:
            res.T_cam_obj = r.T_cam_obj
        return r.ok

    if icp and run_icp("icp"):
        res.method += "+icp"
    if color is not None:
        c = refine_roll_color(res.T_cam_obj, color, image, K, depth, dist)
        res.info["color"] = {"ok": c.ok, "reason": c.reason, "angle_deg": c.angle_deg, "score": c.score,
                             "score_before": c.score_before}
        if c.ok:
            res.T_cam_obj = c.T_cam_obj
            res.method += "+color"
            if icp:
                run_icp("icp_after_color")
    if icp or color is not None:
        res.info["icp_time_s"] = time.perf_counter() - t1
    return res
