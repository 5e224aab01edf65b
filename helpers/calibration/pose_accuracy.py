"""Beyond the paper: estimated marker poses against known ones (the twin's truth, a reference calibration)."""

from __future__ import annotations

import numpy as np

from ..core.geometry import invert_T, rotation_error_deg
from .markers import MarkerPose

__all__ = ["pose_errors"]


def pose_errors(estimated: dict, truth: dict) -> dict:
    """Errors of estimated ``T_cam_marker`` (frame id -> MarkerPose or (4, 4)) against ``truth`` (frame id ->
    (4, 4) or Camera) over frames with both: ``frame_ids``, ``t_err_m``, ``r_err_deg`` (geodesic) and
    ``center_err_m`` (camera centre in the marker frame), each (M,)."""
    fids, te, re, ce = [], [], [], []
    for fid, e in sorted(estimated.items()):
        T_e = e.T_cam_marker if isinstance(e, MarkerPose) else e
        if isinstance(e, MarkerPose) and not e.has_pose:
            continue
        g = truth.get(fid)
        T_g = getattr(g, "T_cam_marker", g)
        if T_e is None or T_g is None:
            continue
        fids.append(fid)
        te.append(float(np.linalg.norm(T_e[:3, 3] - T_g[:3, 3])))
        re.append(rotation_error_deg(T_g[:3, :3], T_e[:3, :3]))
        ce.append(float(np.linalg.norm(invert_T(T_e)[:3, 3] - invert_T(T_g)[:3, 3])))
    return {"frame_ids": np.array(fids, dtype=int), "t_err_m": np.array(te), "r_err_deg": np.array(re),
            "center_err_m": np.array(ce)}
