"""Beyond the paper: measuring and refining a pose from keypoints.

* ``keypoint_depths``: a keypoint's depth from a plane through its pixel window (sub-pixel, robust to holes).
* ``refine_rgbd``: Gauss-Newton on every keypoint's pixel and depth, each weighed by its own noise;
  ``refine_horn_rgbd`` is what ``horn_checks.pose_horn_checked`` runs after Horn's closed form, as PnP's LM step
  refines EPnP.
* ICP (the paper mentions it for PnP failures): ``surface_points`` samples the model, ``depth_points_near`` crops
  the depth image around the estimate, ``refine_icp`` aligns them with ``trimesh.registration.icp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.geometry import (
    R_from_rvec,
    as_camera_matrix,
    as_dist,
    as_transform,
    invert_T,
    project_points,
    rotation_error_deg,
    transform_points,
    undistort_pixels,
)
from .keypoint_pose import nearest_pixels

__all__ = ["keypoint_depths", "refine_rgbd", "refine_horn_rgbd", "IcpResult", "surface_points", "depth_points_near",
           "refine_icp"]

#: keypoint_depths: the window's half-size (px), the depths it trusts (m), the fraction of them it needs, and how
#: far from the window's median a pixel may lie to enter the plane fit (m).
WINDOW_PX, DEPTH_RANGE_M, MIN_VALID_FRACTION, EDGE_TOL_M = 2, (0.05, 10.0), 0.3, 0.01
#: refine_horn_rgbd keeps the refined pose only when it moves Horn's by less than this (m, degrees).
REFINE_MAX_MOVE = (0.05, 20.0)
MAD_TO_STD = 1.4826  # a median absolute deviation times this is a robust standard deviation


def keypoint_depths(uv, depth_m):
    """The depth (N,) metres at keypoint pixels ``uv`` (N, 2) (NaN = missing) of ``depth_m`` (H, W), and its
    slope (N,) m/px (0 where no plane fits).

    A least-squares plane ``z = a + b du + c dv`` through the valid depths (within DEPTH_RANGE_M) of the keypoint's
    (2 WINDOW_PX + 1)^2 window that lie within EDGE_TOL_M of the window's median (so a depth edge does not bend
    it), evaluated at the sub-pixel keypoint; the median where no plane fits; NaN with fewer than
    MIN_VALID_FRACTION valid depths or off the image.
    """
    uv = np.asarray(uv, dtype=np.float64)
    D = np.asarray(depth_m)
    if D.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image in metres; got shape {D.shape}")
    n, (H, W) = uv.shape[0], D.shape
    z, slope = np.full(n, np.nan), np.zeros(n)
    row, col, inside = nearest_pixels(uv, D.shape)
    idx = np.flatnonzero(inside)
    dv, du = (a.reshape(-1) for a in np.mgrid[-WINDOW_PX:WINDOW_PX + 1, -WINDOW_PX:WINDOW_PX + 1])
    rr, cc = row[idx, None] + dv, col[idx, None] + du  # (M, P) window pixels, row by row
    on = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)  # pixels off the image count as invalid
    patch = np.where(on, D[np.clip(rr, 0, H - 1), np.clip(cc, 0, W - 1)].astype(np.float64), np.nan)
    with np.errstate(invalid="ignore"):
        patch[~((patch >= DEPTH_RANGE_M[0]) & (patch <= DEPTH_RANGE_M[1]))] = np.nan
    keep = np.isfinite(patch).mean(axis=1) >= MIN_VALID_FRACTION
    sub, p = idx[keep], patch[keep]
    z[sub] = np.nanmedian(p, axis=1)
    # the plane through the pixels near the median: its value at the keypoint and its slope
    A = np.column_stack([np.ones(du.size), du, dv])  # (P, 3)
    w = (np.abs(np.nan_to_num(p, nan=np.inf) - z[sub, None]) <= EDGE_TOL_M).astype(np.float64)
    normal = (A.T[None] * w[:, None, :]) @ A  # (M, 3, 3) normal matrices of the weighted fits
    rhs = (A.T[None] * w[:, None, :]) @ np.nan_to_num(p)[..., None]  # (M, 3, 1)
    n_px = w.sum(axis=1)
    # a plane needs pixels spread in both directions: a well-conditioned normal matrix
    fits = (n_px >= 6) & (np.linalg.det(normal) > 1e-3 * n_px**3)
    if fits.any():
        a, gu, gv = np.linalg.solve(normal[fits], rhs[fits])[..., 0].T
        f = sub[fits]
        slope[f] = np.hypot(gu, gv)
        z[f] = a + gu * (uv[f, 0] - col[f]) + gv * (uv[f, 1] - row[f])
    return z, slope


def refine_horn_rgbd(T_cam_obj, model_pts, uv, K, dist, z_m, sigma_z_m, keypoint_noise_px: float):
    """``refine_rgbd`` from a closed-form pose: keypoint pixels ``uv`` (M, 2), depths ``z_m`` (M,) (NaN: pixel
    only) with std ``sigma_z_m`` (M,); the pixels' std is their robust scatter about the pose where that exceeds
    ``keypoint_noise_px``. Returns the refined T_cam_obj (4, 4), or None where it moves the pose by
    REFINE_MAX_MOVE or more or puts the object behind the camera."""
    xy = undistort_pixels(uv, K, dist)
    X = transform_points(T_cam_obj, model_pts)
    with np.errstate(divide="ignore", invalid="ignore"):
        r_px = np.abs((X[:, :2] / X[:, 2:3] - xy) * K[0, 0])
    r_px = r_px[np.isfinite(r_px)]
    s_px = max(keypoint_noise_px, MAD_TO_STD * np.median(r_px)) if r_px.size else keypoint_noise_px
    T_r = refine_rgbd(T_cam_obj, model_pts, xy, z_m, s_px / K[0, 0], sigma_z_m)
    moved_m = np.linalg.norm(T_r[:3, 3] - T_cam_obj[:3, 3])
    moved_deg = rotation_error_deg(T_cam_obj[:3, :3], T_r[:3, :3])
    if T_r[2, 3] > 0 and moved_m < REFINE_MAX_MOVE[0] and moved_deg < REFINE_MAX_MOVE[1]:
        return T_r
    return None


def refine_rgbd(T_cam_obj, model_pts, xy_norm, z_m, sigma_xy, sigma_z_m, iterations: int = 3,
                huber: float = 2.0) -> np.ndarray:
    """Gauss-Newton refinement of a pose against keypoints seen in an RGB-D image.

    Each keypoint k gives three measurements: its undistorted normalised image coordinates ``xy_norm[k]``
    (2,) with std ``sigma_xy[k]`` (px / f) and its depth ``z_m[k]`` with std ``sigma_z_m[k]`` (NaN depth or
    infinite std: the keypoint's pixel alone, e.g. a keypoint hidden behind the object's near side). Horn's method
    weighs the back-projected point's error the same in every direction although the depth along the ray is
    far noisier than the pixel across it; this fit gives each measurement its own weight (the maximum-
    likelihood pose under that noise model), with Huber weights at ``huber`` standard deviations so a bad
    keypoint bends it little. ``model_pts`` (M, 3) object frame; the perturbation is on the left in the camera
    frame. Returns T_cam_obj (4, 4).
    """
    T = np.array(T_cam_obj, dtype=np.float64)
    P = np.asarray(model_pts, dtype=np.float64)
    m = len(P)
    sx = np.asarray(sigma_xy, dtype=np.float64)
    sx = sx if sx.ndim == 0 else sx.reshape(m)
    sz = np.broadcast_to(np.asarray(sigma_z_m, dtype=np.float64), (m,))
    z = np.asarray(z_m, dtype=np.float64)
    has_z = np.isfinite(z) & np.isfinite(sz)
    wz = np.where(has_z, 1.0 / np.where(has_z, sz, 1.0), 0.0)  # 1 / sigma, 0 for no depth
    # Three rows per keypoint (x, y, depth), each divided by its sigma: residual = X * S - obs.
    obs = np.column_stack([xy_norm[:, 0] / sx, xy_norm[:, 1] / sx, np.where(has_z, z, 0.0) * wz])
    for _ in range(int(iterations)):
        X = transform_points(T, P)
        Z = X[:, 2]
        if Z.min() <= 1e-6:
            break
        a = 1.0 / (Z * sx)  # d(x / sigma_x) / dX = (a, 0, -x a / Z), likewise for y; depth: (0, 0, wz)
        r = (X * np.column_stack([a, a, wz]) - obs).reshape(-1)
        G = np.zeros((m, 3, 3))  # d residual row / dX
        G[:, 0, 0] = G[:, 1, 1] = a
        G[:, :2, 2] = X[:, :2] * (-a / Z)[:, None]
        G[:, 2, 2] = wz
        # dX / d(omega, tau) = [-[X]x, I], so a row's Jacobian is (X x g, g)
        J = np.concatenate([np.cross(X[:, None, :], G), G], axis=2).reshape(-1, 6)
        w = np.minimum(1.0, huber / np.maximum(np.abs(r), 1e-12))  # Huber: 1 within huber sigmas, huber / |r| beyond
        JtJ = (J * w[:, None]).T @ J + 1e-9 * np.eye(6)
        try:
            delta = np.linalg.solve(JtJ, -(J * w[:, None]).T @ r)
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(delta)):
            break
        dR = R_from_rvec(delta[:3])
        T[:3, :3] = dR @ T[:3, :3]
        T[:3, 3] = dR @ T[:3, 3] + delta[3:]
        if np.abs(delta[:3]).max() < 1e-8 and np.abs(delta[3:]).max() < 1e-9:
            break
    return T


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


def depth_points_near(depth, K, T_cam_obj, model_points, dist=None, margin_px: int = 8, max_dist_m: float = 0.02,
                      stride: int = 2, max_points: int = 2000) -> np.ndarray:
    """Back-projected depth pixels (M, 3), camera frame, within ``max_dist_m`` metres of the posed model.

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
    uvm = project_points(Pm, K)  # (the distortion does not matter for a crop)
    H, W = D.shape
    u0, v0 = np.clip(np.floor(uvm.min(axis=0)) - margin_px, 0, [W - 1, H - 1]).astype(int)
    u1, v1 = np.clip(np.ceil(uvm.max(axis=0)) + margin_px, 0, [W - 1, H - 1]).astype(int)
    vv, uu = np.mgrid[v0:v1 + 1:stride, u0:u1 + 1:stride]
    z = D[vv, uu].reshape(-1).astype(np.float64)
    # Depths outside the posed model's depth range (+- max_dist_m) cannot be near it: drop them before the
    # (iterative, costly) undistortion.
    with np.errstate(invalid="ignore"):
        good = (z > max(Pm[:, 2].min() - max_dist_m, 1e-6)) & (z < Pm[:, 2].max() + max_dist_m)
    if not np.any(good):
        return np.zeros((0, 3))
    uv = np.column_stack([uu.reshape(-1)[good], vv.reshape(-1)[good]]).astype(np.float64)
    xy = undistort_pixels(uv, K, as_dist(dist))
    P = np.column_stack([xy * z[good, None], z[good]])
    d, _ = cKDTree(Pm).query(P, distance_upper_bound=max_dist_m)
    P = P[np.isfinite(d)]
    step = int(np.ceil(P.shape[0] / max_points)) if P.shape[0] > max_points else 1
    return P[::step]


def refine_icp(T_cam_obj, model_points, scene_points, max_dist_m=(0.02, 0.01, 0.005), max_iterations: int = 30,
               threshold: float = 1e-7, min_points: int = 30) -> IcpResult:
    """Refine ``T_cam_obj`` by ICP (``trimesh.registration.icp``) of the scene points to the model points.

    The scene points (M, 3, camera frame; e.g. from ``depth_points_near``) are the partial view, so they are
    registered onto the full model (every scene point has a true match on the model, not vice versa).
    trimesh's ICP has no outlier rejection of its own, so it runs in stages: before each stage the scene
    points farther than that stage's ``max_dist_m`` (metres; a float or a decreasing sequence) from the posed
    model are dropped, which sheds the table under the object and the clutter around it coarse to fine.
    ``max_iterations`` is shared among the stages. Rotation and translation only (no scale, no reflection).
    """
    import trimesh
    from scipy.spatial import cKDTree

    T = as_transform(T_cam_obj, "T_cam_obj")
    M = np.asarray(model_points, dtype=np.float64)
    S_all = np.asarray(scene_points, dtype=np.float64).reshape(-1, 3)
    stages = [float(max_dist_m)] if np.isscalar(max_dist_m) else [float(d) for d in max_dist_m]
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
            T_obj_cam, _, cost = trimesh.registration.icp(S, M, initial=T_inv, threshold=threshold, max_iterations=n_it,
                                                          reflection=False, translation=True, scale=False)
            T = invert_T(np.asarray(T_obj_cam, dtype=np.float64))
        except (ValueError, np.linalg.LinAlgError) as e:
            return IcpResult(as_transform(T_cam_obj), float("nan"), int(S.shape[0]), False, f"ICP failed: {e}")
        n_used = int(S.shape[0])
    return IcpResult(T, float(cost), n_used, True, "")

