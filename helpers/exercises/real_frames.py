"""Graders for notebook 07 (real frames): where a rearranged video splits into captures."""

from __future__ import annotations

import numpy as np

from ..core import geometry
from ..labeling import ground_truth
from ._common import run_check

__all__ = ["check_arrangement_starts"]


def check_arrangement_starts(fn) -> bool:
    """``fn(T_marker_obj, tol_mm, tol_deg)`` must return the indices (S,) of the poses (F, 4, 4), metres, that
    start a new arrangement: 0, and each pose that moved more than ``tol_mm`` or turned more than ``tol_deg``
    from the previous one."""
    rng = np.random.default_rng(70)
    cases = []
    for n, jumps in ((6, [3]), (12, [2, 7, 8]), (5, [])):
        T, poses = geometry.make_T(np.eye(3), [0.1, 0.0, 0.0]), []
        for i in range(n):
            if i in jumps:  # a move of 1-3 cm or a turn of 3-10 degrees
                if rng.random() < 0.5:
                    T = geometry.make_T(T[:3, :3], T[:3, 3] + rng.uniform(0.01, 0.03) * rng.choice([-1, 1], 3))
                else:
                    T = geometry.make_T(geometry.R_from_rpy(0, 0, np.radians(rng.uniform(3, 10))) @ T[:3, :3], T[:3, 3])
            jitter = geometry.make_T(geometry.R_from_rpy(*rng.normal(scale=np.radians(0.1), size=3)),
                                     rng.normal(scale=0.0004, size=3))  # ground truth's own noise: no cut
            poses.append(T @ jitter)
        cases.append((np.stack(poses), 5.0, 2.0))
    return run_check("arrangement_starts", fn, ground_truth.arrangement_starts, cases, atol=0)
