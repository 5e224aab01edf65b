"""Every frame's camera pose ``T_cam_marker`` from the checkerboard in view: stage 2 of the pipeline.

The paper "deduce[s] the camera poses by placing a checkerboard marker anywhere in the scene" (Section III-C).
Per frame: detect the board, solve the planar PnP problem (``cv2.SOLVEPNP_IPPE``, then ``cv2.solvePnPRefineLM``),
measure the reprojection error and give the frame a status: ``found`` (whole board, RMS within ``max_rms_px``,
orientation confirmed by the board's colors), ``partial`` (part of a ChArUco board, or an orientation only the
neighbouring frames settled) or ``rejected`` (no pose, with the reason). The 180-degree flip of a checkerboard's
corner order is guarded in :mod:`.board_orientation`.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from ..core import io
from ..core.camera import Camera
from ..core.geometry import T_from_rvec_tvec, as_camera_matrix, as_dist, invert_T, rotation_error_deg
from .board import IMAGE_SUFFIXES, board_object_points
from .board_orientation import canonical_corner_order, resolve_orientations
from .charuco import charuco_board_from_marker, charuco_object_points, detect_charuco
from .intrinsics import detect_chessboard, reprojection_errors, view_rms

__all__ = ["STATUSES", "MarkerPose", "marker_object_points", "board_pose", "estimate_frame_pose", "estimate_poses",
           "scene_frames", "estimate_scene_poses", "pose_errors", "write_marker_poses"]

STATUSES = ("found", "partial", "rejected")


@dataclass
class MarkerPose:
    """One frame's marker pose and its status: ``T_cam_marker`` (4, 4) metres or None, ``rms_px`` of the
    board's corners, ``n_corners`` of ``n_board``, ``corners`` (N, 2) px in marker-frame order, ``flipped`` (the
    detector's order turned by 180 degrees), ``orientation`` ("color", "ids", "neighbours", "as detected")."""

    frame_id: int
    status: str
    reason: str = ""
    T_cam_marker: np.ndarray | None = None
    rms_px: float | None = None
    n_corners: int = 0
    n_board: int = 0
    corners: np.ndarray | None = None
    object_points: np.ndarray | None = None
    flipped: bool = False
    orientation: str = ""

    @property
    def has_pose(self) -> bool:
        return self.T_cam_marker is not None and self.status in ("found", "partial")

    def to_json(self) -> dict:
        d = {"status": self.status, "reason": self.reason, "n_corners": int(self.n_corners),
             "n_board": int(self.n_board), "flipped": bool(self.flipped), "orientation": self.orientation}
        d["reprojection_rms_px"] = None if self.rms_px is None else round(float(self.rms_px), 4)
        return d


# --------------------------------------------------------------------------- geometry of one frame


def marker_object_points(marker: io.Marker) -> np.ndarray:
    """All inner corners of the marker's board in the marker frame, (N, 3) metres, in id / detection order."""
    if marker.type == "charuco":
        return charuco_object_points(charuco_board_from_marker(marker))
    return board_object_points(marker.inner_corners, marker.square)


def board_pose(image_points, object_points, K, dist=None) -> tuple[np.ndarray, float]:
    """``T_cam_marker`` (4, 4) and the RMS reprojection error (px) of a planar board: IPPE (the planar PnP
    solution), then Levenberg-Marquardt. ``image_points`` (N, 2) px, ``object_points`` (N, 3) m, z = 0, N >= 4."""
    uv = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    P = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    if uv.shape[0] != P.shape[0] or uv.shape[0] < 4:
        raise ValueError(f"board_pose needs >= 4 matching points; got {uv.shape[0]} pixels, {P.shape[0]} points")
    if np.abs(P[:, 2]).max() > 1e-9:
        raise ValueError("object_points must lie on the plane z = 0 (the marker frame)")
    K = as_camera_matrix(K)
    d = as_dist(dist)
    # IPPE can return NaN on noise-free, near-fronto-parallel corners (seen with OpenCV 5.1): fall back to SQPnP.
    for flag in (cv2.SOLVEPNP_IPPE, cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_ITERATIVE):
        ok, rvec, tvec = cv2.solvePnP(P, uv, K, d, flags=flag)
        if ok and np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec)):
            break
    else:
        raise ValueError("cv2.solvePnP (IPPE, SQPnP, iterative) found no finite pose")
    r_lm, t_lm = cv2.solvePnPRefineLM(P, uv, K, d, rvec.copy(), tvec.copy())
    if np.all(np.isfinite(r_lm)) and np.all(np.isfinite(t_lm)):
        rvec, tvec = r_lm, t_lm
    err = reprojection_errors(P, uv, rvec, tvec, K, d)
    return T_from_rvec_tvec(rvec.reshape(3), tvec.reshape(3)), view_rms(err)


def estimate_frame_pose(image, marker: io.Marker, K, dist=None, frame_id: int = 0, max_rms_px: float = 2.0,
                        min_corners: int = 6, method: str = "auto", min_contrast: float = 0.05) -> MarkerPose:
    """Detect the board in one image and estimate ``T_cam_marker``; returns a MarkerPose with a status.

    A checkerboard's corner order is checked against the square colors (``marker.extra["first_square"]``,
    default "black"); where they cannot decide, :func:`resolve_orientations` settles it from the neighbours.
    """
    n_board = len(marker_object_points(marker))
    if marker.type == "charuco":
        board = charuco_board_from_marker(marker)
        c, ids = detect_charuco(image, board)
        P = None if c is None else charuco_object_points(board, ids)
    elif marker.type == "checkerboard":
        c, _ = detect_chessboard(image, marker.inner_corners, method, first_square=None)
        P, ids = board_object_points(marker.inner_corners, marker.square), None
    else:
        raise ValueError(f"marker type must be 'checkerboard' or 'charuco'; got {marker.type!r}")
    if c is None:
        return MarkerPose(frame_id, "rejected", "board not detected", n_board=n_board)
    if len(c) < min_corners:
        return MarkerPose(frame_id, "rejected", f"only {len(c)} corners (< {min_corners})", n_corners=len(c),
                          n_board=n_board)
    flipped, orientation = False, "ids" if ids is not None else "as detected"
    if ids is None:
        first = marker.extra.get("first_square", "black")
        c, flipped, decided = canonical_corner_order(image, c, marker.inner_corners, first, min_contrast)
        if decided:
            orientation = "color"
    try:
        T, rms = board_pose(c, P, K, dist)
    except (ValueError, cv2.error) as e:
        return MarkerPose(frame_id, "rejected", f"PnP failed: {e}", n_corners=len(c), n_board=n_board, corners=c)
    mp = MarkerPose(frame_id, "found", "", T, rms, len(c), n_board, c, P, flipped, orientation)
    if rms > max_rms_px:
        mp.status, mp.reason = "rejected", f"reprojection RMS {rms:.2f} px > {max_rms_px:g} px"
        mp.T_cam_marker = None
    elif len(c) < n_board:
        mp.status, mp.reason = "partial", f"{len(c)} of {n_board} corners"
    return mp


# --------------------------------------------------------------------------- a video


def estimate_poses(frames, marker: io.Marker, K, dist=None, max_rms_px: float = 2.0, method: str = "auto",
                   progress: bool = False) -> dict[int, MarkerPose]:
    """Marker poses for ``frames``, (frame_id, image) in capture order (None: an unreadable file, rejected);
    frame id -> MarkerPose."""
    poses = []
    for fid, img in tqdm(frames, desc="marker poses", disable=not progress):
        if img is None:  # an unreadable file costs its frame, not the video
            poses.append(MarkerPose(int(fid), "rejected", "image could not be read",
                                    n_board=len(marker_object_points(marker))))
            continue
        poses.append(estimate_frame_pose(img, marker, K, dist, int(fid), max_rms_px, method=method))
    resolve_orientations(poses, marker)
    return {p.frame_id: p for p in poses}


def scene_frames(scene) -> list[tuple[int, Path]]:
    """(frame id, rgb path) of a scene folder: the ids of scene_camera.json when present, else of rgb/."""
    scene = Path(scene)
    if not scene.is_dir():
        raise FileNotFoundError(f"scene folder {scene} does not exist")
    rgb = scene / "rgb"
    if not rgb.is_dir():
        raise FileNotFoundError(f"{rgb} does not exist: not a scene folder with rgb/ images")
    files = {}
    for p in sorted(rgb.iterdir()):
        if p.suffix.lower() in IMAGE_SUFFIXES and p.stem.isdigit():
            files[int(p.stem)] = p
    if (scene / "scene_camera.json").is_file():
        ids = list(io.read_scene_camera(scene / "scene_camera.json"))
        missing = [i for i in ids if i not in files]
        if missing:
            raise FileNotFoundError(f"{rgb} has no image for frame {missing[0]} of scene_camera.json")
    else:
        ids = sorted(files)
    if not ids:
        raise FileNotFoundError(f"{rgb} holds no images named like 000000.png")
    return [(i, files[i]) for i in ids]


def estimate_scene_poses(scene, K, dist=None, marker: io.Marker | None = None, max_rms_px: float = 2.0,
                         method: str = "auto", progress: bool = False) -> dict[int, MarkerPose]:
    """Marker poses for every frame of a scene folder (rgb/; marker.json unless ``marker`` is given)."""
    scene = Path(scene)
    if marker is None:
        mp = scene / "marker.json"
        if not mp.is_file():
            raise FileNotFoundError(f"{mp} does not exist; pass marker= (pattern and square size)")
        marker = io.read_marker(mp)
    frames = ((fid, cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)) for fid, path in scene_frames(scene))
    return estimate_poses(frames, marker, K, dist, max_rms_px, method, progress)


def write_marker_poses(out_dir, poses: dict[int, MarkerPose], K, dist, scene=None, marker: io.Marker | None = None,
                       overwrite: bool = False, depth_scales: dict[int, float] | None = None) -> Path:
    """Write ``out_dir/scene_camera.json`` (every frame: cam_K / cam_dist, T_cam_marker where it has a pose,
    its "marker_status") and ``out_dir/marker_status.json``; returns out_dir. With ``scene`` (the source folder,
    not ``out_dir``) its marker.json is copied and rgb/ depth/ symlinked (``io.link_scene_images``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    K = as_camera_matrix(K)
    d = as_dist(dist)
    scales = depth_scales or {}
    cams = {}
    for fid, p in sorted(poses.items()):
        cams[fid] = Camera(K=K, depth_scale=float(scales.get(fid, 1.0)),
                           T_cam_marker=p.T_cam_marker if p.has_pose else None, dist=d,
                           extra={"marker_status": p.status})
    counts = {s: sum(p.status == s for p in poses.values()) for s in STATUSES}
    rms = [p.rms_px for p in poses.values() if p.has_pose]
    status = {"summary": {**counts, "frames": len(poses), "flipped_corrected": sum(p.flipped for p in poses.values()),
                          "median_rms_px": float(np.median(rms)) if rms else None},
              "frames": {str(fid): p.to_json() for fid, p in sorted(poses.items())}}
    io.write_scene_camera(out / "scene_camera.json", cams, overwrite=overwrite)
    io.write_json(out / "marker_status.json", status, overwrite=overwrite)
    src_marker = None if scene is None else Path(scene) / "marker.json"
    if scene is not None and Path(scene).resolve() != out.resolve():
        if src_marker.is_file():
            if (out / "marker.json").exists() and not overwrite:
                raise FileExistsError(f"{out / 'marker.json'} exists; pass overwrite=True to replace it")
            shutil.copyfile(src_marker, out / "marker.json")
        io.link_scene_images(scene, out)
    if marker is not None and not (out / "marker.json").exists():
        io.write_marker(out / "marker.json", marker)
    return out


# --------------------------------------------------------------------------- against ground truth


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
