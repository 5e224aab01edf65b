"""Beyond the paper: the usual 6-DoF pose scores besides its position and roll/pitch/yaw errors.

ADD and ADD-S (Hinterstoisser et al. 2012; m, pass below ADD_FRACTION x the model diameter), the mean 2D
projection error of the model points (px, pass below PROJ_PX) and 5 cm / 5 deg (CM_DEG). ``metrics.pose_errors``
and ``metrics.summarize`` include them; ``rates_table`` is the last table of ``metrics.format_tables``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..core.geometry import as_points, project_points, transform_points

__all__ = ["ADD_FRACTION", "PROJ_PX", "CM_DEG", "add_error", "adds_error", "projection_error", "pass_rates",
           "rates_table"]

#: Pass thresholds: ADD(-S) below ADD_FRACTION x the diameter, 2D error below PROJ_PX, CM_DEG (m, deg).
ADD_FRACTION, PROJ_PX, CM_DEG = 0.1, 5.0, (0.05, 5.0)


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


def pass_rates(ok, n_frames: int, diameter: float) -> dict:
    """The fractions of ``n_frames`` that ``ok``, the ``metrics.PoseErrors`` of the frames with a pose, pass
    (failures count as misses): add_rate, adds_rate (< ADD_FRACTION x ``diameter``), proj_rate, cm_deg_rate."""
    thr, n = ADD_FRACTION * diameter, max(n_frames, 1)  # no frames: rates of 0
    return {"add_rate": sum(e.add < thr for e in ok) / n, "adds_rate": sum(e.adds < thr for e in ok) / n,
            "proj_rate": sum(e.proj < PROJ_PX for e in ok) / n,
            "cm_deg_rate": sum(e.t_err < CM_DEG[0] and e.r_err < CM_DEG[1] for e in ok) / n}


def rates_table(summaries: dict[str, dict]) -> list[str]:
    """Lines of the pass rates, medians and failures of each named ``metrics.summarize`` summary."""
    lines = ["Pass rates (failures count as misses)  ADD-0.1d  ADD-S-0.1d  2D<5px  5cm5deg  median t (m)  "
             "median rot (deg)  failed/frames"]
    for name, s in summaries.items():
        lines.append(f"  {name:<30}         {100 * s['add_rate']:6.1f}%   {100 * s['adds_rate']:6.1f}%  "
                     f"{100 * s['proj_rate']:6.1f}%  {100 * s['cm_deg_rate']:6.1f}%   {s['median_t']:10.4f}  "
                     f"{s['median_r']:14.3f}     {s['n_failed']}/{s['n_frames']}")
    return lines
