"""The twin's camera: its lens (the ray through each pixel, projection within the lens model's field), the
hand-held orbit of a capture video and the board poses of a calibration set.

Images are rendered *as captured*: each pixel's ray goes through the undistorted direction of that pixel, so the
images carry the lens distortion that ``cam_dist`` in scene_camera.json describes.

The orbit circles a point between the board and the object (radius, elevation and azimuth sweep from the
:class:`.scene.Setting`) with a slow wobble and a hand-held shake; frame ``i`` of an ``n``-frame video is the pose
at time ``i / n``, so a subset of frames has the same poses as the full video.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from ..core import io
from ..core.camera import Camera
from ..core.geometry import R_x, R_z, invert_T, look_at, make_T, project_points, transform_points, undistort_pixels
from .scene import DEFAULT_CAMERA, DEFAULT_MARKER, TwinScene, positive_int

__all__ = ["pixel_directions", "valid_radius", "lens_projection", "camera_pose", "camera_trajectory",
           "calibration_poses"]


def _key(camera: Camera) -> tuple:
    """What the pixel rays depend on, hashable: K, dist, width, height."""
    K = np.ascontiguousarray(camera.K, dtype=np.float64)
    dist = b"" if camera.dist is None else np.ascontiguousarray(camera.dist, dtype=np.float64).tobytes()
    return K.tobytes(), dist, int(camera.width), int(camera.height)


@lru_cache(maxsize=4)
def _rays(K: bytes, dist: bytes, width: int, height: int) -> tuple[np.ndarray, float]:
    """The pixel rays and the valid radius of a camera (see the two functions below)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    D = np.frombuffer(dist, dtype=np.float64) if dist else None
    xy = undistort_pixels(np.stack([u.ravel(), v.ravel()], 1), np.frombuffer(K, dtype=np.float64).reshape(3, 3), D)
    d = np.concatenate([xy, np.ones((len(xy), 1))], 1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d.astype(np.float32)
    d.setflags(write=False)
    return d, float(1.1 * np.max(np.hypot(d[:, 0] / d[:, 2], d[:, 1] / d[:, 2])))


def pixel_directions(camera: Camera) -> np.ndarray:
    """Unit ray directions (H*W, 3) float32 in the camera frame through each pixel centre of the distorted image,
    row by row (pixel (u, v) is row ``v * width + u``). Cached per camera; read-only."""
    return _rays(*_key(camera))[0]


def valid_radius(camera: Camera) -> float:
    """Largest normalised radius (x/z, y/z) the image sees (at its corners), +10 %: beyond it the lens model is
    not trusted."""
    return _rays(*_key(camera))[1]


def lens_projection(P_cam, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points (N, 3), metres; returns pixels (N, 2) and a mask (N,) of the points the lens
    model covers.

    Points behind the camera or outside the valid radius (where OpenCV's polynomial folds back) are projected
    with the pinhole model and flagged False: their pixels lie beyond the image border in the right direction.
    """
    P = np.asarray(P_cam, dtype=np.float64).reshape(-1, 3)
    z = P[:, 2]
    front = z > 1e-6
    zz = np.where(front, z, 1e-6)
    x, y = P[:, 0] / zz, P[:, 1] / zz
    ok = front & (np.hypot(x, y) < valid_radius(camera))
    K = np.asarray(camera.K, dtype=np.float64)
    uv = np.stack([K[0, 0] * x + K[0, 2], K[1, 1] * y + K[1, 2]], 1)
    if ok.any():
        uv[ok] = project_points(P[ok], K, camera.dist)
    return uv, ok


def _waves(rng: np.random.Generator, n: int, lo: float, hi: float):
    return rng.uniform(lo, hi, n), rng.uniform(0, 2 * np.pi, n)


def _jitter(t: float, freqs: np.ndarray, phases: np.ndarray) -> float:
    """A smooth wobble of unit RMS: a sum of sinusoids (frequencies in cycles per video)."""
    return float(np.sum(np.sin(2 * np.pi * freqs * t + phases)) / np.sqrt(len(freqs) / 2.0))


def camera_pose(sc: TwinScene, t: float) -> np.ndarray:
    """T_cam_marker at continuous video time ``t`` in [0, 1): a smooth orbit plus hand-held shake."""
    rng = np.random.default_rng([sc.seed, 0x0B17])
    st = sc.setting
    az_mid = np.radians(90.0 + rng.uniform(-20, 20))  # an arc short of a full circle centres on the board's side (+y)
    sweep = np.radians(st.orbit_sweep_deg)
    r_lo, r_hi = st.orbit_radius
    e_lo, e_hi = np.radians(st.orbit_elevation_deg[0]), np.radians(st.orbit_elevation_deg[1])
    ph = rng.uniform(0, 2 * np.pi, 3)
    direction = 1.0 if rng.random() < 0.5 else -1.0
    slow = [_waves(rng, 3, 0.3, 1.2) for _ in range(6)]
    fast = [_waves(rng, 4, 4.0, 11.0) for _ in range(6)]
    az = az_mid + direction * sweep * (t - 0.5) + np.radians(4) * _jitter(t, *slow[0])
    el = 0.5 * (e_lo + e_hi) + 0.5 * (e_hi - e_lo) * np.sin(2 * np.pi * st.orbit_elevation_cycles * t + ph[0])
    r = 0.5 * (r_lo + r_hi) + 0.5 * (r_hi - r_lo) * np.sin(2 * np.pi * 1.0 * t + ph[1])
    eye = sc.target + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])
    eye = eye + 0.003 * np.array([_jitter(t, *fast[i]) for i in range(3)])
    look = sc.target + np.array([0.02 * _jitter(t, *slow[1]), 0.02 * _jitter(t, *slow[2]), 0.0])
    T_marker_cam = look_at(eye, look, up=(0.0, 0.0, -1.0))
    roll = np.radians(4) * _jitter(t, *slow[3]) + np.radians(0.3) * _jitter(t, *fast[3])
    shake = R_x(np.radians(0.25) * _jitter(t, *fast[4])) @ R_z(roll)
    T_marker_cam[:3, :3] = T_marker_cam[:3, :3] @ shake
    return invert_T(T_marker_cam)


def camera_trajectory(sc: TwinScene, frame_ids=None) -> list[np.ndarray]:
    """T_cam_marker (4, 4) of each frame id (default: all ``sc.n_frames``); frame i is at time i / n_frames."""
    ids = range(sc.n_frames) if frame_ids is None else frame_ids
    return [camera_pose(sc, int(i) / sc.n_frames) for i in ids]


# --------------------------------------------------------------------------- the calibration set


def calibration_poses(n: int, seed: int = 0, camera: Camera = DEFAULT_CAMERA, marker: io.Marker = DEFAULT_MARKER):
    """``n`` board poses T_cam_marker for a calibration set that covers the image, corners near its edges.

    Pose ``i`` depends only on ``(seed, i)``. The first nine put the board near the image's four corners, four
    edge midpoints and centre; the rest are random. Every pose keeps all square corners inside the image.
    """
    n = positive_int(n, "n")
    cols, rows = marker.inner_corners
    s = marker.square
    centre = np.array([(cols - 1) * s / 2, (rows - 1) * s / 2, 0.0])
    g = np.mgrid[-1 : cols + 1, -1 : rows + 1].T.reshape(-1, 2) * s
    P = np.concatenate([g, np.zeros((len(g), 1))], 1)
    anchors = [(0.2, 0.22), (0.8, 0.22), (0.2, 0.78), (0.8, 0.78), (0.5, 0.5), (0.5, 0.2), (0.5, 0.8), (0.18, 0.5),
               (0.82, 0.5)]
    poses = []
    for i in range(n):
        rng = np.random.default_rng([int(seed), i, 0xCA1])
        for _try in range(500):
            if i < len(anchors):
                au, av = np.array(anchors[i]) + rng.uniform(-0.04, 0.04, 2)
            else:
                au, av = rng.uniform(0.25, 0.75), rng.uniform(0.25, 0.75)
            dist = rng.uniform(0.42, 0.62)
            tilt_axis = rng.uniform(0, 2 * np.pi)
            tilt = np.radians(rng.uniform(10, 40))
            R_tilt = cv2.Rodrigues(np.array([np.cos(tilt_axis), np.sin(tilt_axis), 0.0]) * tilt)[0]
            R = R_tilt @ R_z(np.radians(rng.uniform(-25, 25)) + (np.pi if rng.random() < 0.25 else 0.0))
            ray = undistort_pixels([[au * camera.width, av * camera.height]], camera.K, camera.dist)[0]
            T = make_T(R, np.array([ray[0], ray[1], 1.0]) * dist - R @ centre)  # the board's centre on that ray
            uv, ok = lens_projection(transform_points(T, P), camera)
            if ok.all() and (uv > 4.0).all() and (uv < np.array([camera.width, camera.height]) - 5.0).all():
                poses.append(T)
                break
        else:
            raise ValueError(f"could not place calibration board {i} inside the image")
    return poses

