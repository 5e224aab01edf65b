"""The one camera type every stage passes around: intrinsics, lens distortion, image size and, for a frame of
a capture video, the camera's pose in the marker frame; and its calibration file (OpenCV FileStorage YAML)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .files import atomic_write_text
from .geometry import as_camera_matrix, as_dist

__all__ = ["Camera", "read_intrinsics", "write_intrinsics"]


@dataclass
class Camera:
    """A pinhole camera with OpenCV's lens model.

    ``K`` (3, 3) px; ``dist`` OpenCV's (k1, k2, p1, p2[, k3, ...]) or None for an undistorted image; ``width``,
    ``height`` the image size in px (0 where unknown, as in a BOP ``scene_camera.json``); ``T_cam_marker``
    (4, 4) m, the frame's camera pose in the marker (world) frame, or None; ``depth_scale`` mm per depth unit;
    ``rms`` the calibration's average reprojection error in px, when known; ``extra`` any other keys of the file
    it was read from.
    """

    K: np.ndarray
    dist: np.ndarray | None = None
    width: int = 0
    height: int = 0
    T_cam_marker: np.ndarray | None = None
    depth_scale: float = 1.0
    rms: float | None = None
    extra: dict = field(default_factory=dict)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in px."""
        return int(self.width), int(self.height)


def read_intrinsics(path) -> Camera:
    """Read an OpenCV FileStorage YAML with OpenCV's sample keys (camera_matrix, distortion_coefficients, ...)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise ValueError(f"{path} is not an OpenCV FileStorage file")
        K_node = fs.getNode("camera_matrix")
        if K_node.empty():
            raise ValueError(f"{path} is missing the key 'camera_matrix'")
        K = as_camera_matrix(K_node.mat(), f"{path} camera_matrix")
        d_node = fs.getNode("distortion_coefficients")
        if d_node.empty():
            raise ValueError(f"{path} is missing the key 'distortion_coefficients'")
        dist = np.asarray(d_node.mat(), dtype=np.float64).reshape(-1)
        as_dist(dist, f"{path} distortion_coefficients")
        w, h = fs.getNode("image_width"), fs.getNode("image_height")
        if w.empty() or h.empty():
            raise ValueError(f"{path} is missing the key 'image_width' or 'image_height'")
        rms_node = fs.getNode("avg_reprojection_error")
        rms = None if rms_node.empty() else float(rms_node.real())
        extra = {}
        for key in fs.root().keys():
            if key in ("camera_matrix", "distortion_coefficients", "image_width", "image_height",
                       "avg_reprojection_error"):
                continue
            node = fs.getNode(key)
            if node.isMap() or node.isSeq():
                m = node.mat()
                if m is not None:
                    extra[key] = np.asarray(m)
            elif node.isReal() or node.isInt():
                extra[key] = node.real()
            elif node.isString():
                extra[key] = node.string()
        return Camera(K=K, dist=dist, width=int(w.real()), height=int(h.real()), rms=rms, extra=extra)
    finally:
        fs.release()


def write_intrinsics(path, intr: Camera, overwrite: bool = False) -> Path:
    """Write intrinsics as OpenCV FileStorage YAML (readable by cv2.FileStorage and OpenCV's samples)."""
    K = as_camera_matrix(intr.K)
    dist = np.asarray(intr.dist, dtype=np.float64).reshape(1, -1)
    if int(intr.width) <= 0 or int(intr.height) <= 0:
        raise ValueError(f"image size must be positive; got {intr.width}x{intr.height}")
    fs = cv2.FileStorage(".yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)  # YAML, into a string
    fs.write("image_width", int(intr.width))
    fs.write("image_height", int(intr.height))
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", dist)
    if intr.rms is not None:
        fs.write("avg_reprojection_error", float(intr.rms))
    for key, value in intr.extra.items():
        if isinstance(value, np.ndarray):
            fs.write(key, np.asarray(value, dtype=np.float64))
        elif isinstance(value, str):
            fs.write(key, value)
        else:
            fs.write(key, float(value))
    return atomic_write_text(path, fs.releaseAndGetString(), overwrite)
