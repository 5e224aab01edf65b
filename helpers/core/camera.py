"""The one camera type every stage passes around: intrinsics, lens distortion, image size and, for a frame of
a capture video, the camera's pose in the marker frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Camera"]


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
