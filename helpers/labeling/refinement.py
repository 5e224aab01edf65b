"""Beyond the paper: refine Horn's ``T_marker_obj`` on the clicks' reprojection error (maximum likelihood).

``label_scene(refine=True)`` (the default) uses it after the paper's triangulate-then-Horn; the notebook
compares both.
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
    uncertainty of each triangulated point no longer enters; the notebook compares both.
    """
    frames = clicks.frames if hasattr(clicks, "frames") else clicks
    P = np.asarray(model_keypoints, dtype=np.float64)
    T0 = np.asarray(T_marker_obj, dtype=np.float64)
    T_co, Ks, Ds, Pk, uv = [], [], [], [], []
    for f, kps in sorted(frames.items()):
        cam = cameras[int(f)]
        for k, c in sorted(kps.items()):
            T_co.append(cam.T_cam_marker @ T0)
            Ks.append(cam.K)
            Ds.append(cam.dist)
            Pk.append(P[int(k)])
            uv.append(c)
    T_co, Ks, Pk, uv = (np.array(a) for a in (T_co, Ks, Pk, uv))
    Ds = stack_dists(Ds)

    def residuals(x):
        # Perturbation in the object frame, about the model origin: X_obj' = R(x[:3]) X_obj + x[3:].
        Xo = Pk @ R_from_rvec(x[:3]).T + x[3:]
        Xc = np.einsum("cij,cj->ci", T_co[:, :3, :3], Xo) + T_co[:, :3, 3]
        return (project_points(Xc[:, None], Ks, Ds, behind="nan")[:, 0] - uv).ravel()

    sol = least_squares(residuals, np.zeros(6), method="lm", max_nfev=max_iter * 7,
                        x_scale=[1, 1, 1, 0.01, 0.01, 0.01])
    return T0 @ make_T(R_from_rvec(sol.x[:3]), sol.x[3:])
