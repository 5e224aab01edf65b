"""Beyond the paper: the marker poses as the pipeline runs them (``python -m helpers marker-poses``).

The paper's functions (:mod:`.markers`) with the guards and reports of the other modules: ChArUco boards
(:mod:`.charuco`), a cornerSubPix window clear of the neighbouring corners (:mod:`.calibration_options`), the
180-degree flip of a checkerboard's corner order settled by the board's colors and the neighbouring frames
(:mod:`.board_orientation`), each frame graded "found", "partial" or "rejected" and ``marker_status.json``
(:mod:`.marker_status`).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from ..core import io
from .board_orientation import orient_corners, resolve_orientations
from .calibration_options import detect_chessboard_clamped
from .charuco import charuco_board_from_marker, charuco_object_points, charuco_view
from .marker_status import grade_pose, marker_status
from .markers import MarkerPose, board_pose, marker_object_points, scene_images, scene_marker, write_marker_poses

__all__ = ["marker_object_points_checked", "estimate_frame_pose_checked", "estimate_poses_checked",
           "estimate_scene_poses_checked", "write_marker_poses_checked"]


def marker_object_points_checked(marker: io.Marker) -> np.ndarray:
    """All inner corners of the marker's board in the marker frame, (N, 3) metres, in id / detection order: a
    checkerboard (:func:`marker_object_points`) or a ChArUco board."""
    if marker.type == "charuco":
        return charuco_object_points(charuco_board_from_marker(marker))
    return marker_object_points(marker)


def estimate_frame_pose_checked(image, marker: io.Marker, K, dist=None, frame_id: int = 0, max_rms_px: float = 2.0,
                                min_corners: int = 6, method: str = "auto") -> MarkerPose:
    """Detect the board in one image and estimate ``T_cam_marker``; returns a MarkerPose with a status.

    :func:`helpers.calibration.estimate_frame_pose` for a checkerboard (its cornerSubPix window clamped) or a
    ChArUco board (at least ``min_corners``). A checkerboard's corner order is checked against the square colors
    (``marker.extra["first_square"]``, default "black", :func:`orient_corners`); where they cannot decide,
    :func:`resolve_orientations` settles it from the neighbours. :func:`grade_pose` rejects a pose above
    ``max_rms_px`` and marks part of a board "partial".
    """
    if marker.type == "charuco":
        board = charuco_board_from_marker(marker)
        n_board = len(charuco_object_points(board))
        c, P, ids = charuco_view(image, board)
    elif marker.type == "checkerboard":
        P, ids = marker_object_points(marker), None
        n_board = len(P)
        c, _ = detect_chessboard_clamped(image, marker.inner_corners, method)
    else:
        raise ValueError(f"marker type must be 'checkerboard' or 'charuco'; got {marker.type!r}")
    if c is None:
        return MarkerPose(frame_id, "rejected", "board not detected", n_board=n_board)
    if len(c) < min_corners:
        return MarkerPose(frame_id, "rejected", f"only {len(c)} corners (< {min_corners})", n_corners=len(c),
                          n_board=n_board)
    c, flipped, orientation = orient_corners(image, c, marker, ids)
    try:
        T, rms = board_pose(c, P, K, dist)
    except (ValueError, cv2.error) as e:
        return MarkerPose(frame_id, "rejected", f"PnP failed: {e}", n_corners=len(c), n_board=n_board, corners=c)
    mp = MarkerPose(frame_id, "found", "", T, rms, len(c), n_board, c, P, flipped, orientation)
    return grade_pose(mp, max_rms_px)


def estimate_poses_checked(frames, marker: io.Marker, K, dist=None, max_rms_px: float = 2.0, method: str = "auto",
                           progress: bool = False) -> dict[int, MarkerPose]:
    """Marker poses for ``frames``, (frame_id, image) in capture order (None: an unreadable file, rejected), by
    :func:`estimate_frame_pose_checked`, then the video's guard against the 180-degree flip
    (:func:`resolve_orientations`); frame id -> MarkerPose."""
    poses = []
    for fid, img in tqdm(frames, desc="marker poses", disable=not progress):
        if img is None:  # an unreadable file costs its frame, not the video
            poses.append(MarkerPose(int(fid), "rejected", "image could not be read",
                                    n_board=len(marker_object_points_checked(marker))))
            continue
        poses.append(estimate_frame_pose_checked(img, marker, K, dist, int(fid), max_rms_px, method=method))
    resolve_orientations(poses, marker)
    return {p.frame_id: p for p in poses}


def estimate_scene_poses_checked(scene, K, dist=None, marker: io.Marker | None = None, max_rms_px: float = 2.0,
                                 method: str = "auto", progress: bool = False) -> dict[int, MarkerPose]:
    """Marker poses for every frame of a scene folder (rgb/; marker.json unless ``marker`` is given), by
    :func:`estimate_poses_checked`."""
    marker = scene_marker(scene) if marker is None else marker
    return estimate_poses_checked(scene_images(scene), marker, K, dist, max_rms_px, method, progress)


def write_marker_poses_checked(out_dir, poses: dict[int, MarkerPose], K, dist, scene=None,
                               marker: io.Marker | None = None, overwrite: bool = False,
                               depth_scales: dict[int, float] | None = None) -> Path:
    """:func:`helpers.calibration.write_marker_poses` and ``out_dir/marker_status.json``, the step's report
    (:func:`marker_status`); returns out_dir."""
    out = write_marker_poses(out_dir, poses, K, dist, scene, marker, overwrite, depth_scales)
    io.write_json(out / "marker_status.json", marker_status(poses), overwrite=overwrite)
    return out
