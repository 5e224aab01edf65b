"""The synthetic twin's scene, a digital twin of the paper's capture setup (Section IV): the capture settings, a
printed checkerboard on a textured table, the object at rest beside it, a few stray objects that move between
frames, ambient plus directional light with cast shadows (the hand-held camera orbits it: :mod:`.camera`).

Frames: ``marker`` is the world (OpenCV's board frame: inner corner (col, row) at (col, row, 0) * square, z
into the table, so "up" is -z), ``cam`` is OpenCV's camera (x right, y down, z forward), ``obj`` the model's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

from ..core import config, io
from ..core.camera import Camera
from ..core.geometry import R_z, make_T, transform_points
from ..core.raycast import RayCaster
from .objects import (
    LOOKALIKE_TEXTURES,
    TRAINING_LOOKALIKE_TEXTURES,
    TwinObject,
    background_files,
    default_object,
    load_object,
    load_texture,
    lookalike_texture,
    object_palette,
    write_model_files,
)

__all__ = ["positive_int", "DEFAULT_CAMERA", "DEFAULT_MARKER", "Light", "Setting", "SETTINGS",
           "TEST_TEXTURES", "scene_texture", "Stray", "TwinScene", "object_pose", "stray_pose", "make_scene",
           "committed_object", "load_twin_scene", "scene_geometry", "ensure_models"]

#: The twin's camera: K (3, 3) px, OpenCV's (k1, k2, p1, p2, k3), 640 x 480 px (arrays read-only: it is shared).
DEFAULT_CAMERA = Camera(K=np.array([[600.0, 0.0, 322.4], [0.0, 600.0, 238.7], [0.0, 0.0, 1.0]]),
                        dist=np.array([-0.14, 0.06, 0.0006, -0.0004, 0.0]), width=640, height=480)
DEFAULT_CAMERA.K.setflags(write=False)
DEFAULT_CAMERA.dist.setflags(write=False)
DEFAULT_MARKER = io.Marker(inner_corners=(9, 6), square=0.025)


@dataclass(frozen=True)
class Light:
    """Ambient plus one directional light (marker frame; elevation above the table, azimuth about -z)."""

    azimuth_deg: float = 40.0
    elevation_deg: float = 55.0
    intensity: float = 0.85
    color: tuple = (1.0, 0.96, 0.88)
    ambient: float = 0.32
    ambient_color: tuple = (0.92, 0.95, 1.0)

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
    ``motion_blur`` the exposure as a fraction of a frame (0: none). ``exposure`` and ``white_balance`` (r, g, b)
    scale the linear radiance before the sensor's gamma, as a camera's auto exposure and white balance do.
    ``distractors``: mesh files (mm) that stand on the table as clutter around the object (:mod:`.clutter`),
    each recoloured with probability ``recolour``.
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
    exposure: float = 1.0
    white_balance: tuple = (1.0, 1.0, 1.0)
    distractors: tuple = ()
    recolour: float = 0.0


SETTINGS: dict[str, Setting] = {
    # The capture videos walk all the way round the object, so the networks see it from every side a robot
    # may meet it (on a 230 deg arc, the validation videos' views lay up to 72 deg from any training view);
    # all but the standing tool's, which hides the board from the far side (5 of 17 frames on a full circle).
    # They swing the camera up and down 10.5 times over 300 frames, so each side is seen from every elevation
    # of the orbit (with 1.5 swings over 100 frames, validation views lay up to 26 deg from any training view).
    "flat": Setting("flat", pose="flat", yaw_deg=8.0, table="wood", surround="coffee", orbit_sweep_deg=360.0,
                    light=Light(35.0, 58.0, 0.85, (1.0, 0.95, 0.86), 0.30), orbit_elevation_cycles=10.5),
    "standing": Setting("standing", pose="standing", yaw_deg=-30.0, table="brick", surround="chelsea",
                        light=Light(150.0, 48.0, 0.75, (0.90, 0.95, 1.0), 0.36), orbit_elevation_cycles=10.5),
    "side": Setting("side", pose="side", yaw_deg=20.0, table="cloth", surround="rocket", orbit_sweep_deg=360.0,
                    light=Light(-60.0, 65.0, 0.95, (1.0, 0.90, 0.78), 0.26), orbit_elevation_cycles=10.5),
    "bg1": Setting("bg1", pose="side", yaw_deg=-55.0, table="grass", surround="astronaut",
                   light=Light(100.0, 52.0, 0.80, (1.0, 1.0, 0.95), 0.33)),
    "bg2": Setting("bg2", pose="flat", yaw_deg=120.0, table="gravel", surround="camera",
                   light=Light(-130.0, 60.0, 0.90, (0.95, 0.92, 1.0), 0.30)),
    "calibration": Setting("calibration", pose="flat", table="felt", surround="moon", n_strays=0,
                           light=Light(60.0, 70.0, 0.70, (1.0, 1.0, 1.0), 0.40)),
}

#: The held-out test videos' settings: each capture setting as it is (pose, light, orbit), dressed in textures used
#: by nothing else (:data:`.objects.HELD_OUT_TEXTURES`), so neither training nor tuning saw their table or surroundings.
TEST_TEXTURES = {
    "flat": ("heldout_slate", "heldout_terrazzo"),
    "side": ("heldout_tiles", "heldout_plaid"),
    "standing": ("heldout_cork", "heldout_mosaic"),
    "bg1": ("heldout_concrete", "heldout_burlap"),
    "bg2": ("heldout_linoleum", "heldout_stripes"),
}
SETTINGS.update({f"test_{base}": replace(SETTINGS[base], name=f"test_{base}", table=table, surround=surround)
                 for base, (table, surround) in TEST_TEXTURES.items()})
#: A held-out look-alike setting: the flat capture on a table and surroundings in the object's own colours
#: (:data:`.objects.LOOKALIKE_TEXTURES`), where a detector that learnt the object's palette, not its shape, fails.
SETTINGS["test_lookalike"] = replace(SETTINGS["flat"], name="test_lookalike", table="lookalike_stripes",
                                     surround="lookalike_cells")
#: ... and its tuning twin: the side capture in other look-alike patterns, for choices between networks
SETTINGS["tune_lookalike"] = replace(SETTINGS["side"], name="tune_lookalike", table="lookalike_checks",
                                     surround="lookalike_rings")


def positive_int(value, name: str) -> int:
    """``value`` as an int, or ValueError naming ``name`` when it is not a positive integer."""
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive integer; got {value!r}") from None
    if v <= 0 or v != value:
        raise ValueError(f"{name} must be a positive integer; got {value!r}")
    return v


# --------------------------------------------------------------------------- the scene


@dataclass
class Stray:
    """A distractor on the table: a unit shape scaled, colored, moving along a small loop."""

    tris: np.ndarray  # (T, 3, 3) in its own frame (bottom at z = 0, up is -z), metres
    normals: np.ndarray  # (T, 3)
    albedo: np.ndarray  # (T, 3) float32, one color for every face
    centre: np.ndarray  # (2,) xy, marker frame
    amplitude: np.ndarray  # (2,) metres
    phase: np.ndarray  # (2,)
    yaw0: float
    spin: float
    caster: RayCaster  # of ``tris``, in the stray's own frame


@dataclass
class TwinScene:
    """Everything that is fixed during one video. Build with :func:`make_scene`."""

    setting: Setting
    seed: int
    n_frames: int
    camera: Camera
    marker: io.Marker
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


def object_pose(obj: TwinObject, pose: str, yaw_deg: float, marker: io.Marker) -> np.ndarray:
    """T_marker_obj: the object resting on the table beside the board (on its -y side), 5 cm from the sheet.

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
    t = [(cols - 1) * s / 2 - (lo[0] + hi[0]) / 2, paper_y0 - 0.05 - hi[1], -hi[2]]  # rests on z = 0 (down is +z)
    return make_T(R, np.array(t))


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
        tris, albedo = m.triangles.copy(), np.tile(rgb.astype(np.float32), (len(m.faces), 1))
        out.append(Stray(tris=tris, normals=m.face_normals.copy(), albedo=albedo, centre=c, amplitude=amp,
                         phase=rng.uniform(0, 2 * np.pi, 2), yaw0=rng.uniform(0, 2 * np.pi), spin=rng.uniform(-3, 3),
                         caster=RayCaster([tris])))
    return out


def stray_pose(s: Stray, t: float) -> np.ndarray:
    """T_marker_stray at video time ``t`` in [0, 1): a slow loop plus a turn, so it moves between frames."""
    xy = s.centre + s.amplitude * np.sin(2 * np.pi * t + s.phase)
    return make_T(R_z(s.yaw0 + s.spin * t), [xy[0], xy[1], 0.0])


def make_scene(setting: str | Setting = "flat", seed: int = 0, n_frames: int = 100, obj: TwinObject | None = None,
               backgrounds=None, with_object: bool = True) -> TwinScene:
    """Build a scene: the board, the object at its setting's pose, strays, textures and light.

    ``setting`` is a name of :data:`SETTINGS` or a Setting; ``seed`` seeds everything random in the video (strays,
    camera jitter, light jitter, sensor noise); frame ``i`` is at time ``i / n_frames`` of the orbit. ``obj``
    defaults to the procedural tool with the committed keypoints (:func:`committed_object`); ``backgrounds``, a
    folder of photos, replaces the built-in table and surroundings (drawn by the seed); ``with_object=False``
    renders the board alone (the calibration set).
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
        files = background_files(backgrounds)
        pick = rng.permutation(len(files))
        table_name, surround_name = files[pick[0]], files[pick[min(1, len(files) - 1)]]
    L = setting.light
    light = replace(L, azimuth_deg=L.azimuth_deg + rng.uniform(-15, 15),
                    elevation_deg=float(np.clip(L.elevation_deg + rng.uniform(-6, 6), 25, 85)),
                    intensity=L.intensity * rng.uniform(0.92, 1.08))
    obj = (obj or committed_object()) if with_object else None
    T_marker_obj = None if obj is None else object_pose(obj, setting.pose, setting.yaw_deg, DEFAULT_MARKER)
    sc = TwinScene(
        setting=setting, seed=int(seed), n_frames=int(n_frames), camera=DEFAULT_CAMERA, marker=DEFAULT_MARKER, obj=obj,
        T_marker_obj=T_marker_obj, table_texture=scene_texture(table_name, obj),
        surround_texture=scene_texture(surround_name, obj), light=light, strays=[], target=np.zeros(3),
    )
    tt = np.round(np.clip(sc.table_texture, 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)  # sRGB 8 bit: fast lookups
    top = np.concatenate([tt, tt[:, ::-1]], 1)
    sc._table_tex2 = np.ascontiguousarray(np.concatenate([top, top[::-1]], 0))
    x0, x1, y0, y1 = sc.paper_rect()
    keep_out = [(x0 - 0.05, x1 + 0.05, y0 - 0.05, y1 + 0.05)]
    cols, rows = sc.marker.inner_corners
    centre = np.array([(cols - 1) * sc.marker.square / 2, (rows - 1) * sc.marker.square / 2, 0.0])  # the board's
    if obj is not None:
        tris = transform_points(T_marker_obj, obj.mesh.vertices)[obj.mesh.faces]
        sc._obj_tris = tris
        n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        sc._obj_normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)
        sc._obj_caster = RayCaster([tris])
        lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
        keep_out.append((lo[0] - 0.05, hi[0] + 0.05, lo[1] - 0.05, hi[1] + 0.05))
        # orbit a point between the board and the object, lifted towards a tall object's middle
        centre = 0.5 * (centre + np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0]))
        centre[2] = 0.5 * lo[2]
    sc.target = centre
    sc.strays = _make_strays(rng, setting.n_strays, keep_out, centre)
    if setting.distractors:  # their own random stream: a scene without them is the same as before they existed
        from .clutter import place_distractors

        # clutter may stand right beside the object (a 5 mm gap), never on the board or on a stray
        reach = [(s.centre, float(np.abs(s.tris[..., :2]).max() + np.linalg.norm(s.amplitude))) for s in sc.strays]
        keep_out = keep_out[:1] + [(c[0] - r, c[0] + r, c[1] - r, c[1] + r) for c, r in reach]
        obj_rect = None if obj is None else (lo[0], hi[0], lo[1], hi[1])
        sc.strays += place_distractors(np.random.default_rng([int(seed), 0xC1077]), setting.distractors,
                                       setting.recolour, keep_out, centre, obj_rect)
    return sc


def scene_texture(name: str, obj: TwinObject | None) -> np.ndarray:
    """A setting's texture: a look-alike one (:data:`.objects.LOOKALIKE_TEXTURES`, or a training one) in the palette
    of ``obj`` (the committed tool when None), else :func:`.objects.load_texture`'s."""
    if name in LOOKALIKE_TEXTURES + TRAINING_LOOKALIKE_TEXTURES:
        return lookalike_texture(name, object_palette(obj or committed_object()))
    return load_texture(name)


@lru_cache(maxsize=1)
def committed_object() -> TwinObject:
    """The tool with the committed keypoints of data_samples/models, or computed ones when absent (cached)."""
    models = config.DATA_SAMPLES / "models"
    ply, kp = models / "obj_000001.ply", models / "obj_000001_keypoints.json"
    return load_object(ply, kp, obj_id=1) if ply.is_file() and kp.is_file() else default_object()


def load_twin_scene(scene_dir) -> TwinScene:
    """Rebuild the TwinScene of a rendered scene folder from its twin_gt.json (setting, seed, n_frames), e.g.
    to draw its camera trajectory (:func:`camera_trajectory`) or its 3D layout (:func:`scene_geometry`).

    Only scenes of the built-in settings and object can be rebuilt (those of ``make samples``)."""
    scene_dir = Path(scene_dir)
    tg = io.read_json(scene_dir / "twin_gt.json")
    for key in ("setting", "seed", "n_frames"):
        if key not in tg:
            raise ValueError(f"{scene_dir / 'twin_gt.json'} is missing the key '{key}'")
    sc = make_scene(tg["setting"], int(tg["seed"]), int(tg["n_frames"]))
    if "T_marker_obj" in tg and not np.allclose(np.asarray(tg["T_marker_obj"]), sc.T_marker_obj, atol=1e-9):
        raise ValueError(f"{scene_dir} was rendered with another object or pose than the built-in one")
    return sc


def scene_geometry(sc: TwinScene) -> dict:
    """What a 3D view of the scene needs, marker frame, metres: the board's inner corners ``corners`` (N, 3), the
    sheet's outline ``paper`` (4, 3), ``T_marker_obj`` and the object mesh placed (``object_vertices`` (V, 3),
    ``object_faces`` (F, 3), ``object_colors`` (F, 3) sRGB in [0, 1]); the camera is ``sc.camera``."""
    x0, x1, y0, y1 = sc.paper_rect()
    out = {"corners": sc.marker.object_points(),
           "paper": np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float),
           "T_marker_obj": None if sc.T_marker_obj is None else sc.T_marker_obj.copy()}
    if sc.obj is not None:
        out["object_vertices"] = transform_points(sc.T_marker_obj, sc.obj.mesh.vertices)
        out["object_faces"] = np.asarray(sc.obj.mesh.faces)
        out["object_colors"] = np.clip(sc.obj.albedo, 0, 1) ** (1 / 2.2)
    return out


def ensure_models() -> Path:
    """Write data_samples/models (the procedural tool, models_info.json, keypoints JSON and .pp) if absent."""
    folder = config.DATA_SAMPLES / "models"
    if not (folder / "obj_000001.ply").is_file():
        write_model_files(folder, default_object(), overwrite=True)
        committed_object.cache_clear()
    return folder

