"""Pose errors and the paper's tables (Section IV, Tables I and II).

Per pose: translation error (m), geodesic rotation error (deg) and the signed roll/pitch/yaw of ``R_gt.T @ R_est``
(GUIDE: ``R = Rz(yaw) Ry(pitch) Rx(roll)``, deg). Per validation set (``summarize``): Table I (mean position and
signed RPY error), Table II (peak errors) and medians; frames without a pose count as failures. The scores beyond
the paper (ADD, ADD-S, the 2D error, 5 cm / 5 deg) are ``add_scores``, built on these.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.files import MM_PER_M
from ..core.geometry import as_transform, rotation_error_deg, rpy_from_R

__all__ = ["PAPER_TABLE_I", "PAPER_TABLE_II", "translation_error", "rotation_error", "rpy_error", "PoseErrors",
           "pose_errors", "read_bop_results", "scored_frames", "evaluate_scene", "summarize", "format_tables"]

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


@dataclass
class PoseErrors:
    """The paper's errors of one estimate: ``t_err`` (m), ``r_err`` (geodesic, deg), ``roll``, ``pitch``, ``yaw``
    (signed, deg); or a failure: ``ok`` False, NaN errors, ``reason`` set."""

    im_id: int
    ok: bool
    t_err: float = float("nan")
    r_err: float = float("nan")
    roll: float = float("nan")
    pitch: float = float("nan")
    yaw: float = float("nan")
    reason: str = ""


def pose_errors(T_est, T_gt, im_id: int = -1) -> PoseErrors:
    """The errors of one estimate ``T_est`` (4, 4) against its ground truth ``T_gt`` (``T_est`` None gives a
    failure record)."""
    if T_est is None:
        return PoseErrors(im_id, False, reason="no pose")
    return PoseErrors(im_id, True, translation_error(T_est, T_gt), rotation_error(T_est, T_gt),
                      *map(float, rpy_error(T_est, T_gt)))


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
            t = np.array(parts[5].split(), dtype=np.float64).reshape(3) / MM_PER_M
        except ValueError:
            raise ValueError(f"{path} line {i}: R must hold 9 numbers and t 3 (mm)") from None
        u, _, vt = np.linalg.svd(R)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = u @ vt, t  # the nearest rotation to the printed digits
        rows.append({"scene_id": int(parts[0]), "im_id": int(parts[1]), "obj_id": int(parts[2]),
                     "score": float(parts[3]), "T_cam_obj": T, "time": float(parts[6])})
    return rows


def scored_frames(estimates, scene, obj_id: int = 1, frame_ids=None) -> list[tuple]:
    """The frames of ``scene`` (an ``io.BopScene``) with a ground truth of ``obj_id``: (frame id, T_est (4, 4) or
    None, T_gt (4, 4), its ``io.Camera``) each. ``estimates``: {im_id: T_cam_obj or None} or rows of
    ``read_bop_results`` (the best score per image wins). No estimate: T_est None."""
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
        if gts:
            out.append((fid, est.get(fid), gts[0].T_cam_obj, scene.cameras[fid]))
    return out


def evaluate_scene(estimates, scene, obj_id: int = 1, frame_ids=None) -> list[PoseErrors]:
    """``pose_errors`` of every frame of ``scored_frames`` (same arguments); no estimate: a "no pose" failure."""
    return [pose_errors(T_est, T_gt, im_id=fid) for fid, T_est, T_gt, _ in scored_frames(estimates, scene, obj_id,
                                                                                             frame_ids)]


def summarize(errors: list[PoseErrors]) -> dict:
    """Table I/II figures of ``PoseErrors``: n_frames, n_failed, mean_t / peak_t / median_t (m), mean_rpy (signed),
    mean_abs_rpy, peak_rpy (max |error|), median_r / mean_r (geodesic, deg); NaN where no frame has a pose."""
    n = len(errors)
    ok = [e for e in errors if e.ok]
    s = {"n_frames": n, "n_failed": n - len(ok)}
    if not ok:
        nan, nan3 = float("nan"), [float("nan")] * 3
        return {**s, "mean_t": nan, "peak_t": nan, "median_t": nan, "mean_rpy": nan3, "mean_abs_rpy": nan3,
                "peak_rpy": nan3, "median_r": nan, "mean_r": nan}
    t = np.array([e.t_err for e in ok])
    rpy = np.array([[e.roll, e.pitch, e.yaw] for e in ok])
    r = np.array([e.r_err for e in ok])
    s.update(
        mean_t=float(t.mean()), peak_t=float(t.max()), median_t=float(np.median(t)),
        mean_rpy=rpy.mean(axis=0).tolist(), mean_abs_rpy=np.abs(rpy).mean(axis=0).tolist(),
        peak_rpy=np.abs(rpy).max(axis=0).tolist(), median_r=float(np.median(r)), mean_r=float(r.mean()),
    )
    return s


def format_tables(summaries: dict[str, dict]) -> str:
    """The paper's Tables I and II for each named ``summarize`` summary (e.g. {"BG1 horn": ..., "BG2 horn": ...}),
    with the paper's own row below each one whose name contains BG1 or BG2."""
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
    return "\n".join(lines)
