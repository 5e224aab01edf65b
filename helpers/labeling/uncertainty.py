"""Beyond the paper: how uncertain the labels are, by Monte Carlo (:func:`monte_carlo_uncertainty`) and to first
order (Horn's pose: :func:`linear_pose_covariance`, the refined one: :func:`ml_pose_covariance`), and the frame
whose clicks would reduce the predicted error most (:func:`next_frame_to_annotate`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..core import io
from ..core.geometry import R_from_rvec, invert_T, rotation_error_deg, stack_dists
from .labels import LabelSet, propagate
from .refinement import refine_T_marker_obj
from .triangulation_quality import MIN_RAY_ANGLE_DEG, fit_T_marker_obj_checked

__all__ = ["monte_carlo_uncertainty", "linear_pose_covariance", "pose_jacobians", "pixel_sigma", "pixel_sigma_linear",
           "ml_pose_covariance", "next_frame_to_annotate"]


def _perturb_poses(T: np.ndarray, rng: np.random.Generator, sigma_rad: float, sigma_m: float) -> np.ndarray:
    """``T'`` = dT @ T with dT a random rotation (sigma_rad per axis) and translation (sigma_m per axis)."""
    n = T.shape[0]
    dT = np.tile(np.eye(4), (n, 1, 1))
    for i, r in enumerate(rng.normal(0.0, sigma_rad, (n, 3))):
        dT[i, :3, :3] = R_from_rvec(r)
    dT[:, :3, 3] = rng.normal(0.0, sigma_m, (n, 3))
    return dT @ T


def monte_carlo_uncertainty(labels: LabelSet, cameras: Mapping[int, io.Camera], sigma_px: float = 2.0,
                            marker_sigma_deg: float = 0.1, marker_sigma_mm: float = 1.0, n_samples: int = 100,
                            seed: int = 0, min_angle_deg: float = MIN_RAY_ANGLE_DEG) -> dict:
    """Predicted label uncertainty per frame by Monte Carlo over click noise and marker-pose error.

    Each sample re-draws every click (Gaussian, ``sigma_px`` per axis) and every frame's ``T_cam_marker``
    (rotation ``marker_sigma_deg`` per axis, translation ``marker_sigma_mm`` per axis, in the camera frame),
    re-fits the pose as the labels were (Horn, refined when they were) and re-projects all model keypoints
    into every frame with that frame's drawn marker pose. The spread around the labels is the predicted error.

    Returns ``sigma_px`` (F,) the RMS 2D deviation over samples and keypoints per frame, ``kp_sigma_px``
    (F, N), ``T_marker_obj`` (S, 4, 4) the sampled poses, ``pose_sigma_mm`` / ``pose_sigma_deg`` (their RMS
    translation and rotation spread) and ``n_samples`` (samples that gave a pose).
    """
    rng = np.random.default_rng(seed)
    idx = labels.triangulation.indices()
    fids = labels.frame_ids
    F, N = labels.keypoints.shape[:2]
    Ks = np.stack([cameras[int(f)].K for f in fids])
    D = stack_dists([cameras[int(f)].dist for f in fids])
    sig_r, sig_t = np.radians(marker_sigma_deg), marker_sigma_mm / 1000.0
    dev2 = np.zeros((F, N))
    Ts = []
    pos = {int(f): i for i, f in enumerate(fids)}
    kept = set(idx.tolist())
    for _ in range(n_samples):
        T_cm = _perturb_poses(labels.T_cam_marker, rng, sig_r, sig_t)
        frames = {f: {k: uv + rng.normal(0.0, sigma_px, 2) for k, uv in kps.items() if k in kept}
                  for f, kps in labels.clicks.frames.items()}
        cams_s = {f: io.Camera(K=cameras[f].K, T_cam_marker=T_cm[pos[f]], dist=cameras[f].dist) for f in frames}
        try:
            T, _ = fit_T_marker_obj_checked(frames, cams_s, labels.model_keypoints, sigma_px, None, min_angle_deg)
        except ValueError:  # too few keypoints triangulated in this draw
            continue
        if labels.refined:
            T = refine_T_marker_obj(T, frames, cams_s, labels.model_keypoints)
        Ts.append(T)
        uv, _, _ = propagate(T, T_cm, labels.model_keypoints, Ks, D)
        dev2 += np.nan_to_num(np.sum((uv - labels.keypoints) ** 2, axis=2), nan=0.0)
    S = max(len(Ts), 1)
    kp_sigma = np.sqrt(dev2 / S)
    Ts = np.array(Ts).reshape(-1, 4, 4)
    dt = 1000 * np.linalg.norm(Ts[:, :3, 3] - labels.T_marker_obj[:3, 3], axis=1) if len(Ts) else np.zeros(0)
    dr = np.array([rotation_error_deg(labels.T_marker_obj[:3, :3], T[:3, :3]) for T in Ts])
    return {"sigma_px": np.sqrt(np.mean(kp_sigma**2, axis=1)), "kp_sigma_px": kp_sigma, "T_marker_obj": Ts,
            "pose_sigma_mm": float(np.sqrt(np.mean(dt**2))) if dt.size else float("nan"),
            "pose_sigma_deg": float(np.sqrt(np.mean(dr**2))) if dr.size else float("nan"), "n_samples": len(Ts)}


def _point_jacobians(Rp: np.ndarray) -> np.ndarray:
    """(N, 3, 6) derivative of the marker-frame points ``R p + t`` w.r.t. ``[omega, tau]``: ``[-[R p]x, I]``."""
    z = np.zeros(len(Rp))
    x, y, w = Rp[:, 0], Rp[:, 1], Rp[:, 2]
    skew = np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2)
    return np.concatenate([-skew, np.broadcast_to(np.eye(3), (len(Rp), 3, 3))], axis=2)


def linear_pose_covariance(T_marker_obj: np.ndarray, points_obj: np.ndarray, point_covs: np.ndarray) -> np.ndarray:
    """First-order covariance (6, 6) of Horn's ``T_marker_obj`` from the covariances (M, 3, 3) of the fitted points.

    The perturbation is ``[omega, tau]`` applied on the left (marker frame): ``R' = exp([omega]x) R``,
    ``t' = t + tau``. For the unweighted least-squares fit, ``cov = H^-1 (sum_k J_k^T S_k J_k) H^-1`` with
    ``J_k = [-[R p_k]x, I]``, ``H = sum_k J_k^T J_k`` and ``S_k`` the covariance of target point k.
    """
    J = _point_jacobians(np.asarray(points_obj) @ np.asarray(T_marker_obj)[:3, :3].T)  # (M, 3, 6)
    H_inv = np.linalg.pinv(np.einsum("mki,mkj->ij", J, J))
    B = np.einsum("mki,mkl,mlj->ij", J, point_covs, J)
    return H_inv @ B @ H_inv


def pose_jacobians(T_cam_marker: np.ndarray, K: np.ndarray, T_marker_obj, points_obj) -> np.ndarray:
    """Pixel Jacobians (F, N, 2, 6) of N model points in F frames w.r.t. the pose ``[omega, tau]``.

    The perturbation is that of :func:`linear_pose_covariance` (left, marker axes, about the object origin);
    pinhole projection (first order: lens distortion changes it little).
    """
    Xm = np.asarray(points_obj) @ T_marker_obj[:3, :3].T + T_marker_obj[:3, 3]
    J = _point_jacobians(Xm - T_marker_obj[:3, 3])  # (N, 3, 6)
    R = T_cam_marker[:, :3, :3]
    Xc = np.einsum("fij,nj->fni", R, Xm) + T_cam_marker[:, None, :3, 3]
    Kf = np.broadcast_to(K, (R.shape[0], 3, 3)) if np.ndim(K) == 2 else K
    fx, fy = Kf[:, 0, 0, None], Kf[:, 1, 1, None]
    x, y, z = Xc[..., 0], Xc[..., 1], Xc[..., 2]
    Jp = np.zeros(Xc.shape[:2] + (2, 3))  # d(u, v) / d(x, y, z), pinhole
    Jp[..., 0, 0], Jp[..., 0, 2] = fx / z, -fx * x / z**2
    Jp[..., 1, 1], Jp[..., 1, 2] = fy / z, -fy * y / z**2
    return np.einsum("fnab,fbc,ncd->fnad", Jp, R, J)


def pixel_sigma(G: np.ndarray, cov6: np.ndarray) -> np.ndarray:
    """Per-frame RMS 2D std (F,) px of the points whose pixel Jacobians are ``G`` (F, N, 2, 6), pose cov (6, 6)."""
    var = np.einsum("fnad,de,fnae->fn", G, cov6, G)
    return np.sqrt(np.mean(np.maximum(var, 0.0), axis=1))


def pixel_sigma_linear(T_cam_marker: np.ndarray, K: np.ndarray, T_marker_obj, points_obj, cov6) -> np.ndarray:
    """Per-frame RMS 2D std (F,) of the projected keypoints from a pose covariance (pinhole, first order)."""
    return pixel_sigma(pose_jacobians(T_cam_marker, K, T_marker_obj, points_obj), cov6)


def _click_information(labels: LabelSet, cameras) -> np.ndarray:
    """Fisher information (6, 6) of the labels' clicks about the pose, per px^2."""
    info = np.zeros((6, 6))
    for f, ks in labels.clicks.frames.items():
        cam = cameras[int(f)]
        ks = sorted(ks)
        G = pose_jacobians(cam.T_cam_marker[None], cam.K, labels.T_marker_obj, labels.model_keypoints[ks])[0]
        info += np.einsum("nai,naj->ij", G, G)
    return info


def ml_pose_covariance(labels: LabelSet, cameras: Mapping[int, io.Camera], sigma_px: float = 2.0) -> np.ndarray:
    """First-order covariance (6, 6) of the refined (maximum-likelihood) pose: ``sigma^2 (G^T G)^-1``.

    ``G`` stacks the pixel Jacobians (:func:`linear_pose_covariance`'s perturbation) of every click.
    """
    return sigma_px**2 * np.linalg.pinv(_click_information(labels, cameras))


def next_frame_to_annotate(labels: LabelSet, cameras: Mapping[int, io.Camera], sigma_px: float = 2.0,
                           exclude: Sequence[int] = (), top: int = 5, max_eval_frames: int = 120) -> list[dict]:
    """Rank frames by how much clicking them would reduce the predicted label uncertainty (first order).

    For refined labels (maximum likelihood), clicking frame c adds the Fisher information of every keypoint
    visible there (:func:`ml_pose_covariance`). For Horn's labels (``refined=False``), clicking frame c adds,
    for every triangulated keypoint visible in c, one more ray to its triangulation; the point covariances
    shrink (:func:`.triangulation_quality.triangulation_covariance`), the Horn pose covariance with them
    (:func:`linear_pose_covariance`). Either way the score is the mean predicted pixel uncertainty over the
    video (click noise only). Returns the current value ``{"frame": None, "sigma_px_after": now}`` and then
    the ``top`` frames as ``{"frame", "sigma_px_after", "reduction_px"}``, best first.
    """
    idx, Q, covs = labels.triangulation.stacked()
    fids = labels.frame_ids
    centres = np.stack([invert_T(T)[:3, 3] for T in labels.T_cam_marker])  # camera centres, marker frame
    eval_sel = np.linspace(0, len(fids) - 1, min(len(fids), max_eval_frames)).round().astype(int)
    Ks = np.stack([cameras[int(f)].K for f in fids])
    focal = 0.5 * (Ks[:, 0, 0] + Ks[:, 1, 1])
    clicked = set(labels.clicks.frames) | {int(f) for f in exclude}
    if labels.refined:
        # Maximum-likelihood pose: clicking frame c adds the information of its visible keypoints.
        info0 = _click_information(labels, cameras)
        G_all = pose_jacobians(labels.T_cam_marker, Ks, labels.T_marker_obj, labels.model_keypoints)
        G_eval = G_all[eval_sel]

        def sigma_of(info):
            return float(np.mean(pixel_sigma(G_eval, sigma_px**2 * np.linalg.pinv(info))))

        now = sigma_of(info0)
        out = []
        for i, f in enumerate(fids):
            if int(f) in clicked or labels.visible[i].sum() < 3:
                continue
            Gi = G_all[i, labels.visible[i]]
            after = sigma_of(info0 + np.einsum("nai,naj->ij", Gi, Gi))
            out.append({"frame": int(f), "sigma_px_after": after, "reduction_px": now - after})
        out.sort(key=lambda d: -d["reduction_px"])
        return [{"frame": None, "sigma_px_after": now, "reduction_px": 0.0}] + out[:top]

    def mean_sigma(point_covs):
        cov6 = linear_pose_covariance(labels.T_marker_obj, labels.model_keypoints[idx], point_covs)
        return float(np.mean(pixel_sigma_linear(labels.T_cam_marker[eval_sel], Ks[eval_sel], labels.T_marker_obj,
                                                 labels.model_keypoints, cov6)))

    # A and B of the sandwich per keypoint, from its clicked frames.
    A, B = [], []
    for k, q in zip(idx, Q, strict=True):
        tk = labels.triangulation.points[int(k)]
        a, b = np.zeros((3, 3)), np.zeros((3, 3))
        for f in tk.frames:
            i = labels.index(f)
            d = q - centres[i]
            r = np.linalg.norm(d)
            P = np.eye(3) - np.outer(d, d) / r**2
            a += P
            b += (sigma_px * r / focal[i]) ** 2 * P
        A.append(a)
        B.append(b)
    A, B = np.array(A), np.array(B)
    now = mean_sigma(covs)
    kp_vis = labels.visible[:, idx]
    out = []
    for i, f in enumerate(fids):
        if int(f) in clicked or not kp_vis[i].any():
            continue
        A2, B2 = A.copy(), B.copy()
        d = Q - centres[i]
        r = np.linalg.norm(d, axis=1)
        P = np.eye(3)[None] - d[:, :, None] * d[:, None, :] / r[:, None, None] ** 2
        m = kp_vis[i]
        A2[m] += P[m]
        B2[m] += (sigma_px * r[m] / focal[i])[:, None, None] ** 2 * P[m]
        Ai = np.linalg.inv(A2)
        after = mean_sigma(Ai @ B2 @ Ai)
        out.append({"frame": int(f), "sigma_px_after": after, "reduction_px": now - after})
    out.sort(key=lambda d: -d["reduction_px"])
    return [{"frame": None, "sigma_px_after": now, "reduction_px": 0.0}] + out[:top]
