"""Pose errors and the paper's tables (Section IV, Tables I and II).

Per pose: translation error (m), geodesic rotation error (deg), the signed roll/pitch/yaw of ``R_gt.T @ R_est``
(GUIDE: ``R = Rz(yaw) Ry(pitch) Rx(roll)``, deg), ADD and ADD-S (m; pass below 0.1 x the model diameter), the mean
2D projection error of the model points (px; pass below 5 px) and 5 cm / 5 deg. Per validation set
(``summarize``): Table I (mean position and signed RPY error), Table II (peak errors), medians and pass rates.
Frames without a pose count as failures in every rate. ``python -m helpers evaluate RESULTS.csv SCENE``.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from ..core import io
from ..core.config import DATA_SAMPLES
from ..core.geometry import as_points, as_transform, project_points, rotation_error_deg, rpy_from_R, transform_points

__all__ = ["PAPER_TABLE_I", "PAPER_TABLE_II", "translation_error", "rotation_error", "rpy_error", "add_error",
           "adds_error", "projection_error", "model_points", "model_diameter", "PoseErrors", "pose_errors",
           "read_bop_results", "evaluate_scene", "summarize", "format_tables", "main"]

#: The paper's Table I (average errors): position (m) and roll, pitch, yaw (deg), per validation set.
PAPER_TABLE_I = {"BG1": (0.03, (-2.275, -3.266, 0.944)), "BG2": (0.027, (-3.357, 9.561, 1.53))}
#: The paper's Table II (peak errors).
PAPER_TABLE_II = {"BG1": (0.036, (8.723, 10.364, 5.206)), "BG2": (0.033, (7.084, 11.057, 3.437))}

#: Pass thresholds: ADD(-S) below ADD_FRACTION x the diameter, 2D error below PROJ_PX, CM_DEG (m, deg).
ADD_FRACTION, PROJ_PX, CM_DEG = 0.1, 5.0, (0.05, 5.0)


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


def add_error(T_est, T_gt, points) -> float:
    """ADD (m): mean distance between model points (M, 3) moved by the two poses."""
    P = as_points(points, "points")
    return float(np.mean(np.linalg.norm(transform_points(T_est, P) - transform_points(T_gt, P), axis=1)))


def adds_error(T_est, T_gt, points) -> float:
    """ADD-S (m): mean distance from each point under the GT pose to the closest point under the estimate."""
    P = as_points(points, "points")
    d, _ = cKDTree(transform_points(T_est, P)).query(transform_points(T_gt, P))
    return float(np.mean(d))


def projection_error(T_est, T_gt, points, K, dist=None) -> float:
    """Mean 2D distance (px) between the model points projected with the two poses (inf if behind camera)."""
    P = as_points(points, "points")
    Pe, Pg = transform_points(T_est, P), transform_points(T_gt, P)
    if np.any(Pe[:, 2] <= 0) or np.any(Pg[:, 2] <= 0):
        return float("inf")
    return float(np.mean(np.linalg.norm(project_points(Pe, K, dist) - project_points(Pg, K, dist), axis=1)))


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
    """Table I/II figures and pass rates of ``PoseErrors``: n_frames, n_failed, mean_t / peak_t / median_t (m),
    mean_rpy (signed), mean_abs_rpy, peak_rpy (max |error|), median_r / mean_r (geodesic, deg), and the rates over
    all frames (failures count as misses): add_rate, adds_rate (< 0.1 x ``diameter``), proj_rate, cm_deg_rate."""
    n = len(errors)
    ok = [e for e in errors if e.ok]
    s = {"n_frames": n, "n_failed": n - len(ok), "diameter": float(diameter)}
    if not ok:
        nan, nan3 = float("nan"), [float("nan")] * 3
        return {**s, "mean_t": nan, "peak_t": nan, "median_t": nan, "mean_rpy": nan3, "mean_abs_rpy": nan3,
                "peak_rpy": nan3, "median_r": nan, "mean_r": nan, "add_rate": 0.0, "adds_rate": 0.0,
                "proj_rate": 0.0, "cm_deg_rate": 0.0}
    t = np.array([e.t_err for e in ok])
    rpy = np.array([[e.roll, e.pitch, e.yaw] for e in ok])
    r = np.array([e.r_err for e in ok])
    thr = ADD_FRACTION * diameter
    s.update(
        mean_t=float(t.mean()), peak_t=float(t.max()), median_t=float(np.median(t)),
        mean_rpy=rpy.mean(axis=0).tolist(), mean_abs_rpy=np.abs(rpy).mean(axis=0).tolist(),
        peak_rpy=np.abs(rpy).max(axis=0).tolist(), median_r=float(np.median(r)), mean_r=float(r.mean()),
        add_rate=sum(e.add < thr for e in ok) / n, adds_rate=sum(e.adds < thr for e in ok) / n,
        proj_rate=sum(e.proj < PROJ_PX for e in ok) / n,
        cm_deg_rate=sum(e.t_err < CM_DEG[0] and e.r_err < CM_DEG[1] for e in ok) / n,
    )
    return s


def _paper_key(name: str) -> str | None:
    return next((k for k in ("BG1", "BG2") if k.lower() in name.lower()), None)


def format_tables(summaries: dict[str, dict]) -> str:
    """The paper's Tables I and II for each named summary (e.g. {"BG1 horn": ..., "BG2 horn": ...}), with the
    paper's own row below each one whose name contains BG1 or BG2, then pass rates and failures."""
    def rpy(v):
        return ", ".join(f"{x:7.3f}" for x in v)

    lines = ["Table I  (average errors)        position (m)   roll, pitch, yaw (deg; signed mean)   mean |RPY| (deg)"]
    for name, s in summaries.items():
        lines.append(f"  {name:<30} {s['mean_t']:10.4f}     {rpy(s['mean_rpy'])}        {rpy(s['mean_abs_rpy'])}")
        k = _paper_key(name)
        if k:
            lines.append(f"  {'  paper ' + k:<30} {PAPER_TABLE_I[k][0]:10.4f}     {rpy(PAPER_TABLE_I[k][1])}")
    lines.append("Table II (peak errors)           position (m)   roll, pitch, yaw (deg; max |error|)")
    for name, s in summaries.items():
        lines.append(f"  {name:<30} {s['peak_t']:10.4f}     {rpy(s['peak_rpy'])}")
        k = _paper_key(name)
        if k:
            lines.append(f"  {'  paper ' + k:<30} {PAPER_TABLE_II[k][0]:10.4f}     {rpy(PAPER_TABLE_II[k][1])}")
    lines.append("Pass rates (failures count as misses)  ADD-0.1d  ADD-S-0.1d  2D<5px  5cm5deg  median t (m)  "
                 "median rot (deg)  failed/frames")
    for name, s in summaries.items():
        lines.append(f"  {name:<30}         {100 * s['add_rate']:6.1f}%   {100 * s['adds_rate']:6.1f}%  "
                     f"{100 * s['proj_rate']:6.1f}%  {100 * s['cm_deg_rate']:6.1f}%   {s['median_t']:10.4f}  "
                     f"{s['median_r']:14.3f}     {s['n_failed']}/{s['n_frames']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m helpers evaluate", description="Score a BOP19 results CSV against "
                                "a scene's ground truth; print the paper's Tables I and II.")
    p.add_argument("results", type=Path, help="BOP19 results CSV (python -m helpers estimate)")
    p.add_argument("scene", type=Path, help="BOP scene folder with scene_gt.json")
    p.add_argument("--mesh", type=Path, default=None, help="model mesh (default data_samples/models/obj_<id>.ply)")
    p.add_argument("--obj-id", type=int, default=1)
    p.add_argument("--json", type=Path, default=None, help="also write the summary and per-frame errors as JSON")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)

    scene = io.BopScene(args.scene)
    mesh_path = args.mesh or DATA_SAMPLES / "models" / f"obj_{args.obj_id:06d}.ply"
    pts = model_points(io.read_mesh(mesh_path))
    info_path = mesh_path.parent / "models_info.json"
    info = io.read_models_info(info_path).get(args.obj_id, {}) if info_path.is_file() else {}
    diameter = float(info.get("diameter") or model_diameter(pts))
    errors = evaluate_scene(read_bop_results(args.results), scene, pts, args.obj_id)
    summary = summarize(errors, diameter)
    print(format_tables({f"{scene.root.name} ({args.results.stem})": summary}))
    failed = [e.im_id for e in errors if not e.ok]
    if failed:
        print(f"frames without a pose ({len(failed)}): {failed[:20]}{' ...' if len(failed) > 20 else ''}")
    if args.json is not None:
        io.write_json(args.json, {"summary": summary, "frames": [asdict(e) for e in errors]}, overwrite=args.overwrite)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
