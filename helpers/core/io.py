"""File formats of the workbook (GUIDE section 3): BOP scenes, the object's files (keypoints as JSON or MeshLab
.pp, clicks, models_info, meshes), marker.json, images and depth; the calibration YAML is re-exported from
:mod:`.camera`, so that every stage reads formats from this one module.

Millimetres on disk, metres in memory. Frame ids are kept as the files have them (ints, not assumed
contiguous). Writes are atomic and refuse to replace an existing file unless ``overwrite=True`` (:mod:`.files`).
"""

from __future__ import annotations

import os
import warnings
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .camera import Camera, read_intrinsics, write_intrinsics
from .files import MM_PER_M, atomic_write_bytes, atomic_write_text, int_id, numbers, read_json, require, write_json
from .geometry import ORTHONORMAL_TOL, as_camera_matrix, as_dist, as_pixels, as_points, as_transform, make_T

#: Largest max |R R^T - I| (dimensionless) of a rotation read from a BOP file that is accepted: it is replaced by
#: the nearest rotation (SVD) with a warning. Real ground truth reaches ~0.01 (LM-O's fitted poses); beyond
#: this tolerance the matrix is refused. Below ORTHONORMAL_TOL (rounding of the stored decimals) no warning.
ROTATION_TOL = 0.02

__all__ = ["Camera", "GTInstance", "Keypoints", "Clicks", "Marker", "BopScene", "atomic_write_bytes",
           "atomic_write_text", "read_json", "write_json", "read_scene_camera", "write_scene_camera", "read_scene_gt",
           "write_scene_gt", "read_scene_gt_info", "write_scene_gt_info", "read_scene_kpts", "write_scene_kpts",
           "read_keypoints", "write_keypoints", "read_pp", "write_pp", "read_clicks", "write_clicks", "read_intrinsics",
           "write_intrinsics", "read_marker", "write_marker", "read_models_info", "read_mesh", "read_image",
           "write_image", "read_depth", "write_depth", "link_scene_images",
           "atomic_text_stream"]


def _bop_pose(d: dict, r_key: str, t_key: str, path: Path, where: str, fixed: list) -> np.ndarray:
    """T (4, 4) m of a BOP rotation (row-major, 9) and translation (mm); a rotation off orthonormal by up to
    ROTATION_TOL is replaced by the nearest rotation and (size, where) appended to ``fixed``."""
    R = numbers(require(d, r_key, path, where), 9, path, f"{where}.{r_key}").reshape(3, 3)
    t = numbers(require(d, t_key, path, where), 3, path, f"{where}.{t_key}") / MM_PER_M
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if err > ROTATION_TOL or det < 0:
        raise ValueError(f"{path}: {where}.{r_key} is not a rotation matrix: max |R R^T - I| = {err:.3g} "
                         f"(ROTATION_TOL = {ROTATION_TOL:g}), det = {det:.4f}")
    u, _, vt = np.linalg.svd(R)
    if err > ORTHONORMAL_TOL:
        fixed.append((err, det, where))
    return make_T(u @ vt, t)


def _warn_fixed(path: Path, fixed: list) -> None:
    if fixed:
        err, det, where = max(fixed)
        warnings.warn(f"{path}: {len(fixed)} rotations off orthonormal re-orthonormalised (nearest rotation by SVD); "
                      f"the largest at {where}: max |R R^T - I| = {err:.2g}, det = {det:.4f} "
                      f"(accepted up to ROTATION_TOL = {ROTATION_TOL:g})", stacklevel=3)


def _pose_lists(T: np.ndarray) -> tuple[list, list]:
    T = as_transform(T)
    return T[:3, :3].reshape(-1).tolist(), (T[:3, 3] * MM_PER_M).tolist()


def read_scene_camera(path) -> dict[int, Camera]:
    """Read a BOP ``scene_camera.json``: frame id -> Camera (cam_R_w2c/cam_t_w2c become T_cam_marker)."""
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected an object of frame id -> camera")
    out, fixed = {}, []
    for k, d in data.items():
        fid = int_id(k, path)
        where = f"frame {k}"
        K = numbers(require(d, "cam_K", path, where), 9, path, f"{where}.cam_K")
        K = as_camera_matrix(K, f"{path} {where}.cam_K")
        scale = float(d.get("depth_scale", 1.0))
        if not scale > 0:
            raise ValueError(f"{path}: {where}.depth_scale must be > 0; got {scale}")
        has_pose = "cam_R_w2c" in d or "cam_t_w2c" in d
        T = _bop_pose(d, "cam_R_w2c", "cam_t_w2c", path, where, fixed) if has_pose else None
        dist = as_dist(d.get("cam_dist"), f"{path} {where}.cam_dist")
        known = ("cam_K", "depth_scale", "cam_R_w2c", "cam_t_w2c", "cam_dist")
        extra = {k2: v for k2, v in d.items() if k2 not in known}
        out[fid] = Camera(K=K, depth_scale=scale, T_cam_marker=T, dist=dist, extra=extra)
    _warn_fixed(path, fixed)
    return dict(sorted(out.items()))


def write_scene_camera(path, cameras: dict[int, Camera], overwrite: bool = False) -> Path:
    """Write ``scene_camera.json`` from frame id -> Camera (T_cam_marker in metres, stored in mm)."""
    data = {}
    for fid, cam in sorted(cameras.items()):
        d = {"cam_K": as_camera_matrix(cam.K).reshape(-1).tolist(), "depth_scale": float(cam.depth_scale)}
        if cam.T_cam_marker is not None:
            d["cam_R_w2c"], d["cam_t_w2c"] = _pose_lists(cam.T_cam_marker)
        dist = as_dist(cam.dist)
        if dist is not None:
            d["cam_dist"] = dist.tolist()
        d.update(cam.extra)
        data[str(int(fid))] = d
    return write_json(path, data, overwrite)


@dataclass
class GTInstance:
    """One object instance in one frame: ``obj_id`` and ``T_cam_obj`` (4, 4), metres."""

    obj_id: int
    T_cam_obj: np.ndarray


def _read_frames(path: Path, row) -> dict[int, list]:
    """A BOP per-frame file: frame id -> [row(d, where) for each instance dict d], sorted by frame id."""
    out = {}
    for k, insts in read_json(path).items():
        fid = int_id(k, path)
        if not isinstance(insts, list):
            raise ValueError(f"{path}: frame {k} must hold a list of instances")
        out[fid] = [row(d, f"frame {k} instance {i}") for i, d in enumerate(insts)]
    return dict(sorted(out.items()))


def _write_frames(path, frames: dict, row, overwrite: bool) -> Path:
    """Write frame id -> [row(fid, i, instance) for each instance] as JSON, in frame order."""
    data = {str(int(fid)): [row(fid, i, d) for i, d in enumerate(rows)] for fid, rows in sorted(frames.items())}
    return write_json(path, data, overwrite)


def _lists(d: dict) -> dict:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def read_scene_gt(path) -> dict[int, list[GTInstance]]:
    """Read BOP ``scene_gt.json``: frame id -> list of GTInstance, in file order (the instance index)."""
    path, fixed = Path(path), []

    def row(d, where):
        obj_id = int(require(d, "obj_id", path, where))
        return GTInstance(obj_id, _bop_pose(d, "cam_R_m2c", "cam_t_m2c", path, f"{where} (obj_id {obj_id})", fixed))

    out = _read_frames(path, row)
    _warn_fixed(path, fixed)
    return out


def write_scene_gt(path, gt: dict[int, list[GTInstance]], overwrite: bool = False) -> Path:
    """Write BOP ``scene_gt.json`` (translations in mm)."""

    def row(fid, i, inst):
        R, t = _pose_lists(inst.T_cam_obj)
        return {"cam_R_m2c": R, "cam_t_m2c": t, "obj_id": int(inst.obj_id)}

    return _write_frames(path, gt, row, overwrite)


def read_scene_gt_info(path) -> dict[int, list[dict]]:
    """Read BOP ``scene_gt_info.json``: frame id -> list of dicts (bbox_obj, bbox_visib as x, y, w, h px; ...)."""
    path = Path(path)

    def row(d, where):
        for key in ("bbox_obj", "bbox_visib"):
            numbers(require(d, key, path, where), 4, path, f"{where}.{key}")
        return dict(d)

    return _read_frames(path, row)


def write_scene_gt_info(path, info: dict[int, list[dict]], overwrite: bool = False) -> Path:
    """Write BOP ``scene_gt_info.json``; each dict needs bbox_obj and bbox_visib (x, y, w, h)."""

    def row(fid, i, d):
        for key in ("bbox_obj", "bbox_visib"):
            if key not in d:
                raise ValueError(f"scene_gt_info frame {fid} instance {i} is missing '{key}'")
        return _lists(d)

    return _write_frames(path, info, row, overwrite)


def read_scene_kpts(path) -> dict[int, list[dict]]:
    """Read ``scene_kpts.json``: frame id -> list of {"obj_id": int, "keypoints": (K, 3) array of u, v, visible}."""
    path = Path(path)

    def row(d, where):
        kp = np.asarray(require(d, "keypoints", path, where), dtype=np.float64)
        if kp.ndim != 2 or kp.shape[1] != 3:
            raise ValueError(f"{path}: {where}.keypoints must be a list of [u, v, visible]; got shape {kp.shape}")
        return {**d, "obj_id": int(require(d, "obj_id", path, where)), "keypoints": kp}

    return _read_frames(path, row)


def write_scene_kpts(path, kpts: dict[int, list[dict]], overwrite: bool = False) -> Path:
    """Write ``scene_kpts.json``; keypoints rows are (u, v, visible) with visible in {0, 1}."""

    def row(fid, i, d):
        kp = np.asarray(d["keypoints"], dtype=np.float64)
        if kp.ndim != 2 or kp.shape[1] != 3:
            raise ValueError(f"frame {fid}: keypoints must have shape (K, 3); got {kp.shape}")
        out = _lists({k: v for k, v in d.items() if k != "keypoints"})
        return {**out, "obj_id": int(d["obj_id"]), "keypoints": [[float(u), float(v), int(vis)] for u, v, vis in kp]}

    return _write_frames(path, kpts, row, overwrite)


@dataclass
class Keypoints:
    """3D keypoints of one object: ``points`` (N, 3) metres in the model frame, ``names`` (N,), ``obj_id``."""

    points: np.ndarray
    names: list[str]
    obj_id: int = 1


def read_keypoints(path, obj_id: int | None = None) -> Keypoints:
    """Read a keypoints file (JSON, mm) or a MeshLab ``.pp`` file (mm).

    Two JSON layouts are read: the workbook's ``{"units": "mm", "obj_id": 1, "keypoints": [[x, y, z], ...],
    "names": [...]}`` and a per-object map ``{"keypoints": {"1": [[x, y, z], ...], ...}}`` (then ``obj_id``
    picks the object).
    """
    path = Path(path)
    if path.suffix.lower() == ".pp":
        return read_pp(path, obj_id if obj_id is not None else 1)
    data = read_json(path)
    units = data.get("units", "mm")
    if units not in ("mm", "m"):
        raise ValueError(f"{path}: units must be 'mm' or 'm'; got {units!r}")
    scale = MM_PER_M if units == "mm" else 1.0
    kps = require(data, "keypoints", path, "the file")
    names = data.get("names")
    if isinstance(kps, dict):
        if obj_id is None:
            if len(kps) != 1:
                raise ValueError(f"{path} holds keypoints of objects {sorted(kps)}; pass obj_id to choose one")
            obj_id = int(next(iter(kps)))
        if str(obj_id) not in kps:
            raise ValueError(f"{path} has no keypoints for obj_id {obj_id}; it has {sorted(kps, key=int)}")
        kps = kps[str(obj_id)]
        if isinstance(names, dict):
            names = names.get(str(obj_id))
    else:
        file_obj = int(data.get("obj_id", obj_id if obj_id is not None else 1))
        if obj_id is not None and file_obj != obj_id:
            raise ValueError(f"{path} holds keypoints of obj_id {file_obj}, not {obj_id}")
        obj_id = file_obj
    pts = np.asarray(kps, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        raise ValueError(f"{path}: keypoints must be a non-empty list of [x, y, z]; got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{path}: keypoints contain NaN or inf")
    if names is None:
        names = [f"kp{i:02d}" for i in range(len(pts))]
    if len(names) != len(pts):
        raise ValueError(f"{path}: {len(names)} names for {len(pts)} keypoints")
    return Keypoints(points=pts / scale, names=[str(n) for n in names], obj_id=int(obj_id))


def write_keypoints(path, kp: Keypoints, overwrite: bool = False) -> Path:
    """Write a keypoints file in mm; a ``.pp`` suffix writes MeshLab's picked-points format instead."""
    path = Path(path)
    if path.suffix.lower() == ".pp":
        return write_pp(path, kp, overwrite)
    pts = as_points(kp.points, "kp.points")
    if len(kp.names) != len(pts):
        raise ValueError(f"kp.names has {len(kp.names)} entries for {len(pts)} points")
    data = {"units": "mm", "obj_id": int(kp.obj_id), "keypoints": (pts * MM_PER_M).tolist(), "names": list(kp.names)}
    return write_json(path, data, overwrite)


def read_pp(path, obj_id: int = 1) -> Keypoints:
    """Read a MeshLab picked-points ``.pp`` file (points in the mesh's units, taken as mm)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"{path} is not a valid MeshLab .pp (XML) file: {e}") from e
    pts, names = [], []
    for i, p in enumerate(root.iter("point")):
        try:
            xyz = [float(p.attrib[a]) for a in ("x", "y", "z")]
        except (KeyError, ValueError) as e:
            raise ValueError(f"{path}: point {i} lacks a numeric x, y or z attribute") from e
        if p.attrib.get("active", "1") == "0":
            continue
        pts.append(xyz)
        names.append(p.attrib.get("name", f"kp{i:02d}"))
    if not pts:
        raise ValueError(f"{path} holds no active <point> entries")
    a = np.asarray(pts)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{path}: points contain NaN or inf")
    return Keypoints(points=a / MM_PER_M, names=names, obj_id=obj_id)


def write_pp(path, kp: Keypoints, overwrite: bool = False, mesh_name: str = "") -> Path:
    """Write keypoints as a MeshLab picked-points ``.pp`` file, in mm."""
    pts = as_points(kp.points, "kp.points") * MM_PER_M
    points = [f' <point x="{x:.6f}" y="{y:.6f}" z="{z:.6f}" name="{name}" active="1"/>'
              for (x, y, z), name in zip(pts, kp.names)]
    lines = ["<!DOCTYPE PickedPoints>", "<PickedPoints>", " <DocumentData>", f'  <DataFileName name="{mesh_name}"/>',
             '  <templateName name=""/>', " </DocumentData>", *points, "</PickedPoints>"]
    return atomic_write_text(path, "\n".join(lines) + "\n", overwrite)


@dataclass
class Clicks:
    """Manual annotation: ``frames`` maps frame id -> keypoint index -> pixel (u, v) as a (2,) array."""

    obj_id: int
    frames: dict[int, dict[int, np.ndarray]]

    def n_clicks(self) -> int:
        return sum(len(f) for f in self.frames.values())


def read_clicks(path) -> Clicks:
    """Read a click file ``{"obj_id": 1, "frames": {"12": {"0": [u, v], ...}, ...}}``."""
    path = Path(path)
    data = read_json(path)
    frames_raw = require(data, "frames", path, "the click file")
    if not isinstance(frames_raw, dict):
        raise ValueError(f"{path}: 'frames' must map frame id -> {{keypoint index: [u, v]}}")
    frames = {}
    for fk, kps in frames_raw.items():
        fid = int_id(fk, path)
        if not isinstance(kps, dict):
            raise ValueError(f"{path}: frame {fk} must map keypoint index -> [u, v]")
        row = {int_id(kk, path, f"frame {fk} keypoint index"): numbers(uv, 2, path, f"frame {fk} keypoint {kk}")
               for kk, uv in kps.items()}
        frames[fid] = dict(sorted(row.items()))
    return Clicks(obj_id=int(data.get("obj_id", 1)), frames=dict(sorted(frames.items())))


def write_clicks(path, clicks: Clicks, overwrite: bool = False) -> Path:
    """Write a click file."""
    frames = {str(int(fid)): {str(int(k)): as_pixels(uv, f"frame {fid} keypoint {k}")[0].tolist()
                              for k, uv in sorted(kps.items())} for fid, kps in sorted(clicks.frames.items())}
    return write_json(path, {"obj_id": int(clicks.obj_id), "frames": frames}, overwrite)


def read_models_info(path) -> dict[int, dict]:
    """Read BOP ``models_info.json``: obj id -> dict with lengths converted to metres (diameter, min_*, size_*)."""
    path = Path(path)
    lengths = ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z", "max_x", "max_y", "max_z")
    out = {}
    for k, d in read_json(path).items():
        oid = int_id(k, path, "object id")
        require(d, "diameter", path, f"object {k}")
        out[oid] = {key: float(v) / MM_PER_M if key in lengths else v for key, v in d.items()}
    return out


def read_mesh(path, units: str = "mm"):
    """Load a mesh (PLY/OBJ/...) with trimesh and return it in metres (files are in mm by BOP convention)."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    if units not in ("mm", "m"):
        raise ValueError(f"units must be 'mm' or 'm'; got {units!r}")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as e:
        raise ValueError(f"{path} could not be loaded as a mesh: {e}") from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path} holds no triangles")
    if units == "mm":
        mesh.apply_scale(1.0 / MM_PER_M)
    return mesh


@dataclass
class Marker:
    """A checkerboard marker: ``inner_corners`` (cols, rows) and ``square`` side in metres."""

    inner_corners: tuple[int, int] = (9, 6)
    square: float = 0.025
    type: str = "checkerboard"
    extra: dict = field(default_factory=dict)

    def object_points(self) -> np.ndarray:
        """Inner corners in the marker frame (N, 3), metres, in OpenCV's detection order (row-major)."""
        cols, rows = self.inner_corners
        grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float64)
        return np.concatenate([grid * self.square, np.zeros((grid.shape[0], 1))], axis=1)


def read_marker(path) -> Marker:
    """Read ``marker.json`` ``{"type": "checkerboard", "inner_corners": [9, 6], "square_mm": 25.0}``."""
    path = Path(path)
    d = read_json(path)
    kind = d.get("type", "checkerboard")
    ic = require(d, "inner_corners", path, "marker.json")
    if len(ic) != 2 or min(int(x) for x in ic) < 2:
        raise ValueError(f"{path}: inner_corners must be two integers >= 2; got {ic}")
    sq = float(require(d, "square_mm", path, "marker.json"))
    if not sq > 0:
        raise ValueError(f"{path}: square_mm must be > 0; got {sq}")
    extra = {k: v for k, v in d.items() if k not in ("type", "inner_corners", "square_mm")}
    return Marker(inner_corners=(int(ic[0]), int(ic[1])), square=sq / MM_PER_M, type=kind, extra=extra)


def write_marker(path, marker: Marker, overwrite: bool = False) -> Path:
    """Write ``marker.json`` (square side in mm)."""
    d = {"type": marker.type, "inner_corners": list(marker.inner_corners), "square_mm": marker.square * MM_PER_M}
    d.update(marker.extra)
    return write_json(path, d, overwrite)


def _imread(path, flags: int, what: str) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    img = cv2.imread(str(path), flags)
    if img is None:
        raise ValueError(f"{path} could not be decoded as {what}")
    return img


def read_image(path, color: bool = True) -> np.ndarray:
    """Read an image as RGB uint8 (H, W, 3), or grayscale (H, W) with ``color=False``."""
    if color:
        return cv2.cvtColor(_imread(path, cv2.IMREAD_COLOR, "an image"), cv2.COLOR_BGR2RGB)
    return _imread(path, cv2.IMREAD_GRAYSCALE, "an image")


def write_image(path, img: np.ndarray, overwrite: bool = False) -> Path:
    """Write an RGB (H, W, 3) or single-channel image (uint8 or uint16) atomically; format from the suffix."""
    path = Path(path)
    img = np.asarray(img)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    elif img.ndim != 2:
        raise ValueError(f"img must be (H, W) or (H, W, 3); got {img.shape}")
    ok, buf = cv2.imencode(path.suffix or ".png", img)
    if not ok:
        raise ValueError(f"could not encode an image for {path}")
    return atomic_write_bytes(path, buf.tobytes(), overwrite)


def read_depth(path, depth_scale: float = 1.0) -> np.ndarray:
    """Read a BOP depth PNG (uint16, ``depth_scale`` mm per unit) as float32 metres (H, W); 0 means no depth."""
    d = _imread(path, cv2.IMREAD_ANYDEPTH, "a depth image")
    if d.dtype != np.uint16:
        raise ValueError(f"{path} must be a 16-bit depth image; got {d.dtype}")
    return d.astype(np.float32) * np.float32(depth_scale / MM_PER_M)


def write_depth(path, depth_m: np.ndarray, depth_scale: float = 1.0, overwrite: bool = False) -> Path:
    """Write float depth in metres (H, W; 0 or NaN = none) as a BOP uint16 PNG with ``depth_scale`` mm per unit."""
    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth_m must be (H, W); got {d.shape}")
    units = np.where(np.isfinite(d) & (d > 0), np.round(d * MM_PER_M / depth_scale), 0)
    if units.max(initial=0) > 65535:
        raise ValueError(f"depth up to {d[np.isfinite(d)].max():.2f} m overflows uint16 at depth_scale {depth_scale}")
    return write_image(path, units.astype(np.uint16), overwrite)


class BopScene:
    """A BOP scene folder: cameras, optional ground truth and labels, and image paths by frame id.

    ``scene.frame_ids`` lists the frames of scene_camera.json in order; ``scene.cameras[fid]`` is a
    Camera; ``scene.gt`` / ``scene.gt_info`` / ``scene.kpts`` are None where the file is absent.
    """

    def __init__(self, root):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"scene folder {self.root} does not exist")
        cam_path = self.root / "scene_camera.json"
        if not cam_path.is_file():
            raise FileNotFoundError(f"{cam_path} does not exist: not a BOP scene folder")
        self.cameras = read_scene_camera(cam_path)
        self.frame_ids = list(self.cameras)

        def optional(name, read):
            return read(self.root / name) if (self.root / name).is_file() else None

        self.gt = optional("scene_gt.json", read_scene_gt)
        self.gt_info = optional("scene_gt_info.json", read_scene_gt_info)
        self.kpts = optional("scene_kpts.json", read_scene_kpts)
        self.marker = optional("marker.json", read_marker)

    def __repr__(self) -> str:
        return f"BopScene({str(self.root)!r}, {len(self.frame_ids)} frames)"

    def _image_path(self, sub: str, fid: int) -> Path:
        for ext in (".png", ".jpg", ".jpeg", ".tif"):
            p = self.root / sub / f"{int(fid):06d}{ext}"
            if p.is_file():
                return p
        return self.root / sub / f"{int(fid):06d}.png"

    def rgb_path(self, fid: int) -> Path:
        return self._image_path("rgb", fid)

    def depth_path(self, fid: int) -> Path:
        return self._image_path("depth", fid)

    def rgb(self, fid: int) -> np.ndarray:
        """RGB uint8 (H, W, 3) of frame ``fid``."""
        return read_image(self.rgb_path(fid))

    def depth(self, fid: int) -> np.ndarray:
        """Depth in metres (H, W), 0 = none, of frame ``fid``."""
        return read_depth(self.depth_path(fid), self.cameras[fid].depth_scale)

    def has_depth(self, fid: int) -> bool:
        return self.depth_path(fid).is_file()

    def mask(self, fid: int, inst: int = 0, visible: bool = False) -> np.ndarray:
        """Boolean mask (H, W) of instance ``inst`` in frame ``fid`` (``visible``: BOP's mask_visib)."""
        path = self.root / ("mask_visib" if visible else "mask") / f"{int(fid):06d}_{int(inst):06d}.png"
        return read_image(path, color=False) > 127


def link_scene_images(src, dst) -> list[Path]:
    """Make ``dst`` a scene that shares ``src``'s images: symlink its ``rgb`` and ``depth`` folders, where it has them.

    Used when a stage writes new labels or camera poses for existing frames, so images are never copied or
    overwritten. An existing ``dst/<sub>`` is left as it is. Returns the links made.
    """
    src, dst = Path(src).resolve(), Path(dst)
    if not src.is_dir():
        raise FileNotFoundError(f"scene folder {src} does not exist")
    dst.mkdir(parents=True, exist_ok=True)
    made = []
    for sub in ("rgb", "depth"):
        target, link = src / sub, dst / sub
        if target.is_dir() and not link.exists() and not link.is_symlink():
            link.symlink_to(target.resolve(), target_is_directory=True)
            made.append(link)
    return made


@contextmanager
def atomic_text_stream(path, overwrite: bool = False):
    """``with atomic_text_stream(path) as f:`` a text file written piece by piece (memory flat in its size) to a hidden
    temporary file beside ``path``, renamed onto ``path`` when the block ends; an error deletes it instead, leaving
    ``path`` as it was. Refuses an existing ``path`` unless ``overwrite``."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            yield f
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
