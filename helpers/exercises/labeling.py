"""Graders for notebook 03 (triangulate and label): Eq. 3 and Horn's quaternion matrix."""

from __future__ import annotations

import numpy as np

from ..core import geometry, procrustes
from ..labeling import triangulation
from ._common import run_check

__all__ = ["check_triangulate_rays", "check_horn_matrix"]


def check_triangulate_rays(fn) -> bool:
    """``fn(origins, directions)`` must return the point (3,) closest to the N rays (Eq. 3).

    ``origins`` (N, 3) are camera centres, ``directions`` (N, 3) unit ray directions, both in one frame.
    """
    rng = np.random.default_rng(30)
    cases = []
    for n in (2, 3, 5, 8):
        X = rng.uniform(-0.1, 0.1, 3)
        O = rng.normal(size=(n, 3)) * 0.5 + [0.0, 0.0, -0.8]
        D = X - O + rng.normal(scale=0.01, size=(n, 3))  # rays that nearly meet
        cases.append((O, D / np.linalg.norm(D, axis=1, keepdims=True)))
    return run_check("triangulate_rays", fn, lambda O, D: triangulation.triangulate_rays(O, D)[0], cases, atol=1e-8)


def check_horn_matrix(fn) -> bool:
    """``fn(S)`` must return Horn's symmetric 4x4 matrix N of the 3x3 cross-covariance ``S = sum_i p_i q_i^T``
    (centred points), whose top eigenvector is the quaternion (w, x, y, z) of the rotation taking p to q."""
    rng = np.random.default_rng(31)
    cases = []
    for _ in range(3):
        P = rng.normal(size=(6, 3))
        R = geometry.R_from_quat(rng.normal(size=4))
        Q = P @ R.T + rng.normal(scale=0.01, size=P.shape)
        Pc, Qc = P - P.mean(0), Q - Q.mean(0)
        cases.append((Pc.T @ Qc,))
    return run_check("horn_matrix", fn, procrustes.horn_quaternion_matrix, cases, atol=1e-9)
