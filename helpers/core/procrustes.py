"""Absolute orientation: the rigid transform between two matched point sets (B. K. P. Horn, "Closed-form
solution of absolute orientation using unit quaternions", J. Opt. Soc. Am. A 4(4), 1987).

``horn(P, Q)`` returns ``T`` (4, 4) minimising ``sum_i w_i |Q_i - T @ P_i|^2``: with P the model keypoints in the
object frame and Q the same keypoints measured in the marker (or camera) frame, ``T`` is ``T_marker_obj``
(or ``T_cam_obj``).
"""

from __future__ import annotations

import numpy as np

from .geometry import R_from_quat, as_points, make_T

__all__ = ["horn", "horn_quaternion_matrix", "kabsch", "rms_residual"]

COLLINEAR_TOL = 1e-9


def _weights(weights, n: int) -> np.ndarray:
    if weights is None:
        return np.full(n, 1.0 / n)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (n,):
        raise ValueError(f"weights must have one value per point ({n}); got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be finite, >= 0 and not all zero")
    return w / w.sum()


def _check_pair(P, Q, weights):
    P = as_points(P, "P")
    Q = as_points(Q, "Q")
    if P.shape != Q.shape:
        raise ValueError(f"P and Q must have the same shape; got {P.shape} and {Q.shape}")
    if P.shape[0] < 3:
        raise ValueError(f"at least 3 point pairs are needed for a rigid transform; got {P.shape[0]}")
    w = _weights(weights, P.shape[0])
    active = w > 0
    if active.sum() < 3:
        raise ValueError(f"at least 3 points need a positive weight; got {int(active.sum())}")
    for name, X in (("P", P), ("Q", Q)):
        Xc = X[active] - X[active].mean(axis=0)
        s = np.linalg.svd(Xc, compute_uv=False)
        if s[0] <= 0 or s[1] / s[0] < 1e-6 or s[1] < COLLINEAR_TOL:
            raise ValueError(f"{name} is (near-)collinear: singular values {np.round(s, 9).tolist()}; "
                             "a rotation about that line is undetermined")
    return P, Q, w


def horn_quaternion_matrix(S: np.ndarray) -> np.ndarray:
    """Horn's symmetric 4x4 matrix N (1987, Section 4.A) of the cross-covariance ``S = sum_i w_i p_i q_i^T``
    of the centred points, ``S[a, b] = S_ab`` (a, b in x, y, z).

    Its eigenvector of the largest eigenvalue is the optimal unit quaternion (w, x, y, z): it maximises
    ``q^T N q = sum_i w_i q_i . (R(q) p_i)``.
    """
    S = np.asarray(S, dtype=np.float64)
    if S.shape != (3, 3):
        raise ValueError(f"S must have shape (3, 3); got {S.shape}")
    (Sxx, Sxy, Sxz), (Syx, Syy, Syz), (Szx, Szy, Szz) = S
    return np.array([[Sxx + Syy + Szz, Syz - Szy, Szx - Sxz, Sxy - Syx],
                     [Syz - Szy, Sxx - Syy - Szz, Sxy + Syx, Szx + Sxz],
                     [Szx - Sxz, Sxy + Syx, -Sxx + Syy - Szz, Syz + Szy],
                     [Sxy - Syx, Szx + Sxz, Syz + Szy, -Sxx - Syy + Szz]])


def horn(P, Q, weights=None) -> np.ndarray:
    """Rigid transform ``T`` (4, 4) with ``Q ≈ T @ P`` by Horn's closed-form unit-quaternion method (1987).

    ``P``, ``Q`` (N, 3) matched points in metres, N >= 3, not collinear; ``weights`` (N,) >= 0 or None (equal).
    det R = +1 always: a quaternion cannot encode a reflection.
    """
    P, Q, w = _check_pair(P, Q, weights)
    # 1. centroids (Horn, Section 2.C): the translation maps the weighted centroid of P onto that of Q
    p0, q0 = w @ P, w @ Q
    # 2. cross-covariance of the centred points, S = sum_i w_i p'_i q'_i^T (Section 4)
    S = (P - p0).T @ ((Q - q0) * w[:, None])
    # 3. the rotation is the unit quaternion of N's largest eigenvalue (Section 4.B); eigh sorts them ascending
    evals, evecs = np.linalg.eigh(horn_quaternion_matrix(S))
    R = R_from_quat(evecs[:, np.argmax(evals)])
    # 4. translation from the centroids: t = q0 - R p0
    return make_T(R, q0 - R @ p0)


def kabsch(P, Q, weights=None) -> np.ndarray:
    """The same transform by SVD (Kabsch/Umeyama without scale), for comparison with ``horn``."""
    P, Q, w = _check_pair(P, Q, weights)
    p0, q0 = w @ P, w @ Q
    U, _, Vt = np.linalg.svd((P - p0).T @ ((Q - q0) * w[:, None]))
    R = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    return make_T(R, q0 - R @ p0)


def rms_residual(T, P, Q) -> float:
    """Root-mean-square distance (m) between ``T @ P`` and ``Q``."""
    P = as_points(P, "P")
    Q = as_points(Q, "Q")
    T = np.asarray(T, dtype=np.float64)
    d = P @ T[:3, :3].T + T[:3, 3] - Q
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
