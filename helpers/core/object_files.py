"""The object's files (GUIDE section 3): keypoints (JSON or MeshLab .pp), click annotations, BOP models_info
and meshes. Millimetres on disk, metres in memory."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .files import MM_PER_M, atomic_write_text, int_id, numbers, read_json, require, write_json
from .geometry import as_pixels, as_points

__all__ = ["Keypoints", "Clicks", "read_keypoints", "write_keypoints", "read_pp", "write_pp", "read_clicks",
           "write_clicks", "read_models_info", "read_mesh"]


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
        row = {}
        for kk, uv in kps.items():
            row[int_id(kk, path, f"frame {fk} keypoint index")] = numbers(uv, 2, path, f"frame {fk} keypoint {kk}")
        frames[fid] = dict(sorted(row.items()))
    return Clicks(obj_id=int(data.get("obj_id", 1)), frames=dict(sorted(frames.items())))


def write_clicks(path, clicks: Clicks, overwrite: bool = False) -> Path:
    """Write a click file."""
    frames = {}
    for fid, kps in sorted(clicks.frames.items()):
        frames[str(int(fid))] = {
            str(int(k)): as_pixels(uv, f"frame {fid} keypoint {k}")[0].tolist() for k, uv in sorted(kps.items())
        }
    return write_json(path, {"obj_id": int(clicks.obj_id), "frames": frames}, overwrite)


def read_models_info(path) -> dict[int, dict]:
    """Read BOP ``models_info.json``: obj id -> dict with lengths converted to metres (diameter, min_*, size_*)."""
    path = Path(path)
    data = read_json(path)
    out = {}
    for k, d in data.items():
        oid = int_id(k, path, "object id")
        require(d, "diameter", path, f"object {k}")
        row = dict(d)
        for key in ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z", "max_x", "max_y", "max_z"):
            if key in row:
                row[key] = float(row[key]) / MM_PER_M
        out[oid] = row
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
