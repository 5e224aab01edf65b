"""Beyond the paper: the usual 6-DoF pose scores besides its position and roll/pitch/yaw errors.

ADD and ADD-S (Hinterstoisser et al. 2012; m, pass below ADD_FRACTION x the model diameter), the mean 2D
projection error of the model points (px, pass below PROJ_PX) and 5 cm / 5 deg (CM_DEG), added to the paper's
errors and tables of ``metrics``: ``pose_scores`` (one estimate), ``scene_scores`` (a scene), ``summarize_scores``
(the paper's summary plus the pass rates) and ``score_tables`` (Tables I and II plus ``rates_table``). These are
what ``python -m helpers evaluate``, the demo and notebook 06 report.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from ..core.geometry import as_points, project_points, transform_points
from .metrics import PoseErrors, format_tables, pose_errors, scored_frames, summarize

__all__ = ["ADD_FRACTION", "PROJ_PX", "CM_DEG", "model_points", "model_diameter", "add_error", "adds_error",
           "projection_error", "PoseScores", "pose_scores", "scene_scores", "pass_rates", "summarize_scores",
           "rates_table", "score_tables"]

#: Pass thresholds: ADD(-S) below ADD_FRACTION x the diameter, 2D error below PROJ_PX, CM_DEG (m, deg).
ADD_FRACTION, PROJ_PX, CM_DEG = 0.1, 5.0, (0.05, 5.0)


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


@dataclass
class PoseScores(PoseErrors):
    """``metrics.PoseErrors`` plus ``add``, ``adds`` (m) and ``proj`` (px); NaN for a failure."""

    add: float = float("nan")
    adds: float = float("nan")
    proj: float = float("nan")


def pose_scores(T_est, T_gt, points, K, dist=None, im_id: int = -1) -> PoseScores:
    """The paper's errors (``metrics.pose_errors``) and the scores of one estimate; ``points`` (M, 3) m, object
    frame (``model_points``), ``K``, ``dist``: the frame's camera. ``T_est`` None gives a failure record."""
    e = pose_errors(T_est, T_gt, im_id)
    if T_est is None:
        return PoseScores(**vars(e))
    return PoseScores(**vars(e), add=add_error(T_est, T_gt, points), adds=adds_error(T_est, T_gt, points),
                      proj=projection_error(T_est, T_gt, points, K, dist))


def scene_scores(estimates, scene, points, obj_id: int = 1, frame_ids=None) -> list[PoseScores]:
    """``pose_scores`` of every frame of ``metrics.scored_frames`` (``estimates``, ``scene``, ``obj_id``,
    ``frame_ids`` as there) with the model ``points`` (M, 3); no estimate: a "no pose" failure."""
    return [pose_scores(T_est, T_gt, points, cam.K, cam.dist, im_id=fid)
            for fid, T_est, T_gt, cam in scored_frames(estimates, scene, obj_id, frame_ids)]


def pass_rates(ok, n_frames: int, diameter: float) -> dict:
    """The fractions of ``n_frames`` that ``ok``, the ``PoseScores`` of the frames with a pose, pass (failures
    count as misses): add_rate, adds_rate (< ADD_FRACTION x ``diameter``), proj_rate, cm_deg_rate."""
    thr, n = ADD_FRACTION * diameter, max(n_frames, 1)  # no frames: rates of 0
    return {"add_rate": sum(e.add < thr for e in ok) / n, "adds_rate": sum(e.adds < thr for e in ok) / n,
            "proj_rate": sum(e.proj < PROJ_PX for e in ok) / n,
            "cm_deg_rate": sum(e.t_err < CM_DEG[0] and e.r_err < CM_DEG[1] for e in ok) / n}


def summarize_scores(scores: list[PoseScores], diameter: float) -> dict:
    """``metrics.summarize`` of ``scores`` with the model ``diameter`` (m) after its counts and the
    ``pass_rates`` at its end."""
    s = summarize(scores)
    counts = {"n_frames": s.pop("n_frames"), "n_failed": s.pop("n_failed"), "diameter": float(diameter)}
    return {**counts, **s, **pass_rates([e for e in scores if e.ok], len(scores), diameter)}


def rates_table(summaries: dict[str, dict]) -> list[str]:
    """Lines of the pass rates, medians and failures of each named ``summarize_scores`` summary."""
    lines = ["Pass rates (failures count as misses)  ADD-0.1d  ADD-S-0.1d  2D<5px  5cm5deg  median t (m)  "
             "median rot (deg)  failed/frames"]
    for name, s in summaries.items():
        lines.append(f"  {name:<30}         {100 * s['add_rate']:6.1f}%   {100 * s['adds_rate']:6.1f}%  "
                     f"{100 * s['proj_rate']:6.1f}%  {100 * s['cm_deg_rate']:6.1f}%   {s['median_t']:10.4f}  "
                     f"{s['median_r']:14.3f}     {s['n_failed']}/{s['n_frames']}")
    return lines


def score_tables(summaries: dict[str, dict]) -> str:
    """``metrics.format_tables`` (the paper's Tables I and II) of ``summarize_scores`` summaries, then
    ``rates_table``."""
    return "\n".join([format_tables(summaries), *rates_table(summaries)])
