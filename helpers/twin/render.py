"""The synthetic twin: capture videos of a known object beside a checkerboard, with exact ground truth.

A digital twin of the paper's capture setup (Section IV): a printed checkerboard on a textured table, the
object at a fixed pose next to it, a few stray objects that move between frames, ambient plus directional light
with cast shadows, and a hand-held camera orbiting the scene. Rendering is ray casting with embree (through
``embreex``, the engine trimesh uses; trimesh's pure-numpy caster is the fallback): one cast for the primary
rays, one towards the light for shadows. The table and the board are intersected analytically, and the board's
texture is box-filtered over each pixel's footprint so the corner detector sees an antialiased pattern.

Images are rendered *as captured*: each pixel's ray goes through the undistorted direction of that pixel, so
the images carry the lens distortion that ``cam_dist`` in scene_camera.json describes.

Frames: ``marker`` is the world (OpenCV's board frame: inner corner (col, row) at (col, row, 0) * square, z
into the table, so "up" is -z), ``cam`` is OpenCV's camera (x right, y down, z forward), ``obj`` the model's.

Entry points: :func:`render_scene` (one BOP scene), :func:`render_calibration` (board-only images),
:func:`render_samples` (the workbook's sample data), :func:`main` (``python -m helpers twin``) and
:func:`main_samples` (``python -m helpers samples``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import trimesh

from ..core import config
from ..core import io as hio
from ..core.geometry import R_x, R_z, as_transform, invert_T, look_at, make_T, transform_points, undistort_pixels
from .objects import (
    RayCaster,
    TwinObject,
    _background_files,
    _sample_texture,
    default_object,
    load_object,
    load_texture,
    texture_names,
    write_model_files,
)

__all__ = [
    "Camera",
    "Light",
    "Setting",
    "SETTINGS",
    "DEFAULT_CAMERA",
    "DEFAULT_MARKER",
    "TwinScene",
    "Frame",
    "RayCaster",
    "make_scene",
    "camera_trajectory",
    "object_pose",
    "render_frame",
    "frame_labels",
    "board_visible",
    "render_scene",
    "calibration_poses",
    "render_calibration",
    "sample_plan",
    "render_samples",
    "ensure_samples",
    "load_texture",
    "texture_names",
    "scene_geometry",
    "load_twin_scene",
    "ensure_models",
    "main",
    "main_samples",
]

#: Bump when the renderer's output changes, so `make samples` re-renders.
RENDER_VERSION = 9
IMAGE_SIZE = (640, 480)


# --------------------------------------------------------------------------- camera, light, settings


@dataclass(frozen=True)
class Camera:
    """Pinhole camera with OpenCV distortion: ``K`` (3, 3) px, ``dist`` (k1, k2, p1, p2, k3), image size px."""

    K: tuple = ((600.0, 0.0, 322.4), (0.0, 600.0, 238.7), (0.0, 0.0, 1.0))
    dist: tuple = (-0.14, 0.06, 0.0006, -0.0004, 0.0)
    width: int = IMAGE_SIZE[0]
    height: int = IMAGE_SIZE[1]

    @property
    def K_array(self) -> np.ndarray:
        return np.asarray(self.K, dtype=np.float64)

    @property
    def dist_array(self) -> np.ndarray:
        return np.asarray(self.dist, dtype=np.float64)


DEFAULT_CAMERA = Camera()
DEFAULT_MARKER = hio.Marker(inner_corners=(9, 6), square=0.025)


@dataclass(frozen=True)
class Light:
    """Ambient plus one directional light (marker frame; elevation above the table, azimuth about -z)."""

    azimuth_deg: float = 40.0
    elevation_deg: float = 55.0
    intensity: float = 0.85
    colour: tuple = (1.0, 0.96, 0.88)
    ambient: float = 0.32
    ambient_colour: tuple = (0.92, 0.95, 1.0)

    def direction(self) -> np.ndarray:
        """Unit vector from the scene towards the light, marker frame (z is down, so it has z < 0)."""
        a, e = np.radians(self.azimuth_deg), np.radians(self.elevation_deg)
        return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), -np.sin(e)])


@dataclass(frozen=True)
class Setting:
    """One capture setting: how the object lies, the table and surroundings, the light and the camera orbit.

    ``pose`` is one of "flat", "standing", "side"; ``yaw_deg`` turns the object about the vertical.
    Textures name a built-in (:func:`texture_names`) or, with ``--backgrounds``, are drawn from that folder.
    ``orbit_*`` give the camera's radius (m), elevation above the table (deg), azimuth sweep (deg) and how
    many times the elevation swings between its limits over the video.
    ``noise`` scales the sensor noise, ``optics_blur`` is the lens's blur (Gaussian sigma, px) and
    ``motion_blur`` the exposure as a fraction of a frame (0: none).
    """

    name: str
    pose: str = "flat"
    yaw_deg: float = 0.0
    table: str = "wood"
    surround: str = "coffee"
    light: Light = field(default_factory=Light)
    orbit_radius: tuple = (0.66, 0.88)
    orbit_elevation_deg: tuple = (42.0, 68.0)
    orbit_sweep_deg: float = 230.0
    orbit_elevation_cycles: float = 1.5
    n_strays: int = 3
    motion_blur: float = 0.0
    noise: float = 1.0
    optics_blur: float = 0.7  # Gaussian sigma of the lens's point spread, pixels (0: none)


SETTINGS: dict[str, Setting] = {
    # The capture videos walk all the way round the object, so the networks see it from every side a robot
    # may meet it (on a 230 deg arc, the validation videos' views lay up to 72 deg from any training view);
    # all but the standing tool's, which hides the board from the far side (5 of 17 frames on a full circle).
    # They swing the camera up and down 10.5 times over 300 frames, so each side is seen from every elevation
    # of the orbit (with 1.5 swings over 100 frames, validation views lay up to 26 deg from any training view).
    "flat": Setting(
        "flat", pose="flat", yaw_deg=8.0, table="wood", surround="coffee",
        light=Light(35.0, 58.0, 0.85, (1.0, 0.95, 0.86), 0.30), orbit_sweep_deg=360.0,
        orbit_elevation_cycles=10.5,
    ),
    "standing": Setting(
        "standing", pose="standing", yaw_deg=-30.0, table="brick", surround="chelsea",
        light=Light(150.0, 48.0, 0.75, (0.90, 0.95, 1.0), 0.36), orbit_radius=(0.66, 0.88),
        orbit_elevation_cycles=10.5,
    ),
    "side": Setting(
        "side", pose="side", yaw_deg=20.0, table="cloth", surround="rocket",
        light=Light(-60.0, 65.0, 0.95, (1.0, 0.90, 0.78), 0.26), orbit_sweep_deg=360.0,
        orbit_elevation_cycles=10.5,
    ),
    "bg1": Setting(
        "bg1", pose="side", yaw_deg=-55.0, table="grass", surround="astronaut",
        light=Light(100.0, 52.0, 0.80, (1.0, 1.0, 0.95), 0.33),
    ),
    "bg2": Setting(
        "bg2", pose="flat", yaw_deg=120.0, table="gravel", surround="camera",
        light=Light(-130.0, 60.0, 0.90, (0.95, 0.92, 1.0), 0.30),
    ),
    "calibration": Setting(
        "calibration", pose="flat", table="felt", surround="moon", n_strays=0,
        light=Light(60.0, 70.0, 0.70, (1.0, 1.0, 1.0), 0.40),
    ),
}


@lru_cache(maxsize=4)
def _pixel_directions(camera: Camera) -> np.ndarray:
    """Unit ray directions in the camera frame (H*W, 3) through each pixel centre of the distorted image."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    xy = undistort_pixels(np.stack([u.ravel(), v.ravel()], 1), camera.K_array, camera.dist_array)
    d = np.concatenate([xy, np.ones((len(xy), 1))], 1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d.astype(np.float32)
    d.setflags(write=False)
    return d


@lru_cache(maxsize=4)
def _valid_radius(camera: Camera) -> float:
    """Largest normalised radius seen by the image (its corners), +10%: beyond it distortion is not trusted."""
    d = _pixel_directions(camera)
    return float(1.1 * np.max(np.hypot(d[:, 0] / d[:, 2], d[:, 1] / d[:, 2])))


def _project(P_cam: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points (N, 3); returns pixels (N, 2) and a mask of points the lens model covers.

    Points behind the camera or outside the field of view (where OpenCV's polynomial folds back) are projected
    with the pinhole model and flagged False."""
    P = np.asarray(P_cam, dtype=np.float64).reshape(-1, 3)
    z = P[:, 2]
    front = z > 1e-6
    zz = np.where(front, z, 1e-6)
    x, y = P[:, 0] / zz, P[:, 1] / zz
    ok = front & (np.hypot(x, y) < _valid_radius(camera))
    K = camera.K_array
    uv = np.stack([K[0, 0] * x + K[0, 2], K[1, 1] * y + K[1, 2]], 1)
    if ok.any():
        pts = np.stack([x[ok], y[ok], np.ones(ok.sum())], 1).reshape(-1, 1, 3)
        d, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, camera.dist_array)
        uv[ok] = d.reshape(-1, 2)
    return uv, ok


# --------------------------------------------------------------------------- the scene


@dataclass
class Stray:
    """A distractor on the table: a unit shape scaled, coloured, moving along a small loop."""

    tris: np.ndarray  # (T, 3, 3) in its own frame (bottom at z = 0, up is -z), metres
    normals: np.ndarray  # (T, 3)
    albedo: np.ndarray  # (3,)
    centre: np.ndarray  # (2,) xy, marker frame
    amplitude: np.ndarray  # (2,) metres
    phase: np.ndarray  # (2,)
    yaw0: float
    spin: float
    caster: object = None  # RayCaster of ``tris`` in the stray's own frame, built once
    _albedo_faces: np.ndarray | None = None


@dataclass
class TwinScene:
    """Everything that is fixed during one video. Build with :func:`make_scene`."""

    setting: Setting
    seed: int
    n_frames: int
    camera: Camera
    marker: hio.Marker
    obj: TwinObject | None
    T_marker_obj: np.ndarray | None
    table_texture: np.ndarray
    surround_texture: np.ndarray
    light: Light
    strays: list
    target: np.ndarray  # (3,) the point the camera orbits, marker frame
    table_tile: float = 0.45  # metres per texture tile on the table
    table_half: float = 0.9  # the table is a square of this half side around the board, metres
    paper_margin: float = 0.025  # white border around the squares, metres
    first_square_black: bool = True  # square (-1, -1), diagonal to corner (0, 0), is black
    backend: str = "auto"
    _obj_tris: np.ndarray | None = None
    _obj_normals: np.ndarray | None = None
    _obj_caster: RayCaster | None = None
    _table_tex2: np.ndarray | None = None  # the table texture mirrored into a 2 x 2 tile, for wrapped lookups
    _noise_bank: np.ndarray | None = None
    _obj_vertices: np.ndarray | None = None  # the object's distinct vertices, for bbox_obj

    def paper_rect(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of the printed sheet in the marker frame, metres."""
        cols, rows = self.marker.inner_corners
        s, m = self.marker.square, self.paper_margin
        return -s - m, cols * s + m, -s - m, rows * s + m

    def board_centre(self) -> np.ndarray:
        cols, rows = self.marker.inner_corners
        s = self.marker.square
        return np.array([(cols - 1) * s / 2, (rows - 1) * s / 2, 0.0])


def object_pose(obj: TwinObject, pose: str, yaw_deg: float, marker: hio.Marker, gap: float = 0.05) -> np.ndarray:
    """T_marker_obj: the object resting on the table beside the board (on its -y side), ``gap`` metres away.

    ``pose`` "flat" lays the body axis (object z) horizontal along the board's x with the switch up,
    "standing" sets it vertical on its rear end (bit up), "side" lays it horizontal turned a quarter turn about
    its axis, so another face is down. The lowest vertex touches the table (z = 0).
    """
    # columns of R: the object's x, y, z axes in the marker frame (marker z points down into the table)
    if pose == "flat":
        R = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=float)  # axis along the board's x, switch up
    elif pose == "standing":
        R = np.eye(3)  # axis vertical, rear cap down, bit up
    elif pose == "side":
        R = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], dtype=float)  # axis along x, switch towards the board
    else:
        raise ValueError(f"unknown object pose {pose!r}; expected 'flat', 'standing' or 'side'")
    R = R_z(np.radians(yaw_deg)) @ R
    v = obj.mesh.vertices @ R.T
    lo, hi = v.min(axis=0), v.max(axis=0)
    cols, rows = marker.inner_corners
    s = marker.square
    paper_y0 = -2 * s  # the sheet's -y edge (one square of white margin)
    t = np.array(
        [(cols - 1) * s / 2 - (lo[0] + hi[0]) / 2, paper_y0 - gap - hi[1], -hi[2]]  # rests on z = 0 (down is +z)
    )
    return make_T(R, t)


_STRAY_SHAPES = ("box", "cylinder", "sphere", "cone")


def _make_strays(rng: np.random.Generator, n: int, keep_out: list, target: np.ndarray) -> list:
    """``n`` distractors placed on a ring around ``target``, never entering the ``keep_out`` rectangles."""
    out = []
    for _ in range(int(n)):
        shape = _STRAY_SHAPES[int(rng.integers(len(_STRAY_SHAPES)))]
        size = rng.uniform(0.03, 0.06)
        if shape == "box":
            m = trimesh.creation.box(extents=(size, rng.uniform(0.6, 1.4) * size, rng.uniform(0.5, 1.0) * size))
        elif shape == "cylinder":
            m = trimesh.creation.cylinder(radius=size / 2, height=rng.uniform(0.6, 1.2) * size, sections=32)
        elif shape == "sphere":
            m = trimesh.creation.icosphere(subdivisions=2, radius=size / 2)
        else:
            m = trimesh.creation.cone(radius=size / 2, height=size, sections=32)
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0]))
        m.apply_translation([0, 0, -m.bounds[1, 2]])  # bottom on z = 0, the shape rises towards -z
        hue = rng.random()
        rgb = np.clip(np.abs(((hue * 6 + np.array([0, 4, 2])) % 6) - 3) - 1, 0, 1) * 0.7 + 0.08
        amp = rng.uniform(0.01, 0.04, 2)
        for _try in range(200):
            ang = rng.uniform(0, 2 * np.pi)
            rad = rng.uniform(0.30, 0.48)
            c = target[:2] + rad * np.array([np.cos(ang), np.sin(ang)])
            r = size * 0.8 + np.linalg.norm(amp)
            if all(not (x0 - r < c[0] < x1 + r and y0 - r < c[1] < y1 + r) for x0, x1, y0, y1 in keep_out):
                break
        else:
            continue
        out.append(
            Stray(
                tris=m.triangles.copy(), normals=m.face_normals.copy(), albedo=rgb.astype(np.float32), centre=c,
                amplitude=amp, phase=rng.uniform(0, 2 * np.pi, 2), yaw0=rng.uniform(0, 2 * np.pi),
                spin=rng.uniform(-3, 3),
            )
        )
    return out


def _stray_pose(s: Stray, t: float) -> np.ndarray:
    """T_marker_stray at video time ``t`` in [0, 1): a slow loop plus a turn, so it moves between frames."""
    xy = s.centre + s.amplitude * np.sin(2 * np.pi * t + s.phase)
    return make_T(R_z(s.yaw0 + s.spin * t), [xy[0], xy[1], 0.0])


def make_scene(
    setting: str | Setting = "flat",
    seed: int = 0,
    n_frames: int = 100,
    obj: TwinObject | None = None,
    camera: Camera = DEFAULT_CAMERA,
    marker: hio.Marker = DEFAULT_MARKER,
    backgrounds=None,
    with_object: bool = True,
    backend: str = "auto",
) -> TwinScene:
    """Build a scene: the board, the object at its setting's pose, strays, textures and light.

    Parameters
    ----------
    setting : str or Setting
        A name of :data:`SETTINGS` or a Setting.
    seed : int
        Seed of everything random in the video (strays, camera jitter, light jitter, sensor noise).
    n_frames : int
        Length of the full video: frame ``i`` is at time ``i / n_frames`` of the orbit.
    obj : TwinObject, optional
        The object (default: the procedural tool with the committed keypoints when present).
    backgrounds : folder, optional
        A folder of photos; the table and surroundings are drawn from it (by the seed) instead of the built-ins.
    with_object : bool
        False renders the board alone (the calibration set).
    """
    if isinstance(setting, str):
        if setting not in SETTINGS:
            raise ValueError(f"unknown setting {setting!r}; known settings: {sorted(SETTINGS)}")
        setting = SETTINGS[setting]
    if int(n_frames) <= 0:
        raise ValueError(f"n_frames must be positive; got {n_frames}")
    rng = np.random.default_rng([int(seed), 0x7417])
    table_name, surround_name = setting.table, setting.surround
    if backgrounds is not None:
        files = _background_files(backgrounds)
        pick = rng.permutation(len(files))
        table_name, surround_name = files[pick[0]], files[pick[min(1, len(files) - 1)]]
    light = setting.light
    light = replace(
        light,
        azimuth_deg=light.azimuth_deg + rng.uniform(-15, 15),
        elevation_deg=float(np.clip(light.elevation_deg + rng.uniform(-6, 6), 25, 85)),
        intensity=light.intensity * rng.uniform(0.92, 1.08),
    )
    T_marker_obj = None
    if with_object:
        if obj is None:
            obj = _committed_or_default_object()
        T_marker_obj = object_pose(obj, setting.pose, setting.yaw_deg, marker)
    else:
        obj = None
    sc = TwinScene(
        setting=setting, seed=int(seed), n_frames=int(n_frames), camera=camera, marker=marker, obj=obj,
        T_marker_obj=T_marker_obj, table_texture=load_texture(table_name),
        surround_texture=load_texture(surround_name), light=light, strays=[], target=np.zeros(3), backend=backend,
    )
    tt = np.round(np.clip(sc.table_texture, 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)  # sRGB 8 bit: fast lookups
    top = np.concatenate([tt, tt[:, ::-1]], 1)
    sc._table_tex2 = np.ascontiguousarray(np.concatenate([top, top[::-1]], 0))
    x0, x1, y0, y1 = sc.paper_rect()
    keep_out = [(x0 - 0.05, x1 + 0.05, y0 - 0.05, y1 + 0.05)]
    centre = sc.board_centre()
    if obj is not None:
        tris = transform_points(T_marker_obj, obj.mesh.vertices)[obj.mesh.faces]
        sc._obj_tris = tris
        n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        sc._obj_normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)
        sc._obj_caster = RayCaster([tris], backend=backend)
        lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
        keep_out.append((lo[0] - 0.05, hi[0] + 0.05, lo[1] - 0.05, hi[1] + 0.05))
        # orbit a point between the board and the object, lifted towards a tall object's middle
        centre = 0.5 * (centre + np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0]))
        centre[2] = 0.5 * lo[2]
    sc.target = centre
    sc.strays = _make_strays(rng, setting.n_strays, keep_out, centre)
    for st in sc.strays:
        st.caster = RayCaster([st.tris], backend=backend)
        st._albedo_faces = np.tile(st.albedo, (len(st.tris), 1)).astype(np.float32)
    return sc


_OBJECT_CACHE: dict = {}


def _committed_or_default_object() -> TwinObject:
    """The tool with the committed keypoints of data_samples/models, or computed ones when absent."""
    models = config.DATA_SAMPLES / "models"
    key = str(models)
    if key not in _OBJECT_CACHE:
        ply, kp = models / "obj_000001.ply", models / "obj_000001_keypoints.json"
        if ply.is_file() and kp.is_file():
            _OBJECT_CACHE[key] = load_object(ply, kp, obj_id=1)
        else:
            _OBJECT_CACHE[key] = default_object()
    return _OBJECT_CACHE[key]


# --------------------------------------------------------------------------- camera trajectory


def _waves(rng: np.random.Generator, n: int, lo: float, hi: float):
    return rng.uniform(lo, hi, n), rng.uniform(0, 2 * np.pi, n)


def _jitter(t: float, freqs: np.ndarray, phases: np.ndarray) -> float:
    """A smooth wobble of unit RMS: a sum of sinusoids (frequencies in cycles per video)."""
    return float(np.sum(np.sin(2 * np.pi * freqs * t + phases)) / np.sqrt(len(freqs) / 2.0))


def _pose_at(sc: TwinScene, t: float) -> np.ndarray:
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
    return [_pose_at(sc, int(i) / sc.n_frames) for i in ids]


# --------------------------------------------------------------------------- rendering


@dataclass
class Frame:
    """One rendered frame.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
    depth : (H, W) float32, metres along the optical axis, 0 where nothing is hit
    mask : (H, W) bool, the object's full silhouette (ignoring occluders)
    mask_visib : (H, W) bool, its visible part
    T_cam_marker : (4, 4)
    T_cam_obj : (4, 4) or None
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    mask_visib: np.ndarray
    T_cam_marker: np.ndarray
    T_cam_obj: np.ndarray | None = None
    info: dict = field(default_factory=dict)


_SUB = 4  # board supersampling: _SUB x _SUB samples per pixel footprint
_PAPER, _INK = 0.82, 0.035  # reflectance of the white paper and the black squares


def _board_reflectance(sc: TwinScene, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reflectance (float32) of the sheet at marker-frame points (any shape) and whether each is on the sheet."""
    x0, x1, y0, y1 = sc.paper_rect()
    cols, rows = sc.marker.inner_corners
    inv_s = np.float32(1.0 / sc.marker.square)
    on = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
    fi, fj = np.floor(x * inv_s), np.floor(y * inv_s)
    in_sq = (fi >= -1) & (fi <= cols - 1) & (fj >= -1) & (fj <= rows - 1)
    half = (fi + fj) * np.float32(0.5)
    even = half == np.floor(half)
    # With square (-1, -1) (diagonal to corner (0, 0)) black, OpenCV reports corner (0, 0) first whatever the
    # board's orientation in the image; the other colouring makes it start from the opposite end
    # (tests/test_twin.py checks both).
    black = in_sq & (even if sc.first_square_black else ~even)
    return np.where(black, np.float32(_INK), np.float32(_PAPER)), on


@lru_cache(maxsize=2)
def _box_edge_points(flat: bool) -> np.ndarray:
    """Points along the edges of the unit cube (or of the unit square z = 0 when ``flat``), (M, 3)."""
    t = np.linspace(0.0, 1.0, 6)
    zs = (0,) if flat else (0, 1)
    c = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in zs], dtype=np.float64)
    edges = [(i, j) for i in range(len(c)) for j in range(i + 1, len(c)) if np.abs(c[i] - c[j]).sum() == 1]
    pts = np.concatenate([c[i][None] + t[1:-1, None] * (c[j] - c[i])[None] for i, j in edges] + [c])
    pts.setflags(write=False)
    return pts


def _box_pixels(lo, hi, T_cam_marker, camera: Camera, pad: float = 4.0):
    """Flat pixel indices whose rays may hit the axis-aligned box [lo, hi] (marker frame), or None for all.

    The box's edges are sampled and projected with the lens model; their bounding rectangle, padded, holds
    every pixel the box can cover."""
    P = lo + _box_edge_points(bool(hi[2] - lo[2] < 1e-3)) * (hi - lo)
    P_cam = transform_points(T_cam_marker, P)
    if np.any(P_cam[:, 2] <= 1e-3):
        return None
    uv, ok = _project(P_cam, camera)
    if not ok.all():
        # parts outside the lens model's field: their pinhole projections lie beyond the image border in the
        # right direction, which is all the bounding rectangle needs
        uv[~ok] = np.clip(uv[~ok], -pad - 1, [camera.width + pad, camera.height + pad])
    u0, v0 = np.floor(uv.min(0) - pad).astype(int)
    u1, v1 = np.ceil(uv.max(0) + pad).astype(int)
    u0, v0 = max(u0, 0), max(v0, 0)
    u1, v1 = min(u1, camera.width - 1), min(v1, camera.height - 1)
    if u1 < u0 or v1 < v0:
        return np.zeros(0, dtype=np.int64)
    vv, uu = np.mgrid[v0 : v1 + 1, u0 : u1 + 1]
    return (vv * camera.width + uu).ravel()


class _Part:
    """A rigid geometry of the frame: its caster (in its own frame), its pose, its marker-frame bounding box,
    and per-triangle normals (own frame) and albedo."""

    __slots__ = ("caster", "T", "lo", "hi", "normals", "albedo")

    def __init__(self, caster, T, tris, normals, albedo):
        self.caster, self.T, self.normals, self.albedo = caster, T, normals, albedo
        v = tris.reshape(-1, 3)
        lo, hi = v.min(0), v.max(0)
        if T is not None:
            c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            c = c @ T[:3, :3].T + T[:3, 3]
            lo, hi = c.min(0), c.max(0)
        self.lo, self.hi = lo - 1e-4, hi + 1e-4

    def local_rays(self, o, dirs):
        if self.T is None:
            return o, dirs
        R, t = self.T[:3, :3], self.T[:3, 3]
        return R.T @ (o - t), np.asarray(dirs) @ R.astype(np.asarray(dirs).dtype)


class _Casters:
    """The frame's parts (the object, each stray), cast together; each keeps its caster from scene build."""

    def __init__(self, parts):
        self.parts = list(parts)

    def cast(self, o, dirs, T_cam_marker=None, camera=None):
        """First hits of rays from ``o`` (3,): distance (N,) inf on a miss, which part (N,) -1 on a miss, and
        the triangle (N,). With ``T_cam_marker`` and ``camera``, ``dirs`` are the image's pixel rays and each
        part is cast only for the pixels its bounding box can cover."""
        n = len(dirs)
        t = np.full(n, np.inf, dtype=np.float32)
        part = np.full(n, -1, dtype=np.int32)
        prim = np.full(n, -1, dtype=np.int32)
        for k, p in enumerate(self.parts):
            sub = None if T_cam_marker is None else _box_pixels(p.lo, p.hi, T_cam_marker, camera)
            if sub is None:
                sub = np.arange(n)
            if len(sub) == 0:
                continue
            ol, dl = p.local_rays(o, dirs[sub])
            tk, _, pk = p.caster.cast(ol, dl)
            better = tk < t[sub]
            s = sub[better]
            t[s], part[s], prim[s] = tk[better], k, pk[better]
        return t, part, prim

    def first_hit(self, o, dirs):
        return self.cast(o, dirs)[0]

    def occluded_by(self, k: int, origins, dirs) -> np.ndarray:
        """True (N,) where a ray hits part ``k``."""
        p = self.parts[k]
        if p.T is None:
            return p.caster.occluded(origins, dirs)
        R, tt = p.T[:3, :3], p.T[:3, 3]
        return p.caster.occluded((origins - tt) @ R, np.asarray(dirs) @ R)

    def occluded(self, origins, dirs, light_dir=None) -> np.ndarray:
        """True (N,) where a ray hits any part; with one ``light_dir`` only rays through a part's box are cast."""
        out = np.zeros(len(dirs), dtype=bool)
        for p in self.parts:
            if light_dir is None:
                cand = np.arange(len(dirs))
            else:
                cand = np.flatnonzero(_ray_box(origins, light_dir, p.lo, p.hi))
            cand = cand[~out[cand]]
            if len(cand):
                if p.T is None:
                    out[cand] = p.caster.occluded(origins[cand], dirs[cand])
                else:
                    R, tt = p.T[:3, :3], p.T[:3, 3]
                    out[cand] = p.caster.occluded((origins[cand] - tt) @ R, np.asarray(dirs[cand]) @ R)
        return out


def _ray_box(origins, direction, lo, hi) -> np.ndarray:
    """Rays from ``origins`` (N, 3) along one ``direction`` (3,) that pass through the box [lo, hi]."""
    tmin = np.zeros(len(origins))
    tmax = np.full(len(origins), np.inf)
    for k in range(3):
        dk = direction[k]
        if abs(dk) < 1e-12:
            inside = (origins[:, k] >= lo[k]) & (origins[:, k] <= hi[k])
            tmax = np.where(inside, tmax, -1.0)
            continue
        t0 = (lo[k] - origins[:, k]) / dk
        t1 = (hi[k] - origins[:, k]) / dk
        tmin = np.maximum(tmin, np.minimum(t0, t1))
        tmax = np.minimum(tmax, np.maximum(t0, t1))
    return tmax >= tmin


def _shadow_rect(lo, hi, light_dir) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) on the table (z = 0) holding every point the box [lo, hi] can shadow."""
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    s = c[:, 2] / light_dir[2] if abs(light_dir[2]) > 1e-9 else np.zeros(8)
    q = c - np.maximum(s, 0)[:, None] * light_dir[None]
    q = np.concatenate([q, c])
    return q[:, 0].min(), q[:, 0].max(), q[:, 1].min(), q[:, 1].max()


@lru_cache(maxsize=1)
def _srgb_to_linear() -> np.ndarray:
    return ((np.arange(256, dtype=np.float64) / 255.0) ** 2.2).astype(np.float32).reshape(1, 256)


@lru_cache(maxsize=1)
def _gamma_lut() -> np.ndarray:
    """Linear radiance quantised to 1/4096 -> sRGB-like uint8 (gamma 2.2)."""
    return np.round((np.arange(4097, dtype=np.float64) / 4096) ** (1 / 2.2) * 255.0).astype(np.uint8)


@lru_cache(maxsize=8)
def _noise_sigma_lut(noise: float) -> np.ndarray:
    """Noise sigma (DN) of each uint8 level, as a 1 x 256 float32 LUT for cv2.LUT."""
    return (noise * np.sqrt(1.5 + 0.02 * np.arange(256, dtype=np.float64))).astype(np.float32).reshape(1, 256)


def render_frame(sc: TwinScene, T_cam_marker, fid: int = 0, timings: dict | None = None) -> Frame:
    """Render frame ``fid`` seen from ``T_cam_marker``: RGB, depth, masks.

    Frame ``fid`` depends only on the scene (its seed) and ``fid``: strays sit where they are at time
    ``fid / n_frames``, and the sensor noise is drawn from ``(seed, fid)``. ``timings``, a dict, accumulates
    the CPU seconds of each stage (for bench/render.py).
    """
    last = [time.process_time()]

    def tick(name: str) -> None:
        if timings is not None:
            now = time.process_time()
            timings[name] = timings.get(name, 0.0) + now - last[0]
            last[0] = now

    T_cam_marker = as_transform(T_cam_marker, "T_cam_marker")
    cam = sc.camera
    W, H = cam.width, cam.height
    t_video = int(fid) / sc.n_frames
    T_marker_cam = invert_T(T_cam_marker)
    R_mc, o = T_marker_cam[:3, :3], T_marker_cam[:3, 3]
    d_cam = _pixel_directions(cam)
    d = d_cam @ R_mc.T.astype(np.float32)  # marker frame, float32 like embree
    n_pix = len(d)

    # geometry: the object and each stray, each with a caster built with the scene (strays move: rays are
    # brought into their frames instead of rebuilding)
    parts = []
    if sc._obj_caster is not None:
        parts.append(_Part(sc._obj_caster, None, sc._obj_tris, sc._obj_normals, sc.obj.albedo))
    for s in sc.strays:
        parts.append(_Part(s.caster, _stray_pose(s, t_video), s.tris, s.normals, s._albedo_faces))
    casters = _Casters(parts)
    obj_k = 0 if sc._obj_caster is not None else -2
    tick("setup")
    t_mesh, part, prim = casters.cast(o, d, T_cam_marker=T_cam_marker, camera=cam)
    tick("primary rays (embree)")

    # the table: the plane z = 0, intersected exactly (t_pl finite everywhere so the texture lookup needs no mask)
    dz = d[:, 2]
    valid = dz > 1e-6
    t_pl = np.float32(-o[2]) / np.maximum(dz, np.float32(1e-6))
    X = np.float32(o[0]) + t_pl * d[:, 0]
    Y = np.float32(o[1]) + t_pl * d[:, 1]
    half = sc.table_half
    on_table = valid & (np.abs(X - np.float32(sc.target[0])) < half) & (np.abs(Y - np.float32(sc.target[1])) < half)
    t_tab = np.where(on_table, t_pl, np.float32(np.inf))
    use_mesh = t_mesh < t_tab
    t_hit = np.where(use_mesh, t_mesh, t_tab)
    hit = use_mesh | on_table
    light_dir = sc.light.direction()
    light_col = (np.asarray(sc.light.colour) * sc.light.intensity).astype(np.float32)
    amb = (np.asarray(sc.light.ambient_colour) * sc.light.ambient).astype(np.float32)
    tick("table plane")

    # the table and the sheet, shaded over the whole image (most pixels are table); the rest overwrite it
    tex = sc._table_tex2
    k = np.float32(sc.table_texture.shape[1] / sc.table_tile)
    th, tw = tex.shape[:2]
    mu = (X * k).reshape(H, W)
    mv = (Y * k).reshape(H, W)
    mu -= np.floor(mu * np.float32(1.0 / tw)) * np.float32(tw)  # wrap into the mirrored tile
    mv -= np.floor(mv * np.float32(1.0 / th)) * np.float32(th)
    srgb = cv2.remap(tex, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    alb = cv2.LUT(srgb, _srgb_to_linear()).reshape(-1, 3)  # a 256-entry float LUT gives float output
    tick("table texture")
    _board_sheet(sc, X, Y, on_table & ~use_mesh, alb, T_cam_marker)
    tick("board (box filter)")
    lit = on_table.copy()
    if casters.parts:
        cand = on_table & ~use_mesh
        for k_, p in enumerate(casters.parts):
            rx0, rx1, ry0, ry1 = _shadow_rect(p.lo, p.hi, light_dir)
            sub = _box_pixels(np.array([rx0, ry0, -1e-4]), np.array([rx1, ry1, 1e-4]), T_cam_marker, cam)
            if sub is None:
                sub = np.arange(n_pix)
            xs, ys = X[sub], Y[sub]
            sub = sub[(xs >= rx0) & (xs <= rx1) & (ys >= ry0) & (ys <= ry1) & cand[sub] & lit[sub]]
            if len(sub):
                P = np.stack([X[sub], Y[sub], np.full(len(sub), -2e-5, np.float32)], 1).astype(np.float64)
                lit[sub] = ~casters.occluded_by(k_, P, np.broadcast_to(light_dir, (len(sub), 3)))
    tick("table shadows")
    ndl_tab = np.float32(max(-light_dir[2], 0.0))
    rad = alb * np.take(np.stack([amb, amb + ndl_tab * light_col]), lit.view(np.uint8), axis=0)
    tick("table shading")

    # the object and the strays
    mi = np.flatnonzero(use_mesh)
    if len(mi):
        nm = np.empty((len(mi), 3))
        albm = np.empty((len(mi), 3), dtype=np.float32)
        pm, qm = part[mi], prim[mi]
        for kk, p in enumerate(casters.parts):
            sk = pm == kk
            nk = p.normals[qm[sk]]
            nm[sk] = nk if p.T is None else nk @ p.T[:3, :3].T
            albm[sk] = p.albedo[qm[sk]]
        dm = d[mi]
        flip = np.einsum("ij,ij->i", nm, dm) > 0
        nm[flip] *= -1
        ndl = nm @ light_dir
        litm = ndl > 0
        li = np.flatnonzero(litm)
        if len(li):
            P = o + t_hit[mi[li]].astype(np.float64)[:, None] * dm[li] + 5e-5 * nm[li]
            litm[li] = ~casters.occluded(P, np.broadcast_to(light_dir, (len(li), 3)), light_dir)
        diff = np.where(litm, ndl, 0.0).astype(np.float32)
        h = light_dir - dm
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        c = np.clip(np.einsum("ij,ij->i", nm, h), 0, 1).astype(np.float32)
        for _ in range(5):  # Blinn-Phong exponent 32 by squaring
            c *= c
        spec = c * np.float32(0.25) * litm
        rad[mi] = albm * (amb + diff[:, None] * light_col) + spec[:, None] * light_col
    tick("objects (shading, shadows)")

    # what the rays miss: the surroundings, a photo wrapped around the scene
    ms = np.flatnonzero(~hit)
    if len(ms):
        stex = sc.surround_texture
        dm = d[ms].astype(np.float64)
        az = np.arctan2(dm[:, 1], dm[:, 0])
        el = np.arcsin(np.clip(-dm[:, 2], -1, 1))
        th, tw = stex.shape[:2]
        rad[ms] = 0.8 * _sample_texture(stex, (az / np.pi + 1) * tw, (0.5 - el / np.pi) * 2 * th)

    tick("surroundings")
    idx = (np.clip(rad, 0, 1) * np.float32(4096)).astype(np.int32)
    img = np.take(_gamma_lut(), idx).reshape(H, W, 3)  # sRGB uint8
    if sc.setting.optics_blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), sc.setting.optics_blur, borderType=cv2.BORDER_REFLECT)
    if sc.setting.motion_blur > 0:
        img = _motion_blur(sc, img, int(fid))
    if sc.setting.noise > 0:
        # signal-dependent Gaussian noise: sigma^2 = noise^2 (1.5 + 0.02 level) DN^2 (read + shot noise)
        sigma = cv2.LUT(img, _noise_sigma_lut(float(sc.setting.noise)))
        np.multiply(sigma, _noise(sc, fid), out=sigma)
        np.add(sigma, img, out=sigma)
        np.clip(sigma, 0, 255, out=sigma)
        rgb = (sigma + np.float32(0.5)).astype(np.uint8)
    else:
        rgb = img
    tick("gamma, blur, noise")

    depth = np.where(hit, t_hit * d_cam[:, 2], np.float32(0)).astype(np.float32).reshape(H, W)
    is_obj = part == obj_k
    mask_visib = (use_mesh & is_obj).reshape(H, W)
    mask = mask_visib.copy()
    if sc._obj_caster is not None and len(casters.parts) > 1:
        # pixels where a stray hides the object: cast against the object alone
        occl = np.flatnonzero(use_mesh & (part >= 1))
        if len(occl):
            t_o, _, _ = sc._obj_caster.cast(o, d[occl])
            mask.reshape(-1)[occl[np.isfinite(t_o)]] = True
    T_cam_obj = None if sc.T_marker_obj is None else T_cam_marker @ sc.T_marker_obj
    tick("depth, masks")
    return Frame(rgb=rgb, depth=depth, mask=mask, mask_visib=mask_visib, T_cam_marker=T_cam_marker,
                 T_cam_obj=T_cam_obj, info={"casters": casters})


def _noise(sc: TwinScene, fid: int) -> np.ndarray:
    """Unit Gaussian sensor noise (H, W, 3) float32 of frame ``fid``: a window of the scene's noise bank at an
    offset drawn from (seed, fid), so it costs no generation per frame and depends only on the seed and fid."""
    H, W = sc.camera.height, sc.camera.width
    if sc._noise_bank is None:
        rng = np.random.default_rng([sc.seed, 0x5E45])
        sc._noise_bank = rng.standard_normal((H + 64, W + 64, 3), dtype=np.float32)
    rng = np.random.default_rng([sc.seed, int(fid), 0x5E45])
    dy, dx = rng.integers(0, 64, 2)
    n = sc._noise_bank[dy : dy + H, dx : dx + W]
    return n if rng.random() < 0.5 else -n


_EDGE_SUB = 8  # samples per side of a pixel footprint that a checker edge crosses


def _board_sheet(sc: TwinScene, X, Y, table_px, alb, T_cam_marker) -> None:
    """Write the box-filtered reflectance of the printed sheet into ``alb`` (N, 3) at table pixels.

    Each pixel's footprint on the table is the parallelogram spanned by the exact plane hits of its neighbours'
    rays. A pixel whose footprint corners all fall on one colour takes that colour; where a checker or sheet
    edge crosses the footprint, ``_EDGE_SUB`` x ``_EDGE_SUB`` samples over it average the reflectance, and the
    sheet's coverage mixes with the table beneath.
    """
    cam = sc.camera
    W, H = cam.width, cam.height
    x0, x1, y0, y1 = sc.paper_rect()
    pix = _box_pixels(np.array([x0, y0, -1e-4]), np.array([x1, y1, 1e-4]), T_cam_marker, cam, pad=3)
    if pix is None:
        pix = np.arange(W * H)
    if len(pix) == 0:
        return
    r0, r1 = pix[0] // W, pix[-1] // W
    c0, c1 = pix[0] % W, pix[-1] % W
    gx = X.reshape(H, W)[r0 : r1 + 1, c0 : c1 + 1]
    gy = Y.reshape(H, W)[r0 : r1 + 1, c0 : c1 + 1]
    tp = table_px.reshape(H, W)[r0 : r1 + 1, c0 : c1 + 1]
    refl, on = _board_reflectance(sc, gx, gy)
    label = np.where(on, np.where(refl > 0.5 * (_PAPER + _INK), 1, 2), 0).astype(np.uint8)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    band = cv2.dilate(label, cross) != cv2.erode(label, cross)  # an edge passes within a pixel of the centre
    uni = on & ~band & tp
    ur, uc = np.nonzero(uni)
    alb[(ur + r0) * W + (uc + c0)] = refl[ur, uc][:, None]
    er, ec = np.nonzero(band & tp)
    if len(er) == 0:
        return
    h, w = gx.shape
    # footprint axes from the neighbours' plane hits (central differences, one-sided at the border)
    cl, cr = np.maximum(ec - 1, 0), np.minimum(ec + 1, w - 1)
    ru, rd = np.maximum(er - 1, 0), np.minimum(er + 1, h - 1)
    du, dv = (cr - cl).astype(np.float32), (rd - ru).astype(np.float32)
    xu, yu = (gx[er, cr] - gx[er, cl]) / du, (gy[er, cr] - gy[er, cl]) / du
    xv, yv = (gx[rd, ec] - gx[ru, ec]) / dv, (gy[rd, ec] - gy[ru, ec]) / dv
    xc, yc = gx[er, ec], gy[er, ec]
    # the band is conservative: keep as edges only pixels whose footprint corners disagree
    corners = np.array([[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]], np.float32)
    cx = xc[:, None] + corners[None, :, 0] * xu[:, None] + corners[None, :, 1] * xv[:, None]
    cy = yc[:, None] + corners[None, :, 0] * yu[:, None] + corners[None, :, 1] * yv[:, None]
    rc, oc = _board_reflectance(sc, cx, cy)
    same = (rc == rc[:, :1]).all(1) & (oc == oc[:, :1]).all(1)
    fi = (er + r0) * W + (ec + c0)
    s_ = np.flatnonzero(same & oc[:, 0])
    alb[fi[s_]] = rc[s_, :1]
    e = np.flatnonzero(~same)
    if len(e) == 0:
        return
    offs = ((np.arange(_EDGE_SUB) + 0.5) / _EDGE_SUB - 0.5).astype(np.float32)
    ou, ov = (a.ravel()[None] for a in np.meshgrid(offs, offs))
    xs = xc[e, None] + ou * xu[e, None] + ov * xv[e, None]
    ys = yc[e, None] + ou * yu[e, None] + ov * yv[e, None]
    rr, onn = _board_reflectance(sc, xs, ys)
    acc = np.where(onn, rr, np.float32(0)).mean(1, dtype=np.float32)
    cover = onn.mean(1, dtype=np.float32)
    fe = fi[e]
    alb[fe] = acc[:, None] + (1 - cover)[:, None] * alb[fe]


def _motion_blur(sc: TwinScene, img: np.ndarray, fid: int) -> np.ndarray:
    """Blur along the image motion during the exposure (``motion_blur``: its length as a fraction of a frame).

    The motion is the mean displacement of table points seen at a 3 x 3 grid of pixels between the poses at the
    exposure's start and end; one linear kernel is applied to the whole image."""
    e = sc.setting.motion_blur / sc.n_frames
    t = fid / sc.n_frames
    cam = sc.camera
    T_mid = _pose_at(sc, t)
    T_mc = invert_T(T_mid)
    grid = [(u, v) for u in (0.2, 0.5, 0.8) for v in (0.2, 0.5, 0.8)]
    d = _pixel_directions(cam)[[int(v * cam.height) * cam.width + int(u * cam.width) for u, v in grid]]
    dm = d.astype(np.float64) @ T_mc[:3, :3].T
    ok = dm[:, 2] > 1e-3
    if not ok.any():
        return img
    P = T_mc[:3, 3] + (-T_mc[2, 3] / dm[ok, 2])[:, None] * dm[ok]
    uv0, ok0 = _project(transform_points(_pose_at(sc, t - e / 2), P), cam)
    uv1, ok1 = _project(transform_points(_pose_at(sc, t + e / 2), P), cam)
    if not (ok0 & ok1).any():
        return img
    dv = (uv1 - uv0)[ok0 & ok1].mean(0)
    L = float(np.hypot(*dv))
    if L < 0.5:
        return img
    n = int(np.ceil(L)) | 1
    k = np.zeros((n, n), np.float32)
    c = n // 2
    for s in np.linspace(-0.5, 0.5, 4 * n):
        k[int(round(c + s * dv[1])), int(round(c + s * dv[0]))] += 1
    return cv2.filter2D(img, -1, k / k.sum(), borderType=cv2.BORDER_REFLECT)


# --------------------------------------------------------------------------- labels


def board_visible(sc: TwinScene, T_cam_marker, casters=None, margin_px: float = 6.0) -> bool:
    """True when every square corner of the board (outer ones included) is in the image, ``margin_px`` from its
    border, and no object or stray hides it: the frames where the board must be detected."""
    cols, rows = sc.marker.inner_corners
    s = sc.marker.square
    g = np.mgrid[-1 : cols + 1, -1 : rows + 1].T.reshape(-1, 2) * s
    P = np.concatenate([g, np.zeros((len(g), 1))], 1)
    P_cam = transform_points(T_cam_marker, P)
    uv, ok = _project(P_cam, sc.camera)
    cam = sc.camera
    inside = ok & (uv[:, 0] >= margin_px) & (uv[:, 0] <= cam.width - 1 - margin_px)
    inside &= (uv[:, 1] >= margin_px) & (uv[:, 1] <= cam.height - 1 - margin_px)
    if not inside.all():
        return False
    if casters is None:
        return True
    o = invert_T(T_cam_marker)[:3, 3]
    v = P - o
    dist = np.linalg.norm(v, axis=1)
    t = casters.first_hit(o, v / dist[:, None])
    return bool(np.all(t > dist - 1e-4))


def frame_labels(sc: TwinScene, frame: Frame) -> dict:
    """Exact labels of a rendered frame: keypoints (K, 3) u, v, visible; BOP gt_info; the board flag.

    A keypoint is visible when it projects into the image, faces the camera, the ray from the camera reaches
    it before anything else, and its pixel shows it (the pixel's ray meets the keypoint's surface).
    """
    out = {"board_visible": board_visible(sc, frame.T_cam_marker, frame.info.get("casters"))}
    if sc.obj is None:
        return out
    cam = sc.camera
    T_cam_obj = frame.T_cam_obj
    kp_cam = transform_points(T_cam_obj, sc.obj.keypoints)
    uv, ok = _project(kp_cam, cam)
    in_img = ok & (uv[:, 0] > -0.5) & (uv[:, 0] < cam.width - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < cam.height - 0.5)
    T_marker_cam = invert_T(frame.T_cam_marker)
    o = T_marker_cam[:3, 3]
    kp_m = transform_points(sc.T_marker_obj, sc.obj.keypoints)
    v = kp_m - o
    dist = np.linalg.norm(v, axis=1)
    dirs = v / dist[:, None]
    t = frame.info["casters"].first_hit(o, dirs)
    unocc = np.abs(t - dist) < 1e-3
    n_m = sc.obj.keypoint_normals @ sc.T_marker_obj[:3, :3].T
    facing = np.einsum("ij,ij->i", n_m, dirs) < -0.15
    vis = in_img & unocc & facing
    # ... and seen at its pixel: the nearest pixel's ray meets the keypoint's own surface (its tangent plane,
    # within 0.5 mm), not an edge in front of it that the exact ray to the keypoint just clears
    d_pix = _pixel_directions(cam)
    n_c = sc.obj.keypoint_normals @ T_cam_obj[:3, :3].T
    for k in np.flatnonzero(vis):
        c, r = int(round(uv[k, 0])), int(round(uv[k, 1]))
        c, r = min(max(c, 0), cam.width - 1), min(max(r, 0), cam.height - 1)
        ray = d_pix[r * cam.width + c].astype(np.float64)
        den = float(n_c[k] @ ray)
        z_plane = (n_c[k] @ kp_cam[k]) / den * ray[2] if abs(den) > 1e-9 else np.inf
        if not (frame.mask_visib[r, c] and abs(frame.depth[r, c] - z_plane) < 5e-4):
            vis[k] = False
    out["keypoints"] = np.concatenate([uv, vis[:, None].astype(np.float64)], 1)
    # BOP gt_info
    if sc._obj_vertices is None:
        sc._obj_vertices = np.unique(np.asarray(sc.obj.mesh.vertices), axis=0)
    V_cam = transform_points(T_cam_obj, sc._obj_vertices)
    uv_v, _ = _project(V_cam[V_cam[:, 2] > 1e-3], cam) if np.any(V_cam[:, 2] > 1e-3) else (np.zeros((0, 2)), None)
    if len(uv_v):
        x_lo, y_lo = np.floor(uv_v.min(0))
        x_hi, y_hi = np.ceil(uv_v.max(0))
        bbox_obj = [int(x_lo), int(y_lo), int(x_hi - x_lo), int(y_hi - y_lo)]
    else:
        bbox_obj = [-1, -1, -1, -1]
    mv8 = frame.mask_visib.view(np.uint8)
    n_vis = int(cv2.countNonZero(mv8))
    bbox_visib = [int(x) for x in cv2.boundingRect(mv8)] if n_vis else [-1, -1, -1, -1]
    n_all = int(cv2.countNonZero(frame.mask.view(np.uint8)))
    n_valid = int(cv2.countNonZero((frame.mask & (frame.depth > 0)).view(np.uint8)))
    out["gt_info"] = {
        "bbox_obj": bbox_obj, "bbox_visib": bbox_visib, "px_count_all": n_all, "px_count_valid": n_valid,
        "px_count_visib": n_vis, "visib_fract": float(n_vis / n_all) if n_all else 0.0,
    }
    return out


# --------------------------------------------------------------------------- writing scenes


def _check_positive(value, name: str) -> int:
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive integer; got {value!r}") from None
    if v <= 0 or v != value:
        raise ValueError(f"{name} must be a positive integer; got {value!r}")
    return v


def render_scene(
    out,
    setting: str | Setting = "flat",
    seed: int = 0,
    n_frames: int = 100,
    frame_ids=None,
    obj: TwinObject | None = None,
    backgrounds=None,
    overwrite: bool = False,
    progress: bool = False,
    backend: str = "auto",
) -> Path:
    """Render one capture video as a BOP scene folder ``out`` with exact ground truth.

    Writes rgb/, depth/ (uint16 mm), mask/, mask_visib/, scene_camera.json (true K, dist, T_cam_marker and
    "board_visible"), scene_gt.json, scene_gt_info.json, scene_kpts.json, marker.json and twin_gt.json
    (T_marker_obj in metres, per-frame flags, the setting). ``frame_ids`` renders a subset of the
    ``n_frames``-frame video with the same ids and identical pixels. Returns ``out``.
    """
    n_frames = _check_positive(n_frames, "n_frames")
    ids = list(range(n_frames)) if frame_ids is None else [int(i) for i in frame_ids]
    bad = [i for i in ids if not 0 <= i < n_frames]
    if bad:
        raise ValueError(f"frame ids must lie in [0, {n_frames}); got {bad[:5]}")
    out = Path(out)
    if (out / "scene_camera.json").exists() and not overwrite:
        raise FileExistsError(f"{out} already holds a scene; pass overwrite=True (--overwrite) to replace it")
    sc = make_scene(setting, seed, n_frames, obj=obj, backgrounds=backgrounds, backend=backend)
    cam = sc.camera
    cameras, gts, infos, kpts, flags = {}, {}, {}, {}, {}
    poses = camera_trajectory(sc, ids)
    it = zip(ids, poses)
    if progress:
        try:
            from tqdm.auto import tqdm

            it = tqdm(list(it), desc=f"render {out.name}", leave=False, disable=None)
        except ImportError:
            pass
    for fid, T in it:
        fr = render_frame(sc, T, fid)
        lab = frame_labels(sc, fr)
        name = f"{fid:06d}"
        hio.write_image(out / "rgb" / f"{name}.png", fr.rgb, overwrite=overwrite)
        hio.write_depth(out / "depth" / f"{name}.png", fr.depth, overwrite=overwrite)
        hio.write_image(out / "mask" / f"{name}_000000.png", fr.mask.astype(np.uint8) * 255, overwrite=overwrite)
        hio.write_image(out / "mask_visib" / f"{name}_000000.png", fr.mask_visib.astype(np.uint8) * 255,
                        overwrite=overwrite)
        cameras[fid] = hio.Camera(K=cam.K_array, depth_scale=1.0, T_cam_marker=T, dist=cam.dist_array,
                                       extra={"board_visible": lab["board_visible"]})
        gts[fid] = [hio.GTInstance(obj_id=sc.obj.obj_id, T_cam_obj=fr.T_cam_obj)]
        infos[fid] = [lab["gt_info"]]
        kpts[fid] = [{"obj_id": sc.obj.obj_id, "keypoints": lab["keypoints"]}]
        flags[str(fid)] = {"board_visible": lab["board_visible"], "visib_fract": lab["gt_info"]["visib_fract"],
                           "n_keypoints_visible": int(lab["keypoints"][:, 2].sum())}
    hio.write_scene_camera(out / "scene_camera.json", cameras, overwrite=overwrite)
    hio.write_scene_gt(out / "scene_gt.json", gts, overwrite=overwrite)
    hio.write_scene_gt_info(out / "scene_gt_info.json", infos, overwrite=overwrite)
    hio.write_scene_kpts(out / "scene_kpts.json", kpts, overwrite=overwrite)
    hio.write_marker(out / "marker.json", sc.marker, overwrite=overwrite)
    twin_gt = {
        "T_marker_obj": sc.T_marker_obj.tolist(), "units": "m", "obj_id": sc.obj.obj_id,
        "setting": sc.setting.name, "pose": sc.setting.pose, "seed": sc.seed, "n_frames": n_frames,
        "table": _tex_label(sc.setting.table if backgrounds is None else "photo"),
        "light": {"direction_to_light": sc.light.direction().tolist(), "intensity": sc.light.intensity,
                  "colour": list(sc.light.colour), "ambient": sc.light.ambient},
        "keypoint_names": list(sc.obj.names), "frames": flags,
    }
    hio.write_json(out / "twin_gt.json", twin_gt, overwrite=overwrite)
    return out


def load_twin_scene(scene_dir) -> TwinScene:
    """Rebuild the TwinScene of a rendered scene folder from its twin_gt.json (setting, seed, n_frames), e.g.
    to draw its camera trajectory (:func:`camera_trajectory`) or its 3D layout (:func:`scene_geometry`).

    Only scenes of the built-in settings and object can be rebuilt (those of ``make samples``)."""
    scene_dir = Path(scene_dir)
    tg = hio.read_json(scene_dir / "twin_gt.json")
    for key in ("setting", "seed", "n_frames"):
        if key not in tg:
            raise ValueError(f"{scene_dir / 'twin_gt.json'} is missing the key '{key}'")
    sc = make_scene(tg["setting"], int(tg["seed"]), int(tg["n_frames"]))
    if "T_marker_obj" in tg and not np.allclose(np.asarray(tg["T_marker_obj"]), sc.T_marker_obj, atol=1e-9):
        raise ValueError(f"{scene_dir} was rendered with another object or pose than the built-in one")
    return sc


def _tex_label(name: str) -> str:
    return Path(name).name


def scene_geometry(sc: TwinScene) -> dict:
    """What a 3D view of the scene needs, marker frame, metres: the object mesh placed (``object_vertices``
    (V, 3), ``object_faces`` (F, 3), ``object_colors`` (F, 3) sRGB in [0, 1]), the board's inner corners
    ``corners`` (N, 3), the sheet's outline ``paper`` (4, 3), the squares ``squares`` (list of (4, 3) black
    squares), ``T_marker_obj`` and the camera's ``K``, ``dist``, ``width``, ``height``."""
    x0, x1, y0, y1 = sc.paper_rect()
    cols, rows = sc.marker.inner_corners
    s = sc.marker.square
    squares = []
    for i in range(-1, cols):
        for j in range(-1, rows):
            if (i + j) % 2 == 0:
                squares.append(np.array([[i, j, 0], [i + 1, j, 0], [i + 1, j + 1, 0], [i, j + 1, 0]], float) * s)
    out = {
        "corners": sc.marker.object_points(),
        "paper": np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float),
        "squares": squares,
        "K": sc.camera.K_array, "dist": sc.camera.dist_array, "width": sc.camera.width, "height": sc.camera.height,
        "T_marker_obj": None if sc.T_marker_obj is None else sc.T_marker_obj.copy(),
    }
    if sc.obj is not None:
        out["object_vertices"] = transform_points(sc.T_marker_obj, sc.obj.mesh.vertices)
        out["object_faces"] = np.asarray(sc.obj.mesh.faces)
        out["object_colors"] = np.clip(sc.obj.albedo, 0, 1) ** (1 / 2.2)
    return out


# --------------------------------------------------------------------------- the calibration set


def calibration_poses(n: int, seed: int = 0, camera: Camera = DEFAULT_CAMERA, marker: hio.Marker = DEFAULT_MARKER):
    """``n`` board poses T_cam_marker for a calibration set that covers the image, corners near its edges.

    Pose ``i`` depends only on ``(seed, i)``. The first nine put the board near the image's four corners, four
    edge midpoints and centre; the rest are random. Every pose keeps all square corners inside the image.
    """
    n = _check_positive(n, "n")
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
                au, av = anchors[i]
                au, av = au + rng.uniform(-0.04, 0.04), av + rng.uniform(-0.04, 0.04)
            else:
                au, av = rng.uniform(0.25, 0.75), rng.uniform(0.25, 0.75)
            dist = rng.uniform(0.42, 0.62)
            tilt_axis = rng.uniform(0, 2 * np.pi)
            tilt = np.radians(rng.uniform(10, 40))
            ax = np.array([np.cos(tilt_axis), np.sin(tilt_axis), 0.0])
            R_tilt = cv2.Rodrigues(ax * tilt)[0]
            R = R_tilt @ R_z(np.radians(rng.uniform(-25, 25)) + (np.pi if rng.random() < 0.25 else 0.0))
            ray = undistort_pixels([[au * camera.width, av * camera.height]], camera.K_array, camera.dist_array)[0]
            c_cam = np.array([ray[0], ray[1], 1.0]) * dist
            t = c_cam - R @ centre
            T = make_T(R, t)
            uv, ok = _project(transform_points(T, P), camera)
            m = 4.0
            if ok.all() and uv[:, 0].min() > m and uv[:, 1].min() > m and uv[:, 0].max() < camera.width - 1 - m \
                    and uv[:, 1].max() < camera.height - 1 - m:
                poses.append(T)
                break
        else:
            raise ValueError(f"could not place calibration board {i} inside the image")
    return poses


def render_calibration(out, n: int = 15, seed: int = 0, ids=None, overwrite: bool = False, backgrounds=None) -> Path:
    """Board-only calibration images ``out/000000.png ...``, with marker.json, intrinsics_gt.yml (the true K and
    dist) and camera_gt.json (the true T_cam_marker of each image, scene_camera.json format). ``ids`` renders a
    subset of the ``n`` images (same names, same pixels)."""
    n = _check_positive(n, "n")
    ids = list(range(n)) if ids is None else [int(i) for i in ids]
    out = Path(out)
    sc = make_scene("calibration", seed, n_frames=n, with_object=False, backgrounds=backgrounds)
    poses = calibration_poses(n, seed, sc.camera, sc.marker)
    cams = {}
    for i in ids:
        fr = render_frame(sc, poses[i], i)
        hio.write_image(out / f"{i:06d}.png", fr.rgb, overwrite=overwrite)
        cams[i] = hio.Camera(K=sc.camera.K_array, T_cam_marker=poses[i], dist=sc.camera.dist_array)
    hio.write_marker(out / "marker.json", sc.marker, overwrite=overwrite)
    intr = hio.Camera(K=sc.camera.K_array, dist=sc.camera.dist_array, width=sc.camera.width,
                          height=sc.camera.height, rms=0.0)
    hio.write_intrinsics(out / "intrinsics_gt.yml", intr, overwrite=overwrite)
    hio.write_scene_camera(out / "camera_gt.json", cams, overwrite=overwrite)
    return out


# --------------------------------------------------------------------------- the workbook's samples

#: scene -> (setting, seed); the full videos have N_FULL frames, quick mode renders every k-th.
SAMPLE_SCENES = {
    "train_a": ("flat", 101),
    "train_b": ("standing", 102),
    "train_c": ("side", 103),
    "val_bg1": ("bg1", 201),
    "val_bg2": ("bg2", 202),
}
CALIBRATION_SEED = 7


def sample_plan(quick: bool | None = None) -> dict:
    """What ``make samples`` renders: per scene its setting, seed, full length and the frame ids rendered.

    Quick mode renders every k-th frame of the same videos (ids kept, pixels identical)."""
    quick = config.QUICK if quick is None else bool(quick)
    n_train, n_val, n_cal = 300, 100, 15
    step_train, step_val = (18, 8) if quick else (1, 1)
    plan = {
        "format": 1, "renderer": RENDER_VERSION, "mode": "quick" if quick else "full",
        "calibration": {"seed": CALIBRATION_SEED, "n": n_cal, "ids": list(range(n_cal))},
        "scenes": {},
    }
    for name, (setting, seed) in SAMPLE_SCENES.items():
        n, step = (n_train, step_train) if name.startswith("train") else (n_val, step_val)
        plan["scenes"][name] = {"setting": setting, "seed": seed, "n_frames": n, "frame_ids": list(range(0, n, step))}
    return plan


def _model_digest() -> str:
    import hashlib

    h = hashlib.sha256()
    for f in ("obj_000001.ply", "obj_000001_keypoints.json"):
        p = config.DATA_SAMPLES / "models" / f
        h.update(p.read_bytes() if p.is_file() else b"none")
    return h.hexdigest()[:16]


def ensure_models(folder=None, overwrite: bool = False) -> Path:
    """Write data_samples/models (the procedural tool, models_info.json, keypoints JSON and .pp) if absent."""
    folder = Path(folder) if folder is not None else config.DATA_SAMPLES / "models"
    if overwrite or not (folder / "obj_000001.ply").is_file():
        write_model_files(folder, default_object(), overwrite=True)
        _OBJECT_CACHE.clear()
    return folder


def _manifest_matches(manifest: Path, plan: dict) -> bool:
    if not manifest.is_file():
        return False
    try:
        return hio.read_json(manifest) == json.loads(json.dumps(plan))
    except ValueError:
        return False


class _Lock:
    """An exclusive lock on a file (POSIX flock), so concurrent `make samples` runs render once; elsewhere a
    no-op."""

    def __init__(self, path: Path):
        self.path, self.f = Path(path), None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(self.path, "a")
        fcntl.flock(self.f.fileno(), fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc):
        if self.f is not None:
            self.f.close()  # closing releases the lock
        return False


def render_samples(out=None, quick: bool | None = None, force: bool = False, progress: bool = True,
                   plan: dict | None = None) -> Path:
    """Render the workbook's sample data into ``out`` (default helpers.config.GENERATED, for the mode).

    A no-op when ``out/.complete`` matches the plan. Otherwise everything is rendered into a temporary sibling
    folder, the manifest is written last, and the folder is swapped in, so a half-written folder never looks
    complete. Concurrent runs wait for each other (a lock file beside ``out``) and the later ones find the
    samples done. ``plan`` (default :func:`sample_plan`) lists what to render."""
    quick = config.QUICK if quick is None else bool(quick)
    out = Path(out) if out is not None else (config.DATA_SAMPLES / "generated" / ("quick" if quick else "full"))
    plan = dict(sample_plan(quick) if plan is None else plan)
    manifest = out / ".complete"
    with _Lock(out.parent / f".{out.name}.lock"):
        ensure_models()
        plan["model"] = _model_digest()
        if not force and _manifest_matches(manifest, plan):
            print(f"samples up to date in {out}")
            return out
        tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        t0 = time.perf_counter()
        try:
            cal = plan["calibration"]
            render_calibration(tmp / "calibration", cal["n"], cal["seed"], ids=cal["ids"])
            for name, p in plan["scenes"].items():
                render_scene(tmp / name, p["setting"], p["seed"], p["n_frames"], p["frame_ids"], progress=progress)
                print(f"  {name}: {len(p['frame_ids'])} frames ({time.perf_counter() - t0:.0f} s)")
            hio.write_json(tmp / ".complete", plan)
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            if out.exists():
                out.rename(old)
            tmp.rename(out)
            if old.exists():
                shutil.rmtree(old)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    print(f"samples rendered in {out} ({time.perf_counter() - t0:.0f} s)")
    return out


def ensure_samples(quick: bool | None = None) -> Path:
    """The sample data folder for the mode, rendered first when missing or out of date (for notebooks)."""
    return render_samples(quick=quick, progress=False)


# --------------------------------------------------------------------------- command line


def main(argv: list[str] | None = None) -> int:
    """``python -m helpers twin --out DIR --frames N --seed S [--setting NAME] [--backgrounds DIR]``."""
    ap = argparse.ArgumentParser(prog="python -m helpers twin", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="scene folder to write (BOP layout)")
    ap.add_argument("--frames", type=int, default=100, help="number of frames (default 100)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the video (default 0)")
    ap.add_argument("--setting", default="flat", help=f"one of {', '.join(sorted(SETTINGS))} (default flat)")
    ap.add_argument("--backgrounds", default=None, help="folder of photos for the table and surroundings")
    ap.add_argument("--mesh", default=None, help="a PLY/OBJ mesh (mm) to use instead of the procedural tool")
    ap.add_argument("--keypoints", default=None, help="keypoints file for --mesh (default: farthest-point sampled)")
    ap.add_argument("--calibration", type=int, default=0, help="also render N board-only images to OUT/calibration")
    ap.add_argument("--motion-blur", type=float, default=None, help="exposure as a fraction of a frame (default 0)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing scene")
    a = ap.parse_args(argv)
    if a.setting not in SETTINGS:
        raise ValueError(f"unknown setting {a.setting!r}; known settings: {sorted(SETTINGS)}")
    _check_positive(a.frames, "--frames")
    if a.calibration < 0:
        raise ValueError(f"--calibration must be >= 0; got {a.calibration}")
    setting = SETTINGS[a.setting]
    if a.motion_blur is not None:
        if a.motion_blur < 0:
            raise ValueError(f"--motion-blur must be >= 0; got {a.motion_blur}")
        setting = replace(setting, motion_blur=a.motion_blur)
    obj = None
    out = Path(a.out)
    if a.mesh is not None:
        obj = load_object(a.mesh, a.keypoints)
    if a.backgrounds is not None:
        _background_files(a.backgrounds)
    t0 = time.perf_counter()
    render_scene(out, setting, a.seed, a.frames, obj=obj, backgrounds=a.backgrounds, overwrite=a.overwrite,
                 progress=True)
    write_model_files(out / "models", obj if obj is not None else _committed_or_default_object(), overwrite=True)
    if a.calibration:
        render_calibration(out / "calibration", a.calibration, a.seed, overwrite=a.overwrite,
                           backgrounds=a.backgrounds)
    print(f"wrote {out} ({a.frames} frames, {time.perf_counter() - t0:.1f} s)")
    return 0


def main_samples(argv: list[str] | None = None) -> int:
    """``python -m helpers samples [--force] [--out DIR]``: render data_samples/generated for the mode."""
    ap = argparse.ArgumentParser(prog="python -m helpers samples", description="render the sample videos")
    ap.add_argument("--out", default=None, help="folder (default helpers.config.GENERATED)")
    ap.add_argument("--force", action="store_true", help="re-render even when the manifest matches")
    ap.add_argument("--quick", action="store_true", default=None, help="quick mode (default: WORKBOOK_QUICK)")
    a = ap.parse_args(argv)
    render_samples(a.out, quick=a.quick, force=a.force)
    return 0
