"""Beyond the paper: Horn's ``T_marker_obj`` refined on the clicks' reprojection error (maximum likelihood), as
``label_scene_full(refine=True)`` (the default) does after the paper's triangulate-then-Horn; the notebook compares
both.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.optimize import least_squares

from ..core import io
from ..core.geometry import R_from_rvec, make_T, project_points, stack_dists

__all__ = ["refine_T_marker_obj"]


def refine_T_marker_obj(T_marker_obj, clicks, cameras: Mapping[int, io.Camera], model_keypoints,
                        max_iter: int = 50) -> np.ndarray:
    """Maximum-likelihood ``T_marker_obj`` under Gaussian click noise: minimise the clicks' reprojection error.

    Starts from Horn's fit and adjusts the 6 pose parameters so the model keypoints, projected with each
    clicked frame's ``T_cam_marker``, K and distortion, land on the clicks (Levenberg-Marquardt, scipy).
    Beyond the paper's triangulate-then-Horn: it uses the rigidity of the model while fitting, so the depth
    uncertainty of each triangulated point no longer enters.
    """
    frames = clicks.frames if hasattr(clicks, "frames") else clicks
    P = np.asarray(model_keypoints, dtype=np.float64)
    T0 = np.asarray(T_marker_obj, dtype=np.float64)
    rows = [(cameras[int(f)], int(k), c) for f, kps in sorted(frames.items()) for k, c in sorted(kps.items())]
    T_co = np.array([cam.T_cam_marker @ T0 for cam, _, _ in rows])  # one row per click
    Ks = np.array([cam.K for cam, _, _ in rows])
    Ds = stack_dists([cam.dist for cam, _, _ in rows])
    Pk = P[[k for _, k, _ in rows]]
    uv = np.array([c for _, _, c in rows])

    def residuals(x):
        # Perturbation in the object frame, about the model origin: X_obj' = R(x[:3]) X_obj + x[3:].
        Xo = Pk @ R_from_rvec(x[:3]).T + x[3:]
        Xc = np.einsum("cij,cj->ci", T_co[:, :3, :3], Xo) + T_co[:, :3, 3]
        return (project_points(Xc[:, None], Ks, Ds, behind="nan")[:, 0] - uv).ravel()

    sol = least_squares(residuals, np.zeros(6), method="lm", max_nfev=max_iter * 7,
                        x_scale=[1, 1, 1, 0.01, 0.01, 0.01])
    return T0 @ make_T(R_from_rvec(sol.x[:3]), sol.x[3:])
