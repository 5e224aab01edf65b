"""Pose errors and the paper's tables (Section IV, Tables I and II).

Per pose: translation error (m), geodesic rotation error (deg), the signed roll/pitch/yaw of ``R_gt.T @ R_est``
(GUIDE: ``R = Rz(yaw) Ry(pitch) Rx(roll)``, deg), and (beyond the paper, ``add_scores``) ADD, ADD-S, the 2D
projection error and 5 cm / 5 deg. Per validation set (``summarize``): Table I (mean position and signed RPY
error), Table II (peak errors), medians and pass rates; frames without a pose count as failures in every rate.
``python -m helpers evaluate`` is ``cli.main_evaluate``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.distance import pdist

from ..core import io
from ..core.geometry import as_points, as_transform, rotation_error_deg, rpy_from_R
from .add_scores import add_error, adds_error, pass_rates, projection_error, rates_table

__all__ = ["PAPER_TABLE_I", "PAPER_TABLE_II", "translation_error", "rotation_error", "rpy_error", "model_points",
           "model_diameter", "PoseErrors", "pose_errors", "read_bop_results", "evaluate_scene", "summarize",
           "format_tables"]

#: The paper's Table I (average errors): position (m) and roll, pitch, yaw (deg), per validation set.
PAPER_TABLE_I = {"BG1": (0.03, (-2.275, -3.266, 0.944)), "BG2": (0.027, (-3.357, 9.561, 1.53))}
#: The paper's Table II (peak errors).
PAPER_TABLE_II = {"BG1": (0.036, (8.723, 10.364, 5.206)), "BG2": (0.033, (7.084, 11.057, 3.437))}


def translation_error(T_est, T_gt) -> float:
    """|t_est - t_gt| in metres."""
    return float(np.linalg.norm(as_transform(T_est, "T_est")[:3, 3] - as_transform(T_gt, "T_gt")[:3, 3]))


def rotation_error(T_est, T_gt) -> float:
    """Geodesic angle (deg) of ``R_gt.T @ R_est``."""
    return rotation_error_deg(as_transform(T_gt, "T_gt")[:3, :3], as_transform(T_est, "T_est")[:3, :3])


def rpy_error(T_est, T_gt) -> np.ndarray:
    """Signed roll, pitch, yaw (deg, (3,)) of the error rotation ``R_gt.T @ R_est`` (R = Rz Ry Rx)."""
    R_err = as_transform(T_gt, "T_gt")[:3, :3].T @ as_transform(T_est, "T_est")[:3, :3]
    u, _, vt = np.linalg.svd(R_err)  # re-orthonormalise the product against rounding
    return np.degrees(rpy_from_R(u @ vt))


def model_points(mesh, max_points: int = 3000, seed: int = 0) -> np.ndarray:
    """Model points for ADD (metres, (M, 3)): the mesh vertices, a reproducible subset if there are more."""
    V = np.asarray(mesh.vertices, dtype=np.float64)
    if V.shape[0] > max_points:
        V = V[np.random.default_rng(seed).choice(V.shape[0], max_points, replace=False)]
    return V


def model_diameter(points) -> float:
    """Largest distance between two points (M, 3) (m)."""
    P = as_points(points, "points")
    return float(pdist(P).max()) if P.shape[0] > 1 else 0.0


@dataclass
class PoseErrors:
    """All errors of one estimate (m, deg, px), or a failure: ``ok`` False, NaN errors, ``reason`` set."""

    im_id: int
    ok: bool
    t_err: float = float("nan")
    r_err: float = float("nan")
    roll: float = float("nan")
    pitch: float = float("nan")
    yaw: float = float("nan")
    add: float = float("nan")
    adds: float = float("nan")
    proj: float = float("nan")
    reason: str = ""


def pose_errors(T_est, T_gt, points, K, dist=None, im_id: int = -1) -> PoseErrors:
    """Every error of one estimate against its ground truth (``T_est`` None gives a failure record)."""
    if T_est is None:
        return PoseErrors(im_id, False, reason="no pose")
    return PoseErrors(im_id, True, translation_error(T_est, T_gt), rotation_error(T_est, T_gt),
                      *map(float, rpy_error(T_est, T_gt)), add_error(T_est, T_gt, points),
                      adds_error(T_est, T_gt, points), projection_error(T_est, T_gt, points, K, dist))


def read_bop_results(path) -> list[dict]:
    """Read a BOP19 results CSV: dicts with scene_id, im_id, obj_id, score, T_cam_obj (4, 4, metres), time."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    lines = [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
    if not lines or lines[0].replace(" ", "") != "scene_id,im_id,obj_id,score,R,t,time":
        raise ValueError(f"{path}: expected the BOP19 header 'scene_id,im_id,obj_id,score,R,t,time'")
    rows = []
    for i, ln in enumerate(lines[1:], start=2):
        parts = ln.split(",")
        if len(parts) != 7:
            raise ValueError(f"{path} line {i}: expected 7 comma-separated fields; got {len(parts)}")
        try:
            R = np.array(parts[4].split(), dtype=np.float64).reshape(3, 3)
            t = np.array(parts[5].split(), dtype=np.float64).reshape(3) / io.MM_PER_M
        except ValueError:
            raise ValueError(f"{path} line {i}: R must hold 9 numbers and t 3 (mm)") from None
        u, _, vt = np.linalg.svd(R)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = u @ vt, t  # the nearest rotation to the printed digits
        rows.append({"scene_id": int(parts[0]), "im_id": int(parts[1]), "obj_id": int(parts[2]),
                     "score": float(parts[3]), "T_cam_obj": T, "time": float(parts[6])})
    return rows


def evaluate_scene(estimates, scene, points, obj_id: int = 1, frame_ids=None) -> list[PoseErrors]:
    """Errors for every ground-truth frame of ``scene`` (an ``io.BopScene``); ``estimates``: {im_id: T_cam_obj
    or None} or rows of ``read_bop_results`` (the best score per image wins). No estimate: a "no pose" failure."""
    if scene.gt is None:
        raise FileNotFoundError(f"{scene.root / 'scene_gt.json'} does not exist: no ground truth to score against")
    est = dict(estimates) if isinstance(estimates, dict) else {}
    if not isinstance(estimates, dict):  # the first of the best-scored rows of each image
        for r in sorted((r for r in estimates if int(r["obj_id"]) == obj_id), key=lambda r: -r["score"]):
            est.setdefault(r["im_id"], r["T_cam_obj"])
    fids = scene.frame_ids if frame_ids is None else list(frame_ids)
    out = []
    for fid in fids:
        gts = [g for g in scene.gt.get(fid, []) if g.obj_id == obj_id]
        if not gts:
            continue
        cam = scene.cameras[fid]
        out.append(pose_errors(est.get(fid), gts[0].T_cam_obj, points, cam.K, cam.dist, im_id=fid))
    return out


def summarize(errors: list[PoseErrors], diameter: float) -> dict:
    """Table I/II figures of ``PoseErrors``: n_frames, n_failed, mean_t / peak_t / median_t (m), mean_rpy (signed),
    mean_abs_rpy, peak_rpy (max |error|), median_r / mean_r (geodesic, deg), and ``add_scores.pass_rates``."""
    n = len(errors)
    ok = [e for e in errors if e.ok]
    s = {"n_frames": n, "n_failed": n - len(ok), "diameter": float(diameter)}
    if not ok:
        nan, nan3 = float("nan"), [float("nan")] * 3
        return {**s, "mean_t": nan, "peak_t": nan, "median_t": nan, "mean_rpy": nan3, "mean_abs_rpy": nan3,
                "peak_rpy": nan3, "median_r": nan, "mean_r": nan, **pass_rates(ok, n, diameter)}
    t = np.array([e.t_err for e in ok])
    rpy = np.array([[e.roll, e.pitch, e.yaw] for e in ok])
    r = np.array([e.r_err for e in ok])
    s.update(
        mean_t=float(t.mean()), peak_t=float(t.max()), median_t=float(np.median(t)),
        mean_rpy=rpy.mean(axis=0).tolist(), mean_abs_rpy=np.abs(rpy).mean(axis=0).tolist(),
        peak_rpy=np.abs(rpy).max(axis=0).tolist(), median_r=float(np.median(r)), mean_r=float(r.mean()),
        **pass_rates(ok, n, diameter),
    )
    return s


def format_tables(summaries: dict[str, dict]) -> str:
    """The paper's Tables I and II for each named summary (e.g. {"BG1 horn": ..., "BG2 horn": ...}), with the
    paper's own row below each one whose name contains BG1 or BG2, then ``add_scores.rates_table``."""
    def rpy(v):
        return ", ".join(f"{x:7.3f}" for x in v)

    lines = []
    for title, t, angles, paper in (
        ("Table I  (average errors)        position (m)   roll, pitch, yaw (deg; signed mean)   mean |RPY| (deg)",
         "mean_t", "mean_rpy", PAPER_TABLE_I),
        ("Table II (peak errors)           position (m)   roll, pitch, yaw (deg; max |error|)",
         "peak_t", "peak_rpy", PAPER_TABLE_II),
    ):
        lines.append(title)
        for name, s in summaries.items():
            mean_abs = f"        {rpy(s['mean_abs_rpy'])}" if paper is PAPER_TABLE_I else ""
            lines.append(f"  {name:<30} {s[t]:10.4f}     {rpy(s[angles])}{mean_abs}")
            k = next((k for k in paper if k.lower() in name.lower()), None)  # the paper's row for BG1 / BG2
            if k:
                lines.append(f"  {'  paper ' + k:<30} {paper[k][0]:10.4f}     {rpy(paper[k][1])}")
    lines += rates_table(summaries)
    return "\n".join(lines)
