"""Beyond the paper: each frame's marker pose graded "found", "partial" or "rejected" with the reason
(:func:`grade_pose`), and ``marker_status.json``, the step's report (every frame's status, reason and reprojection
error, and a summary), which the label step reads to flag frames whose camera pose is unreliable."""

from __future__ import annotations

import numpy as np

__all__ = ["STATUSES", "grade_pose", "marker_status"]

#: A frame's marker-pose status (:class:`helpers.calibration.MarkerPose`).
STATUSES = ("found", "partial", "rejected")


def grade_pose(pose, max_rms_px: float):
    """A "found" MarkerPose with its reprojection RMS (px) becomes "rejected" (its pose dropped) above
    ``max_rms_px`` and "partial" when it saw only part of the board; returns it."""
    if pose.rms_px > max_rms_px:
        pose.status, pose.reason = "rejected", f"reprojection RMS {pose.rms_px:.2f} px > {max_rms_px:g} px"
        pose.T_cam_marker = None
    elif pose.n_corners < pose.n_board:
        pose.status, pose.reason = "partial", f"{pose.n_corners} of {pose.n_board} corners"
    return pose


def marker_status(poses: dict) -> dict:
    """``marker_status.json`` of ``poses`` (frame id -> MarkerPose): ``summary`` (the count of each status, of
    frames and of corrected flips, the median RMS px of the poses) and ``frames`` (frame id -> its ``to_json()``)."""
    counts = {s: sum(p.status == s for p in poses.values()) for s in STATUSES}
    rms = [p.rms_px for p in poses.values() if p.has_pose]
    return {"summary": {**counts, "frames": len(poses), "flipped_corrected": sum(p.flipped for p in poses.values()),
                        "median_rms_px": float(np.median(rms)) if rms else None},
            "frames": {str(fid): p.to_json() for fid, p in sorted(poses.items())}}
