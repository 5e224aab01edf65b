"""Absolute orientation: the rigid transform between two matched point sets (Horn 1987, closed form).

``horn(P, Q)`` returns ``T`` (4, 4) minimising ``sum_i w_i |Q_i - T @ P_i|^2``: with P the model keypoints in the
object frame and Q the same keypoints measured in the marker (or camera) frame, ``T`` is ``T_marker_obj``
(or ``T_cam_obj``).
"""

from __future__ import annotations

import numpy as np

from .geometry import as_points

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
    """Horn's symmetric 4x4 matrix N of the cross-covariance ``S = sum_i w_i p_i q_i^T`` (centred points).

    Its eigenvector of the largest eigenvalue is the optimal unit quaternion (w, x, y, z).
    """
    S = np.asarray(S, dtype=np.float64)
    if S.shape != (3, 3):
        raise ValueError(f"S must have shape (3, 3); got {S.shape}")
    # Python floats: numpy's per-element overhead would dominate at this size (pose_horn calls this per frame)
    (Sxx, Sxy, Sxz), (Syx, Syy, Syz), (Szx, Szy, Szz) = S.tolist()
    return np.array(
        [
            [Sxx + Syy + Szz, Syz - Szy, Szx - Sxz, Sxy - Syx],
            [Syz - Szy, Sxx - Syy - Szz, Sxy + Syx, Szx + Sxz],
            [Szx - Sxz, Sxy + Syx, -Sxx + Syy - Szz, Syz + Szy],
            [Sxy - Syx, Szx + Sxz, Syz + Szy, -Sxx - Syy + Szz],
        ]
    )


def _quat_to_R(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def horn(P, Q, weights=None) -> np.ndarray:
    """Rigid transform ``T`` (4, 4) with ``Q ≈ T @ P`` by Horn's closed-form unit-quaternion method.

    Parameters
    ----------
    P, Q : (N, 3) matched points, N >= 3, not collinear (metres).
    weights : (N,) non-negative weights or None (all equal).

    Returns
    -------
    T : (4, 4) proper rigid transform (det R = +1 always: a quaternion cannot encode a reflection).
    """
    P, Q, w = _check_pair(P, Q, weights)
    p0 = w @ P
    q0 = w @ Q
    S = (P - p0).T @ ((Q - q0) * w[:, None])
    evals, evecs = np.linalg.eigh(horn_quaternion_matrix(S))
    q = evecs[:, np.argmax(evals)]
    R = _quat_to_R(q)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = q0 - R @ p0
    return T


def kabsch(P, Q, weights=None) -> np.ndarray:
    """The same transform by SVD (Kabsch/Umeyama without scale), for comparison with ``horn``."""
    P, Q, w = _check_pair(P, Q, weights)
    p0 = w @ P
    q0 = w @ Q
    H = (P - p0).T @ ((Q - q0) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = q0 - R @ p0
    return T


def rms_residual(T, P, Q) -> float:
    """Root-mean-square distance (m) between ``T @ P`` and ``Q``."""
    P = as_points(P, "P")
    Q = as_points(Q, "Q")
    T = np.asarray(T, dtype=np.float64)
    d = P @ T[:3, :3].T + T[:3, 3] - Q
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
