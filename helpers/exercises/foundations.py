"""Graders for notebook 00 (conventions)."""

from __future__ import annotations

import numpy as np

from ..core import geometry
from ._common import run_check

__all__ = ["check_compose_transforms", "check_project_points"]


def check_compose_transforms(fn) -> bool:
    """``fn(T_cam_marker, T_marker_obj)`` must return T_cam_obj (4, 4)."""
    rng = np.random.default_rng(0)
    cases = []
    for _ in range(3):
        T1 = geometry.make_T(geometry.R_from_rpy(*rng.uniform(-3, 3, 3)), rng.normal(size=3))
        T2 = geometry.make_T(geometry.R_from_rpy(*rng.uniform(-3, 3, 3)), rng.normal(size=3))
        cases.append((T1, T2))
    return run_check("compose_transforms", fn, lambda a, b: a @ b, cases)


def check_project_points(fn) -> bool:
    """``fn(P_cam, K)`` must return pixels (N, 2) of points (N, 3) for an ideal pinhole camera."""
    rng = np.random.default_rng(1)
    K = np.array([[600.0, 0, 320], [0, 610.0, 240], [0, 0, 1]])
    cases = [(np.c_[rng.uniform(-0.2, 0.2, (5, 2)), rng.uniform(0.5, 2, 5)], K) for _ in range(3)]
    return run_check("project_points", fn, lambda P, K: geometry.project_points(P, K), cases)
