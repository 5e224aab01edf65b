"""Rigid transforms, rotations and the pinhole camera: the geometry every stage shares.

Conventions (GUIDE section 2):

* ``T_a_b`` is a 4x4 homogeneous matrix with ``p_a = T_a_b @ p_b``.
* Metres and radians in memory.
* Pixels are (u, v) = (right, down), arrays of shape (N, 2); points are (N, 3).
* Roll-pitch-yaw: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
* Quaternions are (w, x, y, z), scalar first, unit norm, ``w >= 0``.

Every function checks its inputs and raises ``ValueError`` naming the argument, never broadcasting silently
and never returning NaN (unless asked: ``project_points(..., behind="nan")``). The camera model is OpenCV's:
K's skew K[0, 1] is ignored, as ``cv2.projectPoints`` and ``cv2.undistortPoints`` ignore it.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["as_points", "as_pixels", "as_rotation", "as_transform", "as_camera_matrix", "as_dist", "make_T", "invert_T",
           "transform_points", "R_x", "R_y", "R_z", "R_from_rpy", "rpy_from_R", "R_from_quat", "R_from_rvec",
           "T_from_rvec_tvec", "rvec_tvec_from_T", "rotation_error_deg", "stack_dists", "project_points", "backproject",
           "undistort_pixels", "pixel_rays", "look_at"]

ORTHONORMAL_TOL = 1e-5


# --------------------------------------------------------------------------- input checks


def _finite(a: np.ndarray, name: str) -> np.ndarray:
    if not np.isfinite(a).all():  # (the method: np.all's dispatch costs more than the check at small sizes)
        raise ValueError(f"{name} must be finite; it contains NaN or inf")
    return a


def as_points(P, name: str = "P", dim: int = 3) -> np.ndarray:
    """Return ``P`` as a float64 array of shape (N, dim); a single point (dim,) becomes (1, dim)."""
    a = np.asarray(P, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == dim:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}); got {a.shape}")
    return _finite(a, name)


def as_pixels(uv, name: str = "uv") -> np.ndarray:
    """Return ``uv`` as a float64 array of shape (N, 2). OpenCV's (N, 1, 2) is accepted and flattened."""
    a = np.asarray(uv, dtype=np.float64)
    if a.ndim == 3 and a.shape[1:] == (1, 2):
        a = a.reshape(-1, 2)
    return as_points(a, name, dim=2)


def as_rotation(R, name: str = "R") -> np.ndarray:
    """Return ``R`` as a (3, 3) float64 proper rotation, or raise if it is not orthonormal with det +1."""
    a = np.asarray(R, dtype=np.float64)
    if a.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3); got {a.shape}")
    _finite(a, name)
    err = np.abs(a.T @ a - np.eye(3)).max()
    if err > ORTHONORMAL_TOL:
        raise ValueError(f"{name} is not orthonormal: max |R^T R - I| = {err:.3g} > {ORTHONORMAL_TOL:g}")
    det = np.linalg.det(a)
    if det < 0:
        raise ValueError(f"{name} is a reflection (det = {det:.3f}), not a rotation")
    return a


def as_transform(T, name: str = "T") -> np.ndarray:
    """Return ``T`` as a (4, 4) float64 rigid transform, or raise naming ``name``."""
    a = np.asarray(T, dtype=np.float64)
    if a.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4); got {a.shape}")
    _finite(a, name)
    if np.abs(a[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-9:
        raise ValueError(f"{name} must have last row [0, 0, 0, 1]; got {a[3].tolist()}")
    as_rotation(a[:3, :3], f"{name}[:3, :3]")
    return a


def as_camera_matrix(K, name: str = "K") -> np.ndarray:
    """Return ``K`` as a (3, 3) float64 pinhole matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0."""
    a = np.asarray(K, dtype=np.float64)
    if a.shape == (9,):
        a = a.reshape(3, 3)
    if a.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3) or (9,); got {a.shape}")
    _finite(a, name)
    (fx, _, _), (k10, fy, _), (k20, k21, k22) = a.tolist()
    if fx <= 0 or fy <= 0:
        raise ValueError(f"{name} must have positive focal lengths; got fx={fx}, fy={fy}")
    if max(abs(k20), abs(k21), abs(k22 - 1.0), abs(k10)) > 1e-9:
        raise ValueError(f"{name} must be upper triangular with last row [0, 0, 1]; got {a.tolist()}")
    return a


def as_dist(dist, name: str = "dist") -> np.ndarray | None:
    """Return OpenCV distortion coefficients as a flat float64 array (4, 5, 8, 12 or 14 long), or None."""
    if dist is None:
        return None
    a = np.asarray(dist, dtype=np.float64).reshape(-1)
    if a.size == 0:
        return None
    if a.size not in (4, 5, 8, 12, 14):
        raise ValueError(f"{name} must have 4, 5, 8, 12 or 14 coefficients (OpenCV's model); got {a.size}")
    _finite(a, name)
    return a if a.any() else None  # all zero: an undistorted image


# --------------------------------------------------------------------------- transforms


def make_T(R, t) -> np.ndarray:
    """Build a 4x4 transform from a rotation ``R`` (3, 3) and a translation ``t`` (3,) in metres."""
    R = as_rotation(R, "R")
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if t.shape != (3,):
        raise ValueError(f"t must have 3 elements; got shape {np.shape(t)}")
    _finite(t, "t")
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_T(T) -> np.ndarray:
    """Invert a rigid transform: ``invert_T(T_a_b) == T_b_a``, using R^T rather than a general inverse."""
    T = as_transform(T)
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def transform_points(T, P) -> np.ndarray:
    """Map points ``P`` (N, 3) in frame b into frame a with ``T`` = T_a_b.

    ``T`` (4, 4) gives (N, 3); a stack ``T`` (F, 4, 4), one transform per frame, gives (F, N, 3).
    """
    P = as_points(P)
    T = np.asarray(T, dtype=np.float64)
    if T.ndim == 3:
        T = _as_transforms(T)
        return np.matmul(P, T[:, :3, :3].transpose(0, 2, 1)) + T[:, None, :3, 3]
    T = as_transform(T)
    return P @ T[:3, :3].T + T[:3, 3]


def _as_transforms(T: np.ndarray) -> np.ndarray:
    """The checks of :func:`as_transform` on a stack (F, 4, 4), vectorised."""
    if T.shape[1:] != (4, 4):
        raise ValueError(f"T must have shape (4, 4) or (F, 4, 4); got {T.shape}")
    _finite(T, "T")
    if np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(initial=0.0) > 1e-9:
        raise ValueError("T must have last rows [0, 0, 0, 1]")
    R = T[:, :3, :3]
    err = np.abs(np.matmul(R.transpose(0, 2, 1), R) - np.eye(3)).max(axis=(1, 2))
    if np.any(err > ORTHONORMAL_TOL):
        f = int(np.argmax(err))
        raise ValueError(f"T[{f}, :3, :3] is not orthonormal: max |R^T R - I| = {err[f]:.3g} > {ORTHONORMAL_TOL:g}")
    return T


# --------------------------------------------------------------------------- rotations


def R_x(angle: float) -> np.ndarray:
    """Rotation about x by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def R_y(angle: float) -> np.ndarray:
    """Rotation about y by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def R_z(angle: float) -> np.ndarray:
    """Rotation about z by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _scalar(x, name: str) -> float:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != ():
        raise ValueError(f"{name} must be a scalar (radians); got shape {a.shape}")
    if not np.isfinite(a):
        raise ValueError(f"{name} must be finite; got {float(a)}")
    return float(a)


def R_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` from angles in radians."""
    roll, pitch, yaw = _scalar(roll, "roll"), _scalar(pitch, "pitch"), _scalar(yaw, "yaw")
    return R_z(yaw) @ R_y(pitch) @ R_x(roll)


def rpy_from_R(R) -> np.ndarray:
    """Roll, pitch, yaw (radians, shape (3,)) with ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    pitch lies in [-pi/2, pi/2]; at the gimbal lock (|pitch| = pi/2) roll is set to 0.
    """
    R = as_rotation(R)
    sp = -R[2, 0]
    pitch = np.arcsin(np.clip(sp, -1.0, 1.0))
    if abs(sp) > 1.0 - 1e-12:  # gimbal lock
        return np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def R_from_quat(q) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z); it is normalised first and must not be zero."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,):
        raise ValueError(f"q must have shape (4,) as (w, x, y, z); got {q.shape}")
    _finite(q, "q")
    n = np.linalg.norm(q)
    if n < 1e-12:
        raise ValueError("q must not be the zero quaternion")
    w, x, y, z = q / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def R_from_rvec(rvec) -> np.ndarray:
    """Rotation matrix (3, 3) of a Rodrigues vector (3,): axis times angle in radians."""
    r = np.asarray(rvec, dtype=np.float64).reshape(-1)
    if r.shape != (3,):
        raise ValueError(f"rvec must have 3 elements; got shape {np.shape(rvec)}")
    return cv2.Rodrigues(_finite(r, "rvec"))[0]


def T_from_rvec_tvec(rvec, tvec) -> np.ndarray:
    """4x4 transform from OpenCV's (rvec, tvec) pair, as returned by solvePnP (tvec in the caller's units)."""
    return make_T(R_from_rvec(rvec), tvec)


def rvec_tvec_from_T(T) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's (rvec (3,), tvec (3,)) of a 4x4 transform; the rotation angle |rvec| lies in [0, pi]."""
    from scipy.spatial.transform import Rotation  # (cv2.Rodrigues rounds angles below 1e-5 rad to 0)

    T = as_transform(T)
    return Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3].copy()


def rotation_error_deg(R_a, R_b) -> float:
    """Geodesic angle in degrees between two rotations: the angle of ``R_a.T @ R_b``."""
    c = (np.trace(as_rotation(R_a, "R_a").T @ as_rotation(R_b, "R_b")) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_world_cam`` of an OpenCV camera (x right, y down, z forward) at ``eye`` looking at ``target``.

    ``up`` is the world direction that should appear upward in the image.
    """
    eye = as_points(eye, "eye")[0]
    target = as_points(target, "target")[0]
    up = as_points(up, "up")[0]
    z = target - eye
    if np.linalg.norm(z) < 1e-12:
        raise ValueError("eye and target must differ")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("up must not be parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_T(np.stack([x, y, z], axis=1), eye)


# --------------------------------------------------------------------------- camera


def _camera_matrices(K, n_frames: int | None) -> np.ndarray:
    """K (3, 3) or, for ``n_frames`` frames, (F, 3, 3), checked as :func:`as_camera_matrix`; returns (F, 3, 3)."""
    a = np.asarray(K, dtype=np.float64)
    if n_frames is None or a.ndim != 3:
        return as_camera_matrix(a)[None]
    if a.shape != (n_frames, 3, 3):
        raise ValueError(f"K must have shape (3, 3) or ({n_frames}, 3, 3); got {a.shape}")
    _finite(a, "K")
    if np.any(a[:, 0, 0] <= 0) or np.any(a[:, 1, 1] <= 0):
        raise ValueError("K must have positive focal lengths in every frame")
    if np.abs(a[:, 2] - [0.0, 0.0, 1.0]).max(initial=0.0) > 1e-9 or np.abs(a[:, 1, 0]).max(initial=0.0) > 1e-9:
        raise ValueError("K must be upper triangular with last row [0, 0, 1] in every frame")
    return a


def stack_dists(dists) -> np.ndarray | None:
    """Per-frame distortion coefficients (F, 14), zero-padded, from F frames' own (n,) or None; None when no frame
    has any. The ``dist`` of a batched :func:`project_points` for frames with different lenses."""
    rows = [as_dist(d) for d in dists]
    if all(d is None for d in rows):
        return None
    return np.stack([np.zeros(14) if d is None else np.r_[d, np.zeros(14 - d.size)] for d in rows])


def _dist_rows(dist, n_frames: int) -> np.ndarray | None:
    """Distortion (n,) or (F, n) as (F, 14) zero-padded rows, or None when there is none."""
    if dist is None:
        return None
    a = np.asarray(dist, dtype=np.float64)
    if a.ndim <= 1 or a.shape[0] == 1:
        d = as_dist(a)
        return None if d is None else np.tile(np.pad(d, (0, 14 - d.size)), (n_frames, 1))
    if a.ndim != 2 or a.shape[0] != n_frames:
        raise ValueError(f"dist must have shape (n,) or ({n_frames}, n); got {a.shape}")
    if a.shape[1] not in (4, 5, 8, 12, 14):
        raise ValueError(f"dist must have 4, 5, 8, 12 or 14 coefficients (OpenCV's model); got {a.shape[1]}")
    _finite(a, "dist")
    return np.pad(a, ((0, 0), (0, 14 - a.shape[1]))) if a.any() else None


def _distort(x: np.ndarray, y: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's lens distortion of normalised coordinates x, y (F, N) with coefficient rows D (F, 14)."""
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = D.T[:12, :, None]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    if D[:, 5:8].any():  # the rational model's denominator
        radial = radial / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    if D[:, 8:12].any():  # thin prism
        xd, yd = xd + r2 * (s1 + r2 * s2), yd + r2 * (s3 + r2 * s4)
    return xd, yd


def project_points(P_cam, K, dist=None, behind: str = "raise") -> np.ndarray:
    """Project camera-frame points to pixels with OpenCV's lens model (as ``cv2.projectPoints``).

    ``P_cam`` (N, 3) metres, or (F, N, 3): N points in each of F frames; ``K`` (3, 3), or (F, 3, 3) one per frame
    (its skew K[0, 1] ignored, as OpenCV does); ``dist`` None, (n,) or (F, n) in OpenCV's order (k1 k2 p1 p2
    [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]]); ``behind`` "raise" (points with z <= 0 raise ValueError) or "nan"
    (their pixels, and those of non-finite points, are NaN). Returns pixels (N, 2) or (F, N, 2).

    With x = X/Z, y = Y/Z, r^2 = x^2 + y^2, the distorted point is (OpenCV's documentation)
    ``x' = x (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    + s1 r^2 + s2 r^4`` (y' likewise with p1 and p2 swapped, s3, s4) and ``u = fx x' + cx``, ``v = fy y' + cy``.
    The sensor tilt (tx, ty) of the 14-term model is left to ``cv2.projectPoints``.
    """
    if behind not in ("raise", "nan"):
        raise ValueError(f"behind must be 'raise' or 'nan'; got {behind!r}")
    P = np.asarray(P_cam, dtype=np.float64)
    batch = P.ndim == 3
    P = P if batch else P.reshape(1, 3) if P.shape == (3,) else P[None]
    if P.ndim != 3 or P.shape[2] != 3:
        raise ValueError(f"P_cam must have shape (N, 3) or (F, N, 3); got {np.shape(P_cam)}")
    if behind == "raise":
        _finite(P, "P_cam")
    F = P.shape[0]
    K = np.broadcast_to(_camera_matrices(K, F if batch else None), (F, 3, 3))
    D = _dist_rows(dist, F)
    z = P[..., 2]
    front = z > 0 if behind == "raise" else (z > 0) & np.isfinite(P).all(axis=-1)  # "raise": P is finite
    if behind == "raise" and not front.all():
        bad = np.argwhere(~front)
        where = f"frame {bad[0][0]} index {bad[0][1]}" if batch else f"index {bad[0][1]}"
        raise ValueError(f"P_cam has {len(bad)} points with z <= 0 (behind the camera), e.g. {where}")
    with np.errstate(divide="ignore", invalid="ignore"):  # points not in front divide badly: NaN by np.where
        x, y = np.where(front, P[..., 0] / z, np.nan), np.where(front, P[..., 1] / z, np.nan)
    if D is not None:
        x, y = _distort(x, y, D)
    uv = np.stack([K[:, 0, 0, None] * x + K[:, 0, 2, None], K[:, 1, 1, None] * y + K[:, 1, 2, None]], axis=-1)
    for f in [] if D is None else np.flatnonzero(D[:, 12:].any(axis=1)):  # tilted sensor: OpenCV's, per frame
        if front[f].any():
            d, _ = cv2.projectPoints(P[f][front[f]], np.zeros(3), np.zeros(3), K[f], D[f])
            uv[f][front[f]] = d.reshape(-1, 2)
    return uv if batch else uv[0]


def backproject(uv, depth, K) -> np.ndarray:
    """Back-project pixels to camera-frame points: the paper's Eq. 1-2, vectorised.

    ``X = Z (u - cx) / fx``, ``Y = Z (v - cy) / fy`` for pixels ``uv`` (N, 2) of an undistorted image and
    depths ``depth`` (N,) in metres along the optical axis. Returns (N, 3) metres.
    """
    uv = as_pixels(uv)
    K = as_camera_matrix(K)
    z = np.asarray(depth, dtype=np.float64).reshape(-1)
    if z.shape[0] != uv.shape[0]:
        raise ValueError(f"depth must have one value per pixel ({uv.shape[0]}); got {z.shape[0]}")
    bad = np.flatnonzero(~np.isfinite(z) | (z <= 0))
    if bad.size:
        raise ValueError(f"depth must be finite and > 0; {bad.size} invalid, e.g. depth[{bad[0]}] = {z[bad[0]]}")
    x = (uv[:, 0] - K[0, 2]) / K[0, 0]  # K's skew ignored, as in project_points and OpenCV
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    return np.stack([x * z, y * z, z], axis=1)


_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


def undistort_pixels(uv, K, dist) -> np.ndarray:
    """Normalised image coordinates (N, 2) (x/z, y/z) of distorted pixels ``uv`` (N, 2)."""
    uv, K, dist = as_pixels(uv), as_camera_matrix(K), as_dist(dist)
    if dist is None or uv.shape[0] == 0:
        return (uv - K[:2, 2]) / K[[0, 1], [0, 1]]  # K's skew ignored, as cv2.undistortPoints does
    # Iterative undistortion; more iterations than the default 5 so strong lens distortion converges.
    # (OpenCV 4.x names the variant that takes the criteria undistortPointsIter; 5.x folded it into undistortPoints.)
    undistort = getattr(cv2, "undistortPointsIter", None) or cv2.undistortPoints
    xy = undistort(uv.reshape(-1, 1, 2), K, dist, R=None, P=None, criteria=_UNDISTORT_CRITERIA)
    return xy.reshape(-1, 2)


def pixel_rays(uv, K, dist=None, T_world_cam=None) -> tuple[np.ndarray, np.ndarray]:
    """Rays through pixels ``uv`` (N, 2): origins (N, 3) and unit directions (N, 3) in the world frame.

    The pixels are undistorted with ``dist`` first. Without ``T_world_cam`` the world is the camera frame.
    """
    xy = undistort_pixels(uv, K, dist)
    d = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    T = np.eye(4) if T_world_cam is None else as_transform(T_world_cam, "T_world_cam")
    origins = np.repeat(T[:3, 3][None, :], d.shape[0], axis=0)
    return origins, d @ T[:3, :3].T
