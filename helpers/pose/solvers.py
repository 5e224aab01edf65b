"""The object pose from 2D keypoints (Section III-B): PnP-RANSAC, or back-projection + spectral outlier
rejection + Horn's method, optionally refined by ICP.

Two routes from the keypoints ``uv`` (N, 2) predicted in an image to ``T_cam_obj`` (4, 4):

* ``pose_pnp``: EPnP inside OpenCV's RANSAC (``cv2.solvePnPRansac``), then Levenberg-Marquardt on the inliers.
* ``pose_horn``: where a depth image exists, each keypoint is lifted to 3D (Eq. 1-2, ``backproject_keypoints``),
  points that break the rigid-body distances are rejected (``spectral_inliers``), and Horn's closed form
  (``helpers.procrustes.horn``) aligns the model keypoints to the rest.

``refine_icp`` optionally aligns the model surface to the depth points around the estimate.

No solver raises on bad data: each returns a ``PoseResult`` whose ``ok`` is False and whose ``reason`` says why
(too few keypoints, NaN keypoints, all depths invalid, collinear inliers, a model with another number of
keypoints). A ``PoseResult`` unpacks as ``T_cam_obj, inliers = pose_pnp(...)``; ``T_cam_obj`` is None on failure.
Only programming errors (a K that is not a camera matrix, say) raise ``ValueError``.

The command line ``python -m helpers estimate`` runs a whole scene and writes a BOP19 results CSV.
"""

from __future__ import annotations

import argparse
import functools
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core import io as bio
from ..core.config import DATA_SAMPLES
from ..core.geometry import (
    T_from_rvec_tvec,
    _undistort,
    as_camera_matrix,
    as_dist,
    as_transform,
    invert_T,
    project_points,
    transform_points,
    undistort_pixels,
)
from ..core.procrustes import horn_quaternion_matrix

__all__ = [
    "PoseResult",
    "IcpResult",
    "PNP_METHODS",
    "pose_pnp",
    "backproject_keypoints",
    "consistency_affinity",
    "spectral_inliers",
    "pose_horn",
    "surface_points",
    "depth_points_near",
    "refine_icp",
    "ColouredSurface",
    "ColourResult",
    "coloured_surface",
    "refine_roll_colour",
    "estimate_pose",
    "perturb_keypoints",
    "add_occluder",
    "SOLVERS",
    "refine_rgbd",
    "scene_frames",
    "controlled_trials",
    "keypoint_rows",
    "noisy_gt_keypoints",
    "estimate_scene",
    "write_bop_results",
    "main",
]

#: PnP solvers by name; OpenCV's flags, never their numbers.
PNP_METHODS: dict[str, int] = {
    "epnp": cv2.SOLVEPNP_EPNP,
    "sqpnp": cv2.SOLVEPNP_SQPNP,
    "ippe": cv2.SOLVEPNP_IPPE,
    "iterative": cv2.SOLVEPNP_ITERATIVE,
}

#: Smallest ratio of the second to the first singular value of centred inlier points before they count as
#: collinear (a rotation about that line would be undetermined).
DEGENERATE_RATIO = 1e-3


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
    C = P - P.mean(axis=0)
    e_max, e_mid, _ = _sym3_eigvals(C.T @ C)  # squared singular values
    return bool(e_max < 1e-18 or np.sqrt(max(e_mid, 0.0) / e_max) < DEGENERATE_RATIO)


def _sym3_eigvals(A: np.ndarray) -> tuple[float, float, float]:
    """Eigenvalues of a symmetric 3x3 matrix, largest first, in closed form (the trigonometric solution of the
    characteristic cubic; a tenth of ``np.linalg.eigvalsh``'s cost at this size)."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = A.tolist()
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    q = (a00 + a11 + a22) / 3.0
    p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
    if p2 <= 1e-300:
        return q, q, q
    p = math.sqrt(p2 / 6.0)
    b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
    b01, b02, b12 = a01 / p, a02 / p, a12 / p
    r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
    phi = math.acos(min(1.0, max(-1.0, r))) / 3.0
    e_max = q + 2.0 * p * math.cos(phi)
    e_min = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return e_max, 3.0 * q - e_max - e_min, e_min


def _median(a: np.ndarray) -> float:
    """Median of a non-empty 1-D array (np.median's dispatch costs 20x more at keypoint sizes)."""
    s = np.sort(a)
    return 0.5 * float(s[(s.size - 1) // 2] + s[s.size // 2])


def _pdist(P: np.ndarray) -> np.ndarray:
    """Pairwise distances (M, M) of points (M, 3)."""
    sq = np.einsum("ij,ij->i", P, P)
    return np.sqrt(np.maximum(sq[:, None] + sq[None, :] - 2.0 * P @ P.T, 0.0))


# --------------------------------------------------------------------------- PnP


def pose_pnp(
    uv,
    model_kp,
    K,
    dist=None,
    conf=None,
    method: str = "epnp",
    refine: bool = True,
    reprojection_error: float = 6.0,
    iterations: int = 200,
    confidence: float = 0.999,
    min_conf: float = 0.0,
    seed: int = 0,
) -> PoseResult:
    """The pose by PnP inside RANSAC (Section III-B, "PnP approach based on 2D keypoints").

    Parameters
    ----------
    uv : (N, 2) keypoint pixels as captured (distorted); NaN rows are missing keypoints.
    model_kp : (N, 3) model keypoints, metres, object frame (or a ``helpers.io.Keypoints``).
    K : (3, 3) camera matrix; dist : OpenCV distortion coefficients or None.
    conf : (N,) per-keypoint confidences or None; keypoints below ``min_conf`` are not used.
    method : "epnp" (default, the paper's), "sqpnp", "ippe" (planar models only) or "iterative".
    refine : Levenberg-Marquardt (``cv2.solvePnPRefineLM``) on the RANSAC inliers.
    reprojection_error : RANSAC inlier threshold, px.
    seed : seeds OpenCV's RNG so RANSAC is reproducible.

    Returns
    -------
    PoseResult with ``T_cam_obj`` (4, 4) and ``inliers`` (N,) bool; ``info["rms_px"]`` on the inliers.
    """
    name = f"pnp-{method}"
    if method not in PNP_METHODS:
        raise ValueError(f"method must be one of {sorted(PNP_METHODS)}; got {method!r}")
    K = as_camera_matrix(K)
    dist = as_dist(dist)
    uv = _as_uv(uv)
    model = _as_model(model_kp)
    n = uv.shape[0]
    if model.shape[0] != n:
        return _fail(n, f"mismatched model: {n} keypoints in the image but {model.shape[0]} on the model", name)
    use = _usable(uv, model, conf, min_conf)
    idx = np.flatnonzero(use)
    if idx.size < 4:
        why = "NaN keypoints" if np.any(~np.isfinite(uv)) else "low confidence"
        return _fail(n, f"fewer than 4 usable keypoints ({idx.size}; {why})", name, n_usable=int(idx.size))
    obj = np.ascontiguousarray(model[idx])
    img = np.ascontiguousarray(uv[idx])
    if _degenerate(obj):
        return _fail(n, "degenerate model keypoints: collinear", name, n_usable=int(idx.size))
    dist_cv = np.zeros(5) if dist is None else dist
    cv2.setRNGSeed(int(seed))
    try:
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            obj, img, K, dist_cv, iterationsCount=int(iterations), reprojectionError=float(reprojection_error),
            confidence=float(confidence), flags=PNP_METHODS[method],
        )
    except cv2.error as e:
        return _fail(n, f"solvePnPRansac failed: {str(e).strip().splitlines()[-1]}", name, n_usable=int(idx.size))
    if not ok or inl is None or len(inl) < 4:
        return _fail(n, "RANSAC found no consensus of >= 4 keypoints", name, n_usable=int(idx.size))
    inl = np.asarray(inl).reshape(-1)
    if _degenerate(obj[inl]):
        return _fail(n, "collinear inliers", name, n_usable=int(idx.size))
    rvec, tvec = rvec.reshape(3, 1).astype(np.float64), tvec.reshape(3, 1).astype(np.float64)
    if refine:
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], K, dist_cv, rvec, tvec)
    try:
        T = T_from_rvec_tvec(rvec.reshape(3), tvec.reshape(3))
    except ValueError as e:
        return _fail(n, f"PnP returned an invalid pose: {e}", name)
    z = transform_points(T, obj[inl])[:, 2]
    if np.any(z <= 0):
        return _fail(n, "PnP solution puts inlier keypoints behind the camera", name, n_usable=int(idx.size))
    proj, _ = cv2.projectPoints(obj[inl], rvec, tvec, K, dist_cv)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img[inl]) ** 2, axis=1))))
    inliers = np.zeros(n, dtype=bool)
    inliers[idx[inl]] = True
    info = {"rms_px": rms, "n_usable": int(idx.size), "n_inliers": int(inl.size)}
    return PoseResult(T, inliers, True, "", name, info)


# --------------------------------------------------------------------------- back-projection (Eq. 1-2)


def backproject_keypoints(
    uv,
    depth,
    K,
    dist=None,
    window: int = 2,
    agg: str = "plane",
    min_valid_fraction: float = 0.3,
    depth_range: tuple[float, float] = (0.05, 10.0),
    edge_tol: float = 0.01,
) -> tuple[np.ndarray, np.ndarray]:
    """3D keypoints in the camera frame from pixels and a depth image (Eq. 1-2).

    The depth at each keypoint comes from the valid depths in a (2 window + 1)^2 pixel window: by default
    (``agg="plane"``) a plane ``z = a + b du + c dv`` fitted to the window pixels within ``edge_tol`` metres of
    the window's median (so a depth edge does not bend it) and evaluated at the keypoint's sub-pixel position;
    or the median (``"median"``), the nearest (``"min"``) or the centre value (``"center"``). A keypoint whose
    window has fewer than ``min_valid_fraction`` valid depths, or that lies outside the image, is marked invalid
    (its point is NaN), never zero-filled. Then ``X = Z x``, ``Y = Z y`` with (x, y) the undistorted normalised
    coordinates, i.e. ``X = Z (u - cx) / fx``, ``Y = Z (v - cy) / fy`` for an ideal camera (Eq. 1-2; the depth
    image must be registered to the colour image, as BOP's are).

    Parameters
    ----------
    uv : (N, 2) pixels (NaN = missing); depth : (H, W) metres along the optical axis, 0 or NaN = none.
    K : (3, 3); dist : distortion of the image the pixels were found in, or None.

    Returns
    -------
    points : (N, 3) metres, NaN where invalid; valid : (N,) bool.
    """
    pts, valid, _, _ = _backproject(_as_uv(uv), depth, as_camera_matrix(K), as_dist(dist), window, agg,
                                    min_valid_fraction, depth_range, edge_tol)
    return pts, valid


@functools.lru_cache(maxsize=8)
def _window(w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A (2w + 1)^2 pixel window, row by row: column offsets du (P,), row offsets dv (P,), and the terms
    (P, 6) 1, du, dv, du^2, du dv, dv^2 of a plane's normal equations (read-only: shared between calls)."""
    offs = np.arange(-w, w + 1)
    dv, du = (a.reshape(-1) for a in np.meshgrid(offs, offs, indexing="ij"))
    terms = np.column_stack([np.ones(du.size), du, dv, du * du, du * dv, dv * dv])
    for a in (du, dv, terms):
        a.flags.writeable = False
    return du, dv, terms


def _backproject(uv, depth, K, dist, window, agg="plane", min_valid_fraction=0.3, depth_range=(0.05, 10.0),
                 edge_tol=0.01):
    """``backproject_keypoints`` on checked inputs (uv (N, 2) from ``_as_uv``, K from ``as_camera_matrix``,
    dist from ``as_dist``), plus each keypoint's depth slope (N,), metres of depth per pixel of shift, and the
    undistorted normalised coordinates (N, 2) of every finite pixel (NaN elsewhere)."""
    D = np.asarray(depth)  # no float64 copy of the whole image: only the windows are read
    if D.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image in metres; got shape {D.shape}")
    if agg not in ("plane", "median", "min", "center"):
        raise ValueError(f"agg must be 'plane', 'median', 'min' or 'center'; got {agg!r}")
    n = uv.shape[0]
    H, W = D.shape
    pts = np.full((n, 3), np.nan)
    slope = np.zeros(n)
    finite = np.isfinite(uv).all(axis=1)
    if not finite.any():
        return pts, np.zeros(n, dtype=bool), slope, np.full((n, 2), np.nan)
    # (clipped first, so a huge coordinate cannot overflow the integer conversion; it stays outside)
    col = np.rint(np.clip(np.where(finite, uv[:, 0], -1.0), -1.0, W)).astype(np.int64)
    row = np.rint(np.clip(np.where(finite, uv[:, 1], -1.0), -1.0, H)).astype(np.int64)
    inside = finite & (col >= 0) & (col < W) & (row >= 0) & (row < H)
    z = np.full(n, np.nan)
    idx = np.flatnonzero(inside)
    if idx.size:
        du, dv, terms = _window(int(window))
        rr = row[idx, None] + dv  # (M, P)
        cc = col[idx, None] + du
        # Window pixels that fall off the image count as invalid, not as the clipped edge value.
        on = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
        patch = D[np.clip(rr, 0, H - 1), np.clip(cc, 0, W - 1)].astype(np.float64)
        with np.errstate(invalid="ignore"):
            good = on & (patch >= depth_range[0]) & (patch <= depth_range[1])  # NaN compares False
        if agg == "center":
            c = du.size // 2
            keep = good[:, c]
            z[idx[keep]] = patch[keep, c]
        else:
            k = good.sum(axis=1)
            keep = (k / du.size >= min_valid_fraction) & (k > 0)
            if keep.any():
                g_, p_, k_ = good[keep], patch[keep], k[keep]
                vals = np.sort(np.where(g_, p_, np.inf), axis=1)
                rows_ = np.arange(k_.size)
                z_k = vals[:, 0] if agg == "min" else 0.5 * (vals[rows_, (k_ - 1) // 2] + vals[rows_, k_ // 2])
                sub = idx[keep]
                frac_uv = uv[sub] - np.column_stack([col[sub], row[sub]])
                z[sub], slope[sub] = _plane_depth(p_, g_, z_k, terms, frac_uv, edge_tol, agg == "plane")
    valid = np.isfinite(z)
    xy = np.full((n, 2), np.nan)  # undistorted normalised coordinates of every finite pixel
    if dist is None:  # Eq. 1-2 directly
        y = (uv[finite, 1] - K[1, 2]) / K[1, 1]
        xy[finite] = np.column_stack([(uv[finite, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0], y])
    else:
        xy[finite] = _undistort(uv[finite], K, dist)
    pts[valid, :2] = xy[valid] * z[valid, None]
    pts[valid, 2] = z[valid]
    return pts, valid, slope, xy


def _plane_depth(patch, good, z_med, terms, frac_uv, edge_tol, use_plane=True):
    """Depth at sub-pixel offsets ``frac_uv`` (M, 2) from a least-squares plane ``z = a + b du + c dv`` over
    each window (M, P), and the plane's slope |grad z| (M,) in metres per pixel (0 where no plane fits).
    ``terms`` (P, 6) are ``_window``'s. ``use_plane=False`` keeps ``z_med`` and only measures the slope."""
    # the pixels within edge_tol of the median, so a depth edge does not bend the plane (NaN compares False)
    w = (good & (np.abs(patch - z_med[:, None]) <= edge_tol)).astype(np.float64)  # (M, P)
    s1, su, sv, suu, suv, svv = (w @ terms).T  # the normal matrix [[s1 su sv] [su suu suv] [sv suv svv]]
    b0, b1, b2 = (np.where(w > 0, patch, 0.0) @ terms[:, :3]).T
    # its adjugate and determinant in closed form (a batched LAPACK solve costs more than these 3 x 3s)
    c00, c01, c02 = suu * svv - suv * suv, suv * sv - su * svv, su * suv - suu * sv
    c11, c12, c22 = s1 * svv - sv * sv, su * sv - s1 * suv, s1 * suu - su * su
    det = s1 * c00 + su * c01 + sv * c02
    out = z_med.copy()
    slope = np.zeros(len(z_med))
    # A plane needs pixels spread in both directions: a well-conditioned normal matrix (det relative to the
    # pixel count cubed).
    ok = (s1 >= 6) & (det > 1e-3 * s1**3)
    if ok.any():
        inv = 1.0 / det[ok]
        b0, b1, b2 = b0[ok], b1[ok], b2[ok]
        a = (c00[ok] * b0 + c01[ok] * b1 + c02[ok] * b2) * inv
        gu = (c01[ok] * b0 + c11[ok] * b1 + c12[ok] * b2) * inv
        gv = (c02[ok] * b0 + c12[ok] * b1 + c22[ok] * b2) * inv
        if use_plane:
            out[ok] = a + gu * frac_uv[ok, 0] + gv * frac_uv[ok, 1]
        slope[ok] = np.hypot(gu, gv)
    return out, slope


# --------------------------------------------------------------------------- spectral outlier rejection


def _pair_sigma(sigma: float, point_sigma, m: int) -> np.ndarray:
    if point_sigma is None:
        return np.full((m, m), float(sigma))
    s = np.asarray(point_sigma, dtype=np.float64).reshape(-1)
    if s.shape[0] != m:
        raise ValueError(f"point_sigma must have one value per point ({m}); got {s.shape[0]}")
    return np.sqrt(sigma**2 + s[:, None] ** 2 + s[None, :] ** 2)


def consistency_affinity(obs, model, sigma: float = 0.01, point_sigma=None) -> np.ndarray:
    """Pairwise rigid-consistency affinity (M, M): ``A_ij = exp(-(|d_obs_ij - d_model_ij| / sigma)^2)``.

    With ``point_sigma`` (M,) (each observed point's own uncertainty, m) the scale of pair (i, j) becomes
    ``sqrt(sigma^2 + point_sigma_i^2 + point_sigma_j^2)``.

    ``d_obs_ij`` is the distance between observed points i and j (M, 3), ``d_model_ij`` between the matching
    model keypoints, both metres. A rigid motion keeps every distance, so correct matches are mutually
    consistent (A near 1) while a wrong point disagrees with almost all others. The diagonal is 0.
    """
    P = np.asarray(obs, dtype=np.float64)
    Q = np.asarray(model, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"obs and model must be matching (M, 3) arrays; got {P.shape} and {Q.shape}")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0 metres; got {sigma}")
    A = np.exp(-(((_pdist(P) - _pdist(Q)) / _pair_sigma(sigma, point_sigma, P.shape[0])) ** 2))
    np.fill_diagonal(A, 0.0)
    return A


def _principal_eigvec(A: np.ndarray) -> np.ndarray:
    """Unit eigenvector (M,) of the largest eigenvalue of a non-negative symmetric matrix (M, M), by
    repeated squaring of ``(A + I) / M`` (spectral radius <= 1, and the shift makes the Perron root the only
    eigenvalue of largest magnitude): 64 power steps in six M x M products, at 20 points a fifth of ``np.linalg.eigh``'s
    cost. Where that has not converged (two nearly equal leading eigenvalues), ``eigh`` decides."""
    m = A.shape[0]
    B = (A + np.eye(m)) * (1.0 / m)
    for _ in range(6):
        B = B @ B
    v = B.sum(axis=1)  # B^64 applied to the all-ones vector, which the positive Perron vector never misses
    norm = math.sqrt(float(v @ v))
    if norm > 0.0:
        v = v / norm
        Av = A @ v
        lam = float(v @ Av)
        r = Av - lam * v
        if math.sqrt(float(r @ r)) <= 1e-9 * max(lam, 1.0):
            return v
    return np.linalg.eigh(A)[1][:, -1]


def _greedy_consistent(order, dd: np.ndarray, gate: np.ndarray, agree: float) -> list[int]:
    """Leordeanu-Hebert style selection: walk candidates in order, keep one that is distance-consistent with
    at least ``agree`` of those already kept (|d_obs - d_model| < gate, (M, M))."""
    C = dd < gate
    m = C.shape[0]
    # Each candidate's agreements as the bits of a Python int, so a count is one AND and a popcount.
    if m <= 62:
        rows = (C.astype(np.int64) @ (np.int64(1) << np.arange(m, dtype=np.int64))).tolist()
    else:
        rows = [int.from_bytes(np.packbits(r, bitorder="little").tobytes(), "little") for r in C]
    kept: list[int] = []
    kept_bits = 0
    for i in np.asarray(order).tolist():
        if not kept or (rows[i] & kept_bits).bit_count() >= agree * len(kept):
            kept.append(int(i))
            kept_bits |= 1 << i
    return kept


def spectral_inliers(
    obs,
    model,
    valid=None,
    sigma: float = 0.005,
    gate: float | None = None,
    agree: float = 0.8,
    method: str = "eigen",
    seed: int = 0,
    point_sigma=None,
) -> np.ndarray:
    """Inlier mask (N,) of 3D keypoint matches that agree with one rigid motion.

    The affinity matrix of ``consistency_affinity`` is clustered either by its principal eigenvector
    (``method="eigen"``, Leordeanu & Hebert 2005: the eigenvector's large entries mark the dominant mutually
    consistent set) or by scikit-learn's ``SpectralClustering(affinity="precomputed")`` into two groups,
    keeping the one with the larger total affinity (``method="sklearn"``). Either way, a greedy pass then keeps
    a point only if its distances to the points kept so far agree with the model's to within ``gate`` metres
    (default twice the pair's sigma) for at least a fraction ``agree`` of them.

    Parameters
    ----------
    obs : (N, 3) observed points (camera frame), NaN where unknown; model : (N, 3) model keypoints.
    valid : (N,) bool or None (finite rows).
    sigma : affinity scale, metres. point_sigma : (N,) extra per-point uncertainty (m) or None.
    """
    return _spectral_sets(obs, model, valid, sigma, gate, agree, method, seed, point_sigma)[0]


def _spectral_sets(obs, model, valid, sigma, gate, agree, method, seed, point_sigma, n_alt: int = 0) -> list:
    """``spectral_inliers``' mask, then up to ``n_alt`` alternative consistent sets: the same greedy pass
    started from each of the next points in the principal eigenvector's order (hypotheses to verify)."""
    P = np.asarray(obs, dtype=np.float64)
    Q = np.asarray(model, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"obs and model must be matching (N, 3) arrays; got {P.shape} and {Q.shape}")
    if method not in ("eigen", "sklearn"):
        raise ValueError(f"method must be 'eigen' or 'sklearn'; got {method!r}")
    n = P.shape[0]
    ok = np.isfinite(P).all(axis=1) & np.isfinite(Q).all(axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool).reshape(-1)
    idx = np.flatnonzero(ok)
    mask = np.zeros(n, dtype=bool)
    if idx.size < 3:
        mask[idx] = True
        return [mask]
    Pv, Qv = P[idx], Q[idx]
    ps = None if point_sigma is None else np.asarray(point_sigma, dtype=np.float64).reshape(-1)[idx]
    S = _pair_sigma(sigma, ps, idx.size)
    gate_m = 2.0 * S if gate is None else S * (float(gate) / sigma)
    dd = np.abs(_pdist(Pv) - _pdist(Qv))  # the same as consistency_affinity, computed once for both uses
    A = np.exp(-((dd / S) ** 2))
    np.fill_diagonal(A, 0.0)
    eig_order = np.argsort(-np.abs(_principal_eigvec(A)), kind="stable")
    if method == "eigen":
        order = eig_order
    else:
        from sklearn.cluster import SpectralClustering

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "graph is not fully connected" is expected when outliers exist
            labels = SpectralClustering(
                n_clusters=2, affinity="precomputed", random_state=seed, assign_labels="discretize"
            ).fit_predict(A + np.eye(len(A)) + 1e-6)
        scores = [A[np.ix_(labels == c, labels == c)].sum() for c in (0, 1)]
        members = np.flatnonzero(labels == int(np.argmax(scores)))
        degree = A[np.ix_(members, members)].sum(axis=1)
        order = members[np.argsort(-degree, kind="stable")]
    kept = _greedy_consistent(order, dd, gate_m, agree)
    mask[idx[kept]] = True
    out = [mask]
    for start in eig_order[1:1 + n_alt]:
        alt = np.zeros(n, dtype=bool)
        alt[idx[_greedy_consistent(np.r_[start, eig_order[eig_order != start]], dd, gate_m, agree)]] = True
        if not any(np.array_equal(alt, m) for m in out):
            out.append(alt)
    return out


# --------------------------------------------------------------------------- Horn


def _horn(P: np.ndarray, Q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``helpers.procrustes.horn`` without its input checks (the caller has made them): the same closed form,
    the top eigenvector of Horn's matrix of the weighted cross-covariance, for the inner loop of ``pose_horn``
    (entries as Python floats: numpy's per-element overhead dominates at this size)."""
    w = w / w.sum()
    p0, q0 = w @ P, w @ Q
    N = horn_quaternion_matrix((P - p0).T @ ((Q - q0) * w[:, None]))
    # cv2's symmetric eigensolver (a fifth of np.linalg.eigh's cost at 4 x 4): descending, vectors as rows
    _, _, evecs = cv2.eigen(N)
    qw, qx, qy, qz = evecs[0].tolist()
    T = np.array([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy), 0.0],
        [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx), 0.0],
        [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy), 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ])
    T[:3, 3] = q0 - T[:3, :3] @ p0
    return T


def refine_rgbd(T_cam_obj, model_pts, xy_norm, z, sigma_xy, sigma_z, iterations: int = 3,
                huber: float = 2.0) -> np.ndarray:
    """Gauss-Newton refinement of a pose against keypoints seen in an RGB-D image.

    Each keypoint k gives three measurements: its undistorted normalised image coordinates ``xy_norm[k]``
    (2,) with std ``sigma_xy[k]`` (px / f) and its depth ``z[k]`` (m) with std ``sigma_z[k]`` (NaN depth or
    infinite std: the keypoint's pixel alone, e.g. a keypoint hidden behind the object's near side). Horn's method
    weighs the back-projected point's error the same in every direction although the depth along the ray is
    far noisier than the pixel across it; this fit gives each measurement its own weight (the maximum-
    likelihood pose under that noise model), with Huber weights at ``huber`` standard deviations so a bad
    keypoint bends it little. Perturbation on the left in the camera frame; (4, 4) result.
    """
    T = np.array(T_cam_obj, dtype=np.float64)
    P = np.asarray(model_pts, dtype=np.float64)
    m = len(P)
    sx = np.asarray(sigma_xy, dtype=np.float64)  # a scalar or (m,): broadcasting takes either
    sx = sx if sx.ndim == 0 else sx.reshape(m)
    sz = np.broadcast_to(np.asarray(sigma_z, dtype=np.float64), (m,))
    has_z = np.isfinite(z) & np.isfinite(sz)
    wz = np.where(has_z, 1.0 / np.where(has_z, sz, 1.0), 0.0)  # 1 / sigma, 0 for no depth
    # Three rows per keypoint, (u, v, depth), each scaled by 1 / its sigma: residual = X * S - obs.
    obs = np.column_stack([xy_norm[:, 0] / sx, xy_norm[:, 1] / sx, np.where(has_z, z, 0.0) * wz])
    S = np.empty((m, 3))
    S[:, 2] = wz
    # d residual / d[omega, tau]: dX/d omega = -[X]x, so a row's gradient g = d residual / dX gives the row
    # (X x g, g); g = (a, 0, -x a / Z) for u, (0, a, -y a / Z) for v, (0, 0, wz) for depth, a = 1 / (Z sx)
    G = np.zeros((m, 3, 3))
    G[:, 2, 2] = wz
    J = np.empty((m, 3, 6))
    J[:, :, 3:] = G  # the depth rows' part never changes; the others are refilled each step
    for _ in range(int(iterations)):
        X = P @ T[:3, :3].T + T[:3, 3]
        Z = X[:, 2]
        if Z.min() <= 1e-6:
            break
        a_ = 1.0 / (Z * sx)
        S[:, 0] = a_
        S[:, 1] = a_
        r = (X * S - obs).reshape(-1)
        G[:, 0, 0] = a_
        G[:, 1, 1] = a_
        G[:, :2, 2] = X[:, :2] * (-a_ / Z)[:, None]
        Xb = X[:, None, :]  # (m, 1, 3) against the (m, 3, 3) gradients
        J[:, :, 0] = Xb[..., 1] * G[..., 2] - Xb[..., 2] * G[..., 1]
        J[:, :, 1] = Xb[..., 2] * G[..., 0] - Xb[..., 0] * G[..., 2]
        J[:, :, 2] = Xb[..., 0] * G[..., 1] - Xb[..., 1] * G[..., 0]
        J[:, :2, 3:] = G[:, :2]
        Jf = J.reshape(-1, 6)
        a = np.abs(r)
        w = np.minimum(1.0, huber / np.maximum(a, 1e-12))  # Huber: 1 within huber sigmas, huber / |r| beyond
        Jw = Jf * w[:, None]
        JtJ = Jw.T @ Jf
        JtJ.flat[::7] += 1e-9
        # (cv2's Cholesky: a quarter of np.linalg.solve's cost at 6 x 6; False when not positive definite)
        solved, delta = cv2.solve(JtJ, -(Jw.T @ r)[:, None], flags=cv2.DECOMP_CHOLESKY)
        d = delta.ravel().tolist()
        if not solved or not math.isfinite(sum(d)):
            break
        dR = cv2.Rodrigues(delta[:3])[0]
        T[:3, :3] = dR @ T[:3, :3]
        T[:3, 3] = dR @ T[:3, 3] + delta[3:, 0]
        if max(abs(d[0]), abs(d[1]), abs(d[2])) < 1e-8 and max(abs(d[3]), abs(d[4]), abs(d[5])) < 1e-9:
            break
    return T


def pose_horn(
    uv,
    depth,
    K,
    model_kp,
    dist=None,
    conf=None,
    reject: str | None = "eigen",
    sigma: float = 0.005,
    refit_threshold: float | None = 0.008,
    refit_floor: float = 0.003,
    px_noise: float = 1.0,
    depth_noise: float = 0.001,
    min_consistent: int = 4,
    min_consistent_fraction: float = 0.2,
    verify_px: float | None = 10.0,
    verify_fraction: float = 0.75,
    verify_min_fraction: float = 0.4,
    verify_alternatives: int = 6,
    window: int = 2,
    min_conf: float = 0.0,
    refine: bool = True,
    seed: int = 0,
) -> PoseResult:
    """The pose by back-projection, outlier rejection and Horn's method (Section III-B, "Orthogonal Procrustes
    analysis based on 3D keypoints").

    Parameters
    ----------
    uv : (N, 2) keypoint pixels (NaN = missing); depth : (H, W) metres registered to the image (0 = none).
    K, dist : the image's camera; model_kp : (N, 3) metres.
    conf : (N,) confidences or None: below ``min_conf`` unused, otherwise Horn's weights.
    reject : "eigen" (principal eigenvector), "sklearn" (SpectralClustering) or None (Horn on every point
        with a depth, the ablation without rejection).
    sigma : affinity scale of ``spectral_inliers``, metres.
    refit_threshold, refit_floor : after the first fit, the points closer to the fitted model than three
        robust standard deviations of the inliers' residuals, clipped to [refit_floor, refit_threshold] metres,
        become the inliers and Horn is run again, up to twice (``refit_threshold=None``: no refit).
    px_noise : expected keypoint error, px. Each 3D keypoint gets an uncertainty
        ``px_noise * hypot(z / fx, depth slope per px)``, which widens its affinity scale and thresholds and
        lowers its Horn weight ``1 / (depth_noise^2 + uncertainty^2)`` (with rejection on; metres).
    min_consistent, min_consistent_fraction : when the consistent set is smaller than this many points or
        than this fraction of the keypoints with a depth, the rejection is rerun with sigma and the per-point
        uncertainties doubled, then quadrupled (keypoints noisier than ``px_noise``).
    verify_px, verify_fraction, verify_min_fraction, verify_alternatives : the fitted pose is checked against
        all usable 2D keypoints (hidden ones included): when fewer than ``verify_fraction`` of them reproject
        within ``verify_px`` px, up to ``verify_alternatives`` other consistent sets (the greedy selection
        started from the next points of the eigenvector) and the first set less one point each are fitted and
        the best-agreeing pose is kept (the first fit before its refits among them). Below
        ``verify_min_fraction`` the result is a failure rather than a wrong pose. ``verify_px=None``: no check.
    refine : after Horn, :func:`refine_rgbd`: every usable keypoint's pixel (std ``px_noise``, or the pixels'
        robust scatter about Horn's pose where larger) and the inliers' depths (std ``hypot(depth_noise,
        px_noise * slope)``), weighted apart, as PnP's LM step refines EPnP.
        Kept only when it moves the pose by less than 5 cm and 20 degrees. False: Horn's closed form alone.

    Returns
    -------
    PoseResult; ``info["rms_m"]`` is the RMS 3D residual of the inliers.
    """
    name = "horn" + (f"+{reject}" if reject else "")
    K = as_camera_matrix(K)
    uv = _as_uv(uv)
    model = _as_model(model_kp)
    n = uv.shape[0]
    if model.shape[0] != n:
        return _fail(n, f"mismatched model: {n} keypoints in the image but {model.shape[0]} on the model", name)
    if reject not in (None, "eigen", "sklearn"):
        raise ValueError(f"reject must be 'eigen', 'sklearn' or None; got {reject!r}")
    use = _usable(uv, model, conf, min_conf)
    if np.count_nonzero(use) < 3:
        return _fail(n, f"fewer than 3 usable keypoints ({int(use.sum())})", name, n_usable=int(use.sum()))
    uv_use = np.where(use[:, None], uv, np.nan)
    dist = as_dist(dist)
    obs, valid, slope, xy_all = _backproject(uv_use, depth, K, dist, window)
    valid &= use
    if not valid.any():
        return _fail(n, "all depths invalid at the keypoints", name, n_usable=int(use.sum()), n_depth=0)
    if np.count_nonzero(valid) < 3:
        return _fail(n, f"fewer than 3 keypoints with a valid depth ({int(valid.sum())})", name,
                     n_usable=int(use.sum()), n_depth=int(valid.sum()))
    w_all = np.ones(n) if conf is None else np.clip(np.nan_to_num(np.asarray(conf, float).reshape(-1)), 1e-6, None)
    # Each 3D keypoint's own uncertainty from a pixel error of px_noise: sideways z px / f, and along the ray
    # the depth slope of the surface under it (a grazing surface turns a pixel into centimetres).
    zz = np.where(valid, obs[:, 2], 0.0)
    s_pt = px_noise * np.hypot(zz / K[0, 0], slope)
    if reject is not None:
        w_all = w_all / (depth_noise**2 + s_pt**2)
        inl = spectral_inliers(obs, model, valid, sigma=sigma, method=reject, seed=seed, point_sigma=s_pt)
        # Too small a consistent set for the points at hand means the keypoints are noisier than px_noise says:
        # widen the scale (twice at most) rather than fit a handful of points.
        for widen in (2.0, 4.0):
            if inl.sum() >= max(min_consistent, int(np.ceil(min_consistent_fraction * valid.sum()))):
                break
            inl = spectral_inliers(obs, model, valid, sigma=widen * sigma, method=reject, seed=seed,
                                   point_sigma=widen * s_pt)
    else:
        inl = valid

    def fit(mask, check_obs=True):
        # (a refit keeps points within millimetres of a rigid fit, so the observed set is as (non-)degenerate
        # as the model's: checking the model is enough there)
        if np.count_nonzero(mask) < 3:
            return None, f"fewer than 3 inliers ({int(mask.sum())})"
        if _degenerate(model[mask]) or (check_obs and _degenerate(obs[mask])):
            return None, "collinear inliers"
        return _horn(model[mask], obs[mask], w_all[mask]), ""

    T, why = fit(inl)
    n_use = int(use.sum())

    def refit(T, inl):
        # the points within an adaptive distance of the fit become the inliers; Horn again (twice at most)
        for _ in range(2):
            res = np.full(n, np.inf)
            res[valid] = np.linalg.norm(model[valid] @ T[:3, :3].T + T[:3, 3] - obs[valid], axis=1)
            # Adaptive: 3 robust standard deviations of the current inliers' residuals, within [floor, ceiling].
            thr = min(max(3.0 * 1.4826 * _median(res[inl]), refit_floor), refit_threshold)
            new = valid & (res < np.sqrt(thr**2 + (3.0 * s_pt) ** 2))
            if np.array_equal(new, inl):
                break
            T_new, _ = fit(new, check_obs=False)
            if T_new is None:
                break
            T, inl = T_new, new
        return T, inl

    T0, inl0 = T, inl
    if T is not None and refit_threshold is not None and reject is not None:
        T, inl = refit(T, inl)
    agree_2d = None
    if verify_px is not None and reject is not None:
        # Check the pose against all the 2D keypoints: a right pose reprojects most of them (hidden ones too)
        # near their detections, a wrong consistent set (hidden keypoints lifted onto the near side that happen
        # to agree) does not. When too few agree, try the other consistent sets and keep the best-verified one.
        dist_cv = np.zeros(5) if dist is None else dist

        def agreement(T_):
            if T_ is None:
                return -1
            P_ = model[use] @ T_[:3, :3].T + T_[:3, 3]
            front = P_[:, 2] > 1e-6
            if not front.any():
                return 0
            pr, _ = cv2.projectPoints(P_[front], np.zeros(3), np.zeros(3), K, dist_cv)  # P_ is in the camera frame
            return int(np.count_nonzero(np.linalg.norm(pr.reshape(-1, 2) - uv[use][front], axis=1) < verify_px))

        agree_2d = agreement(T)
        if agree_2d < verify_fraction * n_use:
            sets = _spectral_sets(obs, model, valid, sigma, None, 0.8, "eigen", seed, s_pt, n_alt=verify_alternatives)
            # ... and the first set less one point each (a single wrong point in it bends the whole fit)
            if inl0.sum() >= 5:
                for i in np.flatnonzero(inl0):
                    loo = inl0.copy()
                    loo[i] = False
                    sets.append(loo)
            cands = [(T0, inl0)] + [(fit(c)[0], c) for c in sets]
            for T_c, c in cands:
                a = agreement(T_c)
                if a > agree_2d:
                    T, inl, agree_2d, why = T_c, c, a, ""
        if T is not None and agree_2d < verify_min_fraction * n_use:
            return _fail(n, f"pose disagrees with the 2D keypoints ({agree_2d} of {n_use} within {verify_px} px)",
                         name, n_usable=n_use, n_depth=int(valid.sum()))
    if T is None:
        return _fail(n, why, name, n_usable=n_use, n_depth=int(valid.sum()))
    if T[2, 3] <= 0:
        return _fail(n, "Horn solution puts the object behind the camera", name)
    refined = False
    if refine and reject is not None and inl.sum() >= 3:
        # every usable keypoint's pixel, the inliers' depths (the others' depth is that of whatever hides them)
        xy = xy_all[use]
        z_use = np.where(inl[use], obs[use, 2], np.nan)
        # the pixels' weight from their scatter about Horn's pose (robust: 1.4826 x the median absolute
        # residual) when that exceeds px_noise: keypoints worse than assumed must not outweigh the depths
        X_h = model[use] @ T[:3, :3].T + T[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            r_px = (X_h[:, :2] / X_h[:, 2:3] - xy) * K[0, 0]
        r_fin = np.abs(r_px[np.isfinite(r_px)])
        s_px = max(px_noise, 1.4826 * _median(r_fin)) if r_fin.size else px_noise
        T_r = refine_rgbd(T, model[use], xy, z_use, s_px / K[0, 0], np.hypot(depth_noise, px_noise * slope[use]))
        # (the geodesic angle without geometry.rotation_error_deg's input checks: both are rotations made here)
        moved_deg = math.degrees(math.acos(min(1.0, max(-1.0, (float((T[:3, :3] * T_r[:3, :3]).sum()) - 1.0) / 2.0))))
        if T_r[2, 3] > 0 and np.linalg.norm(T_r[:3, 3] - T[:3, 3]) < 0.05 and moved_deg < 20.0:
            T, refined = T_r, True
    E = model[inl] @ T[:3, :3].T + T[:3, 3] - obs[inl]
    rms = math.sqrt(float((E * E).sum()) / E.shape[0])
    info = {"rms_m": rms, "n_usable": n_use, "n_depth": int(valid.sum()), "n_inliers": int(inl.sum()),
            "refined": refined}
    if agree_2d is not None:
        info["n_agree_2d"] = agree_2d
    return PoseResult(T, inl.copy(), True, "", name, info)


# --------------------------------------------------------------------------- ICP


@dataclass
class IcpResult:
    """ICP outcome: ``T_cam_obj`` (the input pose where it failed), ``cost`` (mean squared distance, m^2, of
    the last iteration), ``n_points`` scene points used, ``ok``, ``reason``."""

    T_cam_obj: np.ndarray
    cost: float
    n_points: int
    ok: bool
    reason: str = ""


def surface_points(mesh, n: int = 2000, seed: int = 0) -> np.ndarray:
    """(n, 3) points spread over a trimesh mesh's surface (metres, object frame), reproducibly."""
    import trimesh

    pts, _ = trimesh.sample.sample_surface(mesh, int(n), seed=int(seed))
    return np.asarray(pts, dtype=np.float64)


def depth_points_near(depth, K, T_cam_obj, model_points, dist=None, margin_px: int = 8, max_dist: float = 0.02,
                      stride: int = 2, max_points: int = 2000) -> np.ndarray:
    """Back-projected depth pixels (M, 3), camera frame, within ``max_dist`` metres of the posed model.

    Pixels come from the model's projected bounding box grown by ``margin_px`` (every ``stride``-th pixel);
    this is "the object's neighbourhood" ICP aligns to. At most ``max_points`` are kept (evenly strided).
    """
    from scipy.spatial import cKDTree

    K = as_camera_matrix(K)
    D = np.asarray(depth)
    Pm = transform_points(as_transform(T_cam_obj, "T_cam_obj"), model_points)
    Pm = Pm[Pm[:, 2] > 1e-3]
    if Pm.shape[0] == 0:
        return np.zeros((0, 3))
    uvm = Pm[:, :2] / Pm[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    H, W = D.shape
    u0, v0 = np.clip(np.floor(uvm.min(axis=0)) - margin_px, 0, [W - 1, H - 1]).astype(int)
    u1, v1 = np.clip(np.ceil(uvm.max(axis=0)) + margin_px, 0, [W - 1, H - 1]).astype(int)
    vv, uu = np.mgrid[v0:v1 + 1:stride, u0:u1 + 1:stride]
    z = D[vv, uu].reshape(-1).astype(np.float64)
    # Depths outside the posed model's depth range (+- max_dist) cannot be near it: drop them before the
    # (iterative, costly) undistortion.
    with np.errstate(invalid="ignore"):
        good = (z > max(Pm[:, 2].min() - max_dist, 1e-6)) & (z < Pm[:, 2].max() + max_dist)
    if not np.any(good):
        return np.zeros((0, 3))
    uv = np.column_stack([uu.reshape(-1)[good], vv.reshape(-1)[good]]).astype(np.float64)
    xy = undistort_pixels(uv, K, as_dist(dist))
    P = np.column_stack([xy * z[good, None], z[good]])
    d, _ = cKDTree(Pm).query(P, distance_upper_bound=max_dist)
    P = P[np.isfinite(d)]
    step = int(np.ceil(P.shape[0] / max_points)) if P.shape[0] > max_points else 1
    return P[::step]


def refine_icp(T_cam_obj, model_points, scene_points, max_dist=(0.02, 0.01, 0.005), max_iterations: int = 30,
               threshold: float = 1e-7, min_points: int = 30) -> IcpResult:
    """Refine ``T_cam_obj`` by ICP (``trimesh.registration.icp``) of the scene points to the model points.

    The scene points (M, 3, camera frame; e.g. from ``depth_points_near``) are the partial view, so they are
    registered onto the full model (every scene point has a true match on the model, not vice versa).
    trimesh's ICP has no outlier rejection of its own, so it runs in stages: before each stage the scene
    points farther than that stage's ``max_dist`` (metres; a float or a decreasing sequence) from the posed
    model are dropped, which sheds the table under the object and the clutter around it coarse to fine.
    ``max_iterations`` is shared among the stages. Rotation and translation only (no scale, no reflection).
    """
    import trimesh
    from scipy.spatial import cKDTree

    T = as_transform(T_cam_obj, "T_cam_obj")
    M = np.asarray(model_points, dtype=np.float64)
    S_all = np.asarray(scene_points, dtype=np.float64).reshape(-1, 3)
    stages = [float(max_dist)] if np.isscalar(max_dist) else [float(d) for d in max_dist]
    if S_all.shape[0] < min_points:
        return IcpResult(T, float("nan"), int(S_all.shape[0]), False,
                         f"only {S_all.shape[0]} scene points near the object")
    n_it = max(1, int(max_iterations) // len(stages))
    cost, n_used = float("nan"), 0
    tree = cKDTree(M)  # the model in its own frame: built once, queried with the scene moved into it
    for md in stages:
        T_inv = invert_T(T)
        d, _ = tree.query(S_all @ T_inv[:3, :3].T + T_inv[:3, 3], distance_upper_bound=md)
        S = S_all[np.isfinite(d)]
        if S.shape[0] < min_points:
            if n_used == 0:
                return IcpResult(T, float("nan"), int(S.shape[0]), False,
                                 f"only {S.shape[0]} scene points within {md} m of the posed model")
            break
        try:
            T_obj_cam, _, cost = trimesh.registration.icp(
                S, M, initial=invert_T(T), threshold=threshold, max_iterations=n_it,
                reflection=False, translation=True, scale=False,
            )
            T = invert_T(np.asarray(T_obj_cam, dtype=np.float64))
        except (ValueError, np.linalg.LinAlgError) as e:
            return IcpResult(as_transform(T_cam_obj), float("nan"), int(S.shape[0]), False, f"ICP failed: {e}")
        n_used = int(S.shape[0])
    return IcpResult(T, float(cost), n_used, True, "")


# --------------------------------------------------------------------------- colour: the turn about the long axis


@dataclass
class ColouredSurface:
    """Points spread over a coloured mesh, for :func:`refine_roll_colour`.

    ``points`` (N, 3) metres and ``normals`` (N, 3) unit, object frame; ``colours`` (N, 3) RGB 0-255;
    ``centroid`` (3,); ``axis`` (3,) unit: the longest principal axis, the turn that depth and keypoints leave
    least determined on an elongated, roughly round object.
    """

    points: np.ndarray
    normals: np.ndarray
    colours: np.ndarray
    centroid: np.ndarray
    axis: np.ndarray


def coloured_surface(mesh, n: int = 3000, seed: int = 0) -> ColouredSurface:
    """Sample ``n`` points of a trimesh mesh with vertex, face or texture colours (:class:`ColouredSurface`).

    Raises ValueError when the mesh carries no colours, or one colour only (nothing to align).
    """
    import trimesh

    vis = mesh.visual
    if vis.kind == "texture":
        vis = vis.to_color()
    if vis.kind == "vertex":
        face_rgb = np.asarray(vis.vertex_colors, dtype=np.float64)[:, :3][mesh.faces].mean(axis=1)
    elif vis.kind == "face":
        face_rgb = np.asarray(vis.face_colors, dtype=np.float64)[:, :3]
    else:
        raise ValueError("the mesh has no vertex, face or texture colours: the colour refinement needs them")
    pts, face = trimesh.sample.sample_surface(mesh, int(n), seed=int(seed))
    colours = face_rgb[face]
    if np.ptp(colours, axis=0).max() < 1.0:
        raise ValueError("the mesh has one colour only: the colour refinement has nothing to align")
    pts = np.asarray(pts, dtype=np.float64)
    centroid = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centroid, full_matrices=False)
    return ColouredSurface(pts, np.asarray(mesh.face_normals, dtype=np.float64)[face], colours, centroid, vt[0])


@dataclass
class ColourResult:
    """Outcome of :func:`refine_roll_colour`: the pose (the input where ``ok`` is False), the turn chosen
    (degrees), the colour agreement there and at the input (mean per-channel correlation, -1..1), and the number
    of model points seen at the input pose."""

    T_cam_obj: np.ndarray
    angle_deg: float
    score: float
    score_before: float
    n_points: int
    ok: bool
    reason: str = ""


def _axis_turns(T, surface: ColouredSurface, angles: np.ndarray) -> np.ndarray:
    """Poses (A, 4, 4): ``T`` turned about the surface's axis through its centroid by each angle (radians)."""
    k = surface.axis / np.linalg.norm(surface.axis)
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    R = np.eye(3) + s * Kx + (1 - c) * (Kx @ Kx)  # Rodrigues, (A, 3, 3)
    out = np.repeat(T[None], len(angles), axis=0)
    out[:, :3, :3] = T[:3, :3] @ R
    out[:, :3, 3] = (T[:3, :3] @ (surface.centroid - R @ surface.centroid)[..., None])[..., 0] + T[:3, 3]
    return out


def _colour_scores(poses: np.ndarray, surface: ColouredSurface, image: np.ndarray, depth, K, dist,
                   depth_tol: float, min_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Per pose: mean over R, G, B of the correlation between the model's colours and the image's at the model
    points the camera sees (facing it; where a depth image is given, at the measured depth within
    ``depth_tol``). Returns (scores (A,), counts (A,)); a pose with fewer than ``min_points`` seen scores -1."""
    A, N = poses.shape[0], surface.points.shape[0]
    Rt = poses[:, :3, :3].transpose(0, 2, 1)
    P = surface.points @ Rt + poses[:, None, :3, 3]  # (A, N, 3); batched matmul, 10x faster than einsum here
    n = surface.normals @ Rt
    seen = ((n * P).sum(axis=2) < 0) & (P[..., 2] > 1e-3)
    uv = np.full((A * N, 2), -1.0)
    flat = seen.reshape(-1)
    uv[flat] = project_points(P.reshape(-1, 3)[flat], K, dist)
    H, W = image.shape[:2]
    u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    flat &= (u >= 0) & (u < W) & (v >= 0) & (v < H)
    u, v = np.where(flat, u, 0), np.where(flat, v, 0)
    if depth is not None:
        z = np.asarray(depth, dtype=np.float64)[v, u]
        flat &= np.abs(z - P.reshape(-1, 3)[:, 2]) < depth_tol
    seen = flat.reshape(A, N)
    w = seen[..., None].astype(np.float64)
    cnt = w.sum(axis=1)  # (A, 1)
    img = np.asarray(image, dtype=np.float64)[v, u].reshape(A, N, 3)
    a = (img - (img * w).sum(1, keepdims=True) / np.maximum(cnt, 1)[:, None]) * w
    b = (surface.colours[None] - (surface.colours[None] * w).sum(1, keepdims=True) / np.maximum(cnt, 1)[:, None]) * w
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (a * b).sum(1) / np.sqrt((a * a).sum(1) * (b * b).sum(1))
    score = np.nan_to_num(r, nan=0.0).mean(axis=1)
    counts = cnt[:, 0].astype(int)
    score[counts < min_points] = -1.0
    return score, counts


def refine_roll_colour(T_cam_obj, surface: ColouredSurface, image, K, depth=None, dist=None, span_deg: float = 45.0,
                       step_deg: float = 1.5, prior_deg: float = 10.0, prior_weight: float = 0.02,
                       depth_tol: float = 0.008, min_points: int = 50) -> ColourResult:
    """Turn the pose about the object's long axis to where the model's colours match the image best.

    On an elongated, nearly round object (a tool, a bottle) neither the depth image nor a few keypoints
    a few pixels off pin the turn about the long axis; its printed pattern does. Candidates every ``step_deg``
    within +-``span_deg`` of the input are scored by :func:`_colour_scores` (the image (H, W, 3) RGB uint8,
    ``depth`` (H, W) metres or None, ``K``, ``dist``); the chosen turn maximises the score minus
    ``prior_weight`` * (angle / ``prior_deg``)^2, which keeps the input where the colours hardly tell the
    turns apart. Follow it by ICP (the turn is about the sampled centroid, not the depth's best fit).

    It needs a printed, many-coloured object whose mesh colours match the camera's: on LM-O's real frames
    (single-coloured objects, scanned vertex colours, other objects in front, depth in one frame only) the
    agreement is weak (correlations 0.1-0.3, not peaked at the true pose) and a 20 degree start is not undone.
    """
    T = as_transform(T_cam_obj, "T_cam_obj")
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        return ColourResult(T, 0.0, float("nan"), float("nan"), 0, False,
                            f"the image must be (H, W, 3) RGB; got shape {img.shape}")
    if step_deg <= 0 or span_deg < 0:
        raise ValueError(f"step_deg must be > 0 and span_deg >= 0; got {step_deg}, {span_deg}")
    n_side = int(np.floor(span_deg / step_deg + 1e-9))
    angles = np.deg2rad(np.arange(-n_side, n_side + 1) * step_deg)
    K = as_camera_matrix(K)
    dist = as_dist(dist)
    scores, counts = _colour_scores(_axis_turns(T, surface, angles), surface, img, depth, K, dist, depth_tol,
                                    min_points)
    i0 = n_side
    if counts[i0] < min_points:
        return ColourResult(T, 0.0, float("nan"), float("nan"), int(counts[i0]), False,
                            f"only {counts[i0]} model points seen at the input pose (need {min_points})")
    best = int(np.argmax(scores - prior_weight * (np.rad2deg(angles) / prior_deg) ** 2))
    T_best = _axis_turns(T, surface, angles[best:best + 1])[0]
    return ColourResult(T_best, float(np.rad2deg(angles[best])), float(scores[best]), float(scores[i0]),
                        int(counts[i0]), True)


# --------------------------------------------------------------------------- one frame, both routes


def estimate_pose(uv, K, model_kp, method: str = "pnp", depth=None, dist=None, conf=None, icp: bool = False,
                  model_points=None, reject: str | None = "eigen", seed: int = 0, colour: ColouredSurface | None = None,
                  image=None, **kwargs) -> PoseResult:
    """One frame: ``method`` "pnp" or "horn" (needs ``depth``), optionally + ICP (needs depth and
    ``model_points`` (M, 3), object frame). ICP's outcome is in ``info["icp"]``; a failed ICP keeps the pose.
    With ``colour`` (a :class:`ColouredSurface`) and ``image`` (H, W, 3) RGB, the pose is then turned about the
    long axis by :func:`refine_roll_colour` (``info["colour"]``) and, with ``icp``, ICP runs once more.
    ``info["time_s"]`` is the solver's time, ``info["icp_time_s"]`` ICP's and the colour step's."""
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
    if colour is not None and image is None:
        raise ValueError("colour refinement needs the image")
    t1 = time.perf_counter()

    def run_icp(key):
        r = refine_icp(res.T_cam_obj, model_points, depth_points_near(depth, K, res.T_cam_obj, model_points, dist))
        res.info[key] = {"ok": r.ok, "reason": r.reason, "cost": r.cost, "n_points": r.n_points}
        if r.ok:
            res.T_cam_obj = r.T_cam_obj
        return r.ok

    if icp and run_icp("icp"):
        res.method += "+icp"
    if colour is not None:
        c = refine_roll_colour(res.T_cam_obj, colour, image, K, depth, dist)
        res.info["colour"] = {"ok": c.ok, "reason": c.reason, "angle_deg": c.angle_deg, "score": c.score,
                              "score_before": c.score_before}
        if c.ok:
            res.T_cam_obj = c.T_cam_obj
            res.method += "+colour"
            if icp:
                run_icp("icp_after_colour")
    if icp or colour is not None:
        res.info["icp_time_s"] = time.perf_counter() - t1
    return res


# --------------------------------------------------------------------------- controlled perturbations


def perturb_keypoints(uv, rng: np.random.Generator, noise_px: float = 0.0, outlier_fraction: float = 0.0,
                      missing_fraction: float = 0.0, image_size=(640, 480), outlier_px: tuple = (15.0, 80.0)):
    """Corrupt keypoints (N, 2) for the controlled experiments.

    Gaussian noise of ``noise_px`` px (per axis) on every keypoint; a fraction ``outlier_fraction`` moved by a
    random offset of ``outlier_px`` (min, max) px (a wrong heatmap peak, kept inside the image); a fraction
    ``missing_fraction`` set to NaN (a keypoint the detector did not report). Returns (uv (N, 2), outlier mask,
    missing mask).
    """
    uv = _as_uv(uv).copy()
    n = uv.shape[0]
    uv += rng.normal(scale=noise_px, size=uv.shape) if noise_px > 0 else 0.0
    perm = rng.permutation(n)
    n_out = int(round(outlier_fraction * n))
    n_miss = int(round(missing_fraction * n))
    out = np.zeros(n, dtype=bool)
    miss = np.zeros(n, dtype=bool)
    out[perm[:n_out]] = True
    miss[perm[n_out:n_out + n_miss]] = True
    if n_out:
        ang = rng.uniform(0, 2 * np.pi, n_out)
        r = rng.uniform(*outlier_px, n_out)
        uv[out] += np.column_stack([np.cos(ang), np.sin(ang)]) * r[:, None]
        uv[out] = np.clip(uv[out], 0, np.asarray(image_size, dtype=float) - 1)
    uv[miss] = np.nan
    return uv, out, miss


def add_occluder(depth, uv, fraction: float, rng: np.random.Generator, gap: float = 0.08, radius_px: int = 6):
    """Put a thin occluder ``gap`` metres in front of a fraction of the keypoints in a depth image copy.

    Each chosen keypoint gets a disc of ``radius_px`` px at ``gap`` in front of the nearest surface under it: the ray
    through it now hits something in front of the object (a hand, a cable), the case where back-projection
    yields a wrong 3D keypoint even though the 2D keypoint is right. Returns (depth copy, occluded mask (N,)).
    """
    D = np.asarray(depth, dtype=np.float32).copy()
    uv = _as_uv(uv)
    n = uv.shape[0]
    cand = np.flatnonzero(np.all(np.isfinite(uv), axis=1))
    k = int(round(fraction * n))
    chosen = rng.permutation(cand)[: min(k, cand.size)]
    occ = np.zeros(n, dtype=bool)
    H, W = D.shape
    yy, xx = np.mgrid[-radius_px:radius_px + 1, -radius_px:radius_px + 1]
    disc = yy ** 2 + xx ** 2 <= radius_px ** 2
    for i in chosen:
        c, r = int(round(uv[i, 0])), int(round(uv[i, 1]))
        rs, cs = r + yy[disc], c + xx[disc]
        keep = (rs >= 0) & (rs < H) & (cs >= 0) & (cs < W)
        rs, cs = rs[keep], cs[keep]
        if rs.size == 0:
            continue
        local = D[rs, cs]
        local = local[local > 0]
        z0 = float(local.min()) if local.size else 1.0
        D[rs, cs] = max(z0 - gap, 0.05)
        occ[i] = True
    return D, occ


def estimate_scene(scene, keypoints: dict, model_kp, method: str = "pnp", icp: bool = False, model_points=None,
                   reject: str | None = "eigen", obj_id: int = 1, seed: int = 0, frame_ids=None,
                   colour: ColouredSurface | None = None, **kwargs) -> dict[int, PoseResult]:
    """``estimate_pose`` on every frame of a ``helpers.io.BopScene`` (with ``colour``, each frame's image is read
    for the colour refinement).

    ``keypoints``: {frame id: rows} as ``keypoint_rows`` / ``noisy_gt_keypoints`` give. Returns {frame id:
    PoseResult} for every frame, failures included (a frame without keypoints fails with that reason).
    """
    model = _as_model(model_kp)
    out = {}
    for fid in scene.frame_ids if frame_ids is None else frame_ids:
        kp, conf = _frame_keypoints(keypoints.get(fid), obj_id)
        if kp is None:
            out[fid] = _fail(len(model), "no keypoints for this frame", method)
            continue
        cam = scene.cameras[fid]
        need_depth = method == "horn" or icp
        depth = scene.depth(fid) if need_depth and scene.has_depth(fid) else None
        image = scene.rgb(fid) if colour is not None else None
        out[fid] = estimate_pose(kp[:, :2], cam.K, model, method, depth, cam.dist, conf, icp and depth is not None,
                                 model_points, reject=reject, seed=seed + int(fid), colour=colour, image=image,
                                 **kwargs)
    return out


#: Solvers of the controlled experiments by name: (method, reject).
SOLVERS: dict[str, tuple[str, str | None]] = {
    "pnp": ("pnp", None),
    "horn": ("horn", None),
    "horn+spectral": ("horn", "eigen"),
    "horn+sklearn": ("horn", "sklearn"),
}


def scene_frames(scene, frame_ids=None, obj_id: int = 1) -> list[dict]:
    """Frames of a labelled scene for the controlled experiments: dicts with fid, uv (K, 2) exact keypoint
    labels, visible (K,), depth (H, W) m, K, dist and T_gt (4, 4)."""
    if scene.kpts is None or scene.gt is None:
        raise FileNotFoundError(f"{scene.root} needs scene_kpts.json and scene_gt.json")
    out = []
    for fid in scene.frame_ids if frame_ids is None else frame_ids:
        rows = [r for r in scene.kpts.get(fid, []) if r["obj_id"] == obj_id]
        gts = [x for x in scene.gt.get(fid, []) if x.obj_id == obj_id]
        if not rows or not gts or not scene.has_depth(fid):
            continue
        cam = scene.cameras[fid]
        kp = np.asarray(rows[0]["keypoints"], dtype=np.float64)
        out.append({"fid": fid, "uv": kp[:, :2], "visible": kp[:, 2] > 0, "depth": scene.depth(fid), "K": cam.K,
                    "dist": cam.dist, "T_gt": gts[0].T_cam_obj})
    return out


def controlled_trials(frames: list[dict], model_kp, rng: np.random.Generator, n_trials: int,
                      noise_px: float = 0.0, outlier_fraction: float = 0.0, missing_fraction: float = 0.0,
                      occluder_fraction: float = 0.0, solvers=("pnp", "horn", "horn+spectral"), icp: bool = False,
                      model_points=None) -> dict[str, list]:
    """Run the solvers on ``n_trials`` corrupted copies of ``frames`` (cycled; see ``scene_frames``).

    Each trial corrupts one frame once (``perturb_keypoints`` then ``add_occluder``) and gives every solver the
    same input. Returns {solver name: [T_cam_obj or None per trial]} (with ``icp``, also "<name>+icp": the
    same solve refined by ICP, None where the solve failed) and "T_gt": the trials' ground truth.
    """
    out: dict[str, list] = {name: [] for name in solvers}
    if icp:
        out.update({f"{name}+icp": [] for name in solvers})
    out["T_gt"] = []
    model = _as_model(model_kp)
    for i in range(int(n_trials)):
        f = frames[i % len(frames)]
        H, W = f["depth"].shape
        uv, _, _ = perturb_keypoints(f["uv"], rng, noise_px, outlier_fraction, missing_fraction, (W, H))
        depth = f["depth"]
        if occluder_fraction > 0:
            depth, _ = add_occluder(depth, uv, occluder_fraction, rng)
        out["T_gt"].append(f["T_gt"])
        for name in solvers:
            method, reject = SOLVERS[name]
            res = estimate_pose(uv, f["K"], model, method, depth, f["dist"], reject=reject, seed=i)
            out[name].append(res.T_cam_obj)
            if icp:
                T = None
                if res.ok:
                    r = refine_icp(res.T_cam_obj, model_points,
                                   depth_points_near(depth, f["K"], res.T_cam_obj, model_points, f["dist"]))
                    T = r.T_cam_obj
                out[f"{name}+icp"].append(T)
    return out


# --------------------------------------------------------------------------- BOP19 results CSV


def write_bop_results(path, rows, overwrite: bool = False) -> Path:
    """Write a BOP19 results CSV ``scene_id,im_id,obj_id,score,R,t,time`` (R row-major, t in mm, time s).

    ``rows``: iterable of dicts with scene_id, im_id, obj_id, score, T_cam_obj (4, 4, metres), time (s; the
    BOP toolkit wants the same time for every estimate of one image, -1 if unknown). Frames without a pose are
    simply absent, as BOP expects; the evaluator counts them as failures.
    """
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for r in rows:
        T = as_transform(r["T_cam_obj"], f"T_cam_obj of image {r['im_id']}")
        R_list = " ".join(f"{x:.8f}" for x in T[:3, :3].reshape(-1))
        t = " ".join(f"{x:.4f}" for x in T[:3, 3] * bio.MM_PER_M)
        lines.append(f"{int(r['scene_id'])},{int(r['im_id'])},{int(r['obj_id'])},{float(r['score']):.6f},"
                     f"{R_list},{t},{float(r.get('time', -1.0)):.6f}")
    return bio.atomic_write_text(path, "\n".join(lines) + "\n", overwrite)


# --------------------------------------------------------------------------- command line


def _frame_keypoints(rows, obj_id: int):
    for r in rows or []:
        if int(r["obj_id"]) == obj_id:
            kp = np.asarray(r["keypoints"], dtype=np.float64)
            conf = r.get("confidence")
            return kp, (None if conf is None else np.asarray(conf, dtype=np.float64).reshape(-1))
    return None, None


def _load_predictions(args, scene) -> dict:
    """frame id -> list of keypoint rows (scene_kpts format, optional "confidence")."""
    if args.keypoints_from is not None:
        return bio.read_scene_kpts(args.keypoints_from)
    if args.checkpoint is not None:
        try:
            from ..networks.training import predict_scene  # lazy: the networks are optional for this module
        except ImportError as e:
            raise ValueError(f"the predict stage is not built yet (helpers.training.predict_scene: {e}); "
                             "use --keypoints-from PREDICTIONS.json or --gt-keypoints-noise PX") from None
        return keypoint_rows(predict_scene(scene.root, args.checkpoint))
    return noisy_gt_keypoints(scene, args.gt_keypoints_noise, np.random.default_rng(args.seed))


def keypoint_rows(predictions) -> dict:
    """Predicted keypoints in one layout: {frame id: [{"obj_id", "keypoints" (K, 3), "confidence" (K,)}]}.

    Accepts a scene_kpts.json path, its parsed form, or ``helpers.training.predict_scene``'s
    {frame id: {"obj_id", "keypoints" (K, 3) as u, v, confidence, ...}}.
    """
    if isinstance(predictions, (str, Path)):
        return bio.read_scene_kpts(predictions)
    out = {}
    for fid, v in predictions.items():
        if isinstance(v, dict):
            kp = np.asarray(v["keypoints"], dtype=np.float64)
            conf = v.get("confidence", kp[:, 2] if kp.shape[1] > 2 else None)
            v = [{"obj_id": int(v.get("obj_id", 1)), "keypoints": kp, "confidence": conf}]
        out[int(fid)] = v
    return out


def noisy_gt_keypoints(scene, noise_px: float, rng: np.random.Generator) -> dict:
    """The scene's exact keypoint labels (scene_kpts.json) plus Gaussian pixel noise of ``noise_px`` per axis,
    in the layout of ``keypoint_rows`` (no confidences): a controlled stand-in for the networks."""
    if scene.kpts is None:
        raise FileNotFoundError(f"{scene.root / 'scene_kpts.json'} does not exist: GT keypoints need it")
    out = {}
    for fid, rows in scene.kpts.items():
        new = []
        for r in rows:
            kp = np.asarray(r["keypoints"], dtype=np.float64).copy()
            kp[:, :2] += rng.normal(scale=noise_px, size=(kp.shape[0], 2))
            new.append({"obj_id": r["obj_id"], "keypoints": kp})
        out[fid] = new
    return out


def _scene_id(scene_root: Path, given: int | None) -> int:
    if given is not None:
        return int(given)
    try:
        return int(scene_root.name)
    except ValueError:
        return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m helpers estimate",
                                description="Object poses from 2D keypoints (PnP-RANSAC or Horn) -> BOP19 CSV.")
    p.add_argument("scene", type=Path, help="BOP scene folder (rgb/, depth/, scene_camera.json)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", type=Path, help="trained networks (folder or file): run helpers.training")
    src.add_argument("--keypoints-from", type=Path, help="predicted keypoints, scene_kpts.json format")
    src.add_argument("--gt-keypoints-noise", type=float, metavar="PX",
                     help="controlled run: the scene's own scene_kpts.json plus Gaussian noise of PX pixels")
    p.add_argument("--keypoints", type=Path, default=None,
                   help="3D model keypoints (default data_samples/models/obj_<id>_keypoints.json)")
    p.add_argument("--mesh", type=Path, default=None, help="model mesh for --icp (default data_samples/models)")
    p.add_argument("--method", choices=("pnp", "horn", "both"), default="pnp")
    p.add_argument("--reject", choices=("eigen", "sklearn", "none"), default="eigen",
                   help="Horn's outlier rejection (default: principal eigenvector)")
    p.add_argument("--icp", action="store_true", help="refine each pose by ICP on the depth image")
    p.add_argument("--colour", action="store_true",
                   help="then turn each pose about the object's long axis to match the mesh's colours to the image "
                   "(needs a coloured --mesh; with --icp, ICP runs again after it)")
    p.add_argument("--obj-id", type=int, default=1)
    p.add_argument("--scene-id", type=int, default=None, help="BOP scene id in the CSV (default: folder name or 0)")
    p.add_argument("--min-conf", type=float, default=0.0, help="ignore keypoints with a lower confidence")
    p.add_argument("--px-noise", type=float, default=1.0,
                   help="Horn: the keypoints' expected pixel error, sets the rejection's per-point scale")
    p.add_argument("--ransac-px", type=float, default=6.0, help="PnP: RANSAC inlier threshold, px")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="results CSV (with --method both: _pnp/_horn suffixes)")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)

    scene = bio.BopScene(args.scene)
    kp_path = args.keypoints or DATA_SAMPLES / "models" / f"obj_{args.obj_id:06d}_keypoints.json"
    model_kp = bio.read_keypoints(kp_path, obj_id=args.obj_id).points
    model_points, colour = None, None
    if args.icp or args.colour:
        mesh_path = args.mesh or DATA_SAMPLES / "models" / f"obj_{args.obj_id:06d}.ply"
        mesh = bio.read_mesh(mesh_path)
        model_points = surface_points(mesh, 3000, seed=args.seed) if args.icp else None
        if args.colour:
            try:
                colour = coloured_surface(mesh, seed=args.seed)
            except ValueError as e:
                raise ValueError(f"{mesh_path}: {e}") from None
    methods = ["pnp", "horn"] if args.method == "both" else [args.method]
    outs = {m: (args.out.with_name(f"{args.out.stem}_{m}{args.out.suffix}") if len(methods) > 1 else args.out)
            for m in methods}
    for o in outs.values():
        if o.exists() and not args.overwrite:
            raise FileExistsError(f"{o} exists; pass --overwrite to replace it")
    preds = _load_predictions(args, scene)
    scene_id = _scene_id(scene.root, args.scene_id)
    reject = None if args.reject == "none" else args.reject
    for m in methods:
        kw = {"px_noise": args.px_noise} if m == "horn" else {"reprojection_error": args.ransac_px}
        results = estimate_scene(scene, preds, model_kp, m, icp=args.icp, model_points=model_points, reject=reject,
                                 obj_id=args.obj_id, seed=args.seed, min_conf=args.min_conf, colour=colour, **kw)
        rows = [{"scene_id": scene_id, "im_id": fid, "obj_id": args.obj_id, "score": r.n_inliers / len(model_kp),
                 "T_cam_obj": r.T_cam_obj, "time": r.info.get("time_s", -1.0) + r.info.get("icp_time_s", 0.0)}
                for fid, r in results.items() if r.ok]
        path = write_bop_results(outs[m], rows, overwrite=args.overwrite)
        print(f"{m}: {len(rows)}/{len(results)} frames with a pose -> {path}")
        reasons: dict[str, int] = {}
        for r in results.values():
            if not r.ok:
                reasons[r.reason] = reasons.get(r.reason, 0) + 1
        if reasons:
            print(f"  {sum(reasons.values())} failures: " + "; ".join(f"{c} x {r}" for r, c in sorted(reasons.items())))
    return 0
