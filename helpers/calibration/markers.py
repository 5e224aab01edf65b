"""Every frame's camera pose ``T_cam_marker`` from the checkerboard in view: stage 2 of the pipeline.

The paper "deduce[s] the camera poses by placing a checkerboard marker anywhere in the scene" (Section III-C).
Per frame: detect the board, solve the planar PnP problem (``cv2.SOLVEPNP_IPPE``, then ``cv2.solvePnPRefineLM``)
on its corners in the detector's order and measure the reprojection error; a frame without a usable board is
"rejected", with the reason. What the pipeline adds (ChArUco boards, the 180-degree flip of a checkerboard's
corner order, the statuses "partial" and "rejected" above an RMS, the ``marker_status.json`` report) is in
:mod:`.checked_markers` and the modules it names; :mod:`.pose_accuracy` scores poses against ground truth.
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
from ..core.geometry import T_from_rvec_tvec, as_camera_matrix, as_dist
from .board import IMAGE_SUFFIXES, board_object_points
from .intrinsics import detect_chessboard, reprojection_errors, view_rms

__all__ = ["MarkerPose", "marker_object_points", "board_pose", "estimate_frame_pose", "estimate_poses",
           "scene_frames", "scene_marker", "scene_images", "scene_depth_scales", "estimate_scene_poses",
           "write_marker_poses"]


@dataclass
class MarkerPose:
    """One frame's marker pose and its status ("found", "partial", "rejected"): ``T_cam_marker`` (4, 4) metres or
    None, ``rms_px`` of the board's corners, ``n_corners`` of ``n_board``, ``corners`` (N, 2) px in marker-frame
    order, ``flipped`` (the detector's order turned by 180 degrees), ``orientation`` ("as detected", "color",
    "ids", "neighbours")."""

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
        return {"status": self.status, "reason": self.reason, "n_corners": int(self.n_corners),
                "n_board": int(self.n_board), "flipped": bool(self.flipped), "orientation": self.orientation,
                "reprojection_rms_px": None if self.rms_px is None else round(float(self.rms_px), 4)}


# --------------------------------------------------------------------------- geometry of one frame


def marker_object_points(marker: io.Marker) -> np.ndarray:
    """All inner corners of the marker's checkerboard in the marker frame, (N, 3) metres, in detection order."""
    if marker.type != "checkerboard":
        raise ValueError(f"marker_object_points reads a checkerboard; got marker type {marker.type!r} "
                         f"(a ChArUco board: charuco_object_points(charuco_board_from_marker(marker)))")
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


def estimate_frame_pose(image, marker: io.Marker, K, dist=None, frame_id: int = 0,
                        method: str = "auto") -> MarkerPose:
    """Detect the checkerboard in one image (:func:`detect_chessboard`) and estimate ``T_cam_marker`` from its
    corners in the detector's order (:func:`board_pose`); a MarkerPose "found", or "rejected" with the reason."""
    P = marker_object_points(marker)
    c, _ = detect_chessboard(image, marker.inner_corners, method)
    if c is None:
        return MarkerPose(frame_id, "rejected", "board not detected", n_board=len(P))
    try:
        T, rms = board_pose(c, P, K, dist)
    except (ValueError, cv2.error) as e:
        return MarkerPose(frame_id, "rejected", f"PnP failed: {e}", n_corners=len(c), n_board=len(P), corners=c)
    return MarkerPose(frame_id, "found", "", T, rms, len(c), len(P), c, P, False, "as detected")


# --------------------------------------------------------------------------- a video


def estimate_poses(frames, marker: io.Marker, K, dist=None, method: str = "auto",
                   progress: bool = False) -> dict[int, MarkerPose]:
    """Marker poses for ``frames``, (frame_id, image) in capture order (None: an unreadable file, rejected);
    frame id -> MarkerPose (:func:`estimate_frame_pose`)."""
    poses = {}
    for fid, img in tqdm(frames, desc="marker poses", disable=not progress):
        if img is None:  # an unreadable file costs its frame, not the video
            poses[int(fid)] = MarkerPose(int(fid), "rejected", "image could not be read",
                                         n_board=len(marker_object_points(marker)))
        else:
            poses[int(fid)] = estimate_frame_pose(img, marker, K, dist, int(fid), method)
    return poses


def scene_frames(scene) -> list[tuple[int, Path]]:
    """(frame id, rgb path) of a scene folder: the ids of scene_camera.json when present, else of rgb/."""
    scene = Path(scene)
    if not scene.is_dir():
        raise FileNotFoundError(f"scene folder {scene} does not exist")
    rgb = scene / "rgb"
    if not rgb.is_dir():
        raise FileNotFoundError(f"{rgb} does not exist: not a scene folder with rgb/ images")
    files = {int(p.stem): p for p in sorted(rgb.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES and p.stem.isdigit()}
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


def scene_marker(scene) -> io.Marker:
    """The marker of a scene folder, its marker.json; FileNotFoundError without one."""
    mp = Path(scene) / "marker.json"
    if not mp.is_file():
        raise FileNotFoundError(f"{mp} does not exist; pass marker= (pattern and square size)")
    return io.read_marker(mp)


def scene_images(scene):
    """A scene's frames in capture order (:func:`scene_frames`), read as gray: yields (frame id, (H, W) uint8 image,
    or None for a file that cannot be read)."""
    for fid, path in scene_frames(scene):
        yield fid, cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


def scene_depth_scales(scene) -> dict[int, float]:
    """Frame id -> depth_scale of a scene's scene_camera.json ({} without one), to keep in the poses written."""
    path = Path(scene) / "scene_camera.json"
    return {fid: c.depth_scale for fid, c in io.read_scene_camera(path).items()} if path.is_file() else {}


def estimate_scene_poses(scene, K, dist=None, marker: io.Marker | None = None, method: str = "auto",
                         progress: bool = False) -> dict[int, MarkerPose]:
    """Marker poses for every frame of a scene folder (rgb/; marker.json unless ``marker`` is given)."""
    marker = scene_marker(scene) if marker is None else marker
    return estimate_poses(scene_images(scene), marker, K, dist, method, progress)


def write_marker_poses(out_dir, poses: dict[int, MarkerPose], K, dist, scene=None, marker: io.Marker | None = None,
                       overwrite: bool = False, depth_scales: dict[int, float] | None = None) -> Path:
    """Write ``out_dir/scene_camera.json`` (every frame: cam_K / cam_dist, T_cam_marker where it has a pose,
    its "marker_status"); returns out_dir. With ``scene`` (the source folder, not ``out_dir``) its marker.json is
    copied and rgb/ depth/ symlinked (``io.link_scene_images``); ``marker`` is written where out_dir has no
    marker.json yet."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    K, d, scales = as_camera_matrix(K), as_dist(dist), depth_scales or {}
    cams = {fid: Camera(K=K, depth_scale=float(scales.get(fid, 1.0)), dist=d, extra={"marker_status": p.status},
                        T_cam_marker=p.T_cam_marker if p.has_pose else None) for fid, p in sorted(poses.items())}
    io.write_scene_camera(out / "scene_camera.json", cams, overwrite=overwrite)
    if scene is not None and Path(scene).resolve() != out.resolve():
        src_marker = Path(scene) / "marker.json"
        if src_marker.is_file():
            if (out / "marker.json").exists() and not overwrite:
                raise FileExistsError(f"{out / 'marker.json'} exists; pass overwrite=True to replace it")
            shutil.copyfile(src_marker, out / "marker.json")
        io.link_scene_images(scene, out)
    if marker is not None and not (out / "marker.json").exists():
        io.write_marker(out / "marker.json", marker)
    return out
