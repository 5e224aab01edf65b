"""Renders that transfer, beyond the paper: other scanned meshes as clutter around the object, and a camera whose
white balance and exposure drift like a consumer RGB-D sensor's.

The twin's strays are coloured boxes, cylinders, spheres and cones; a real table holds other objects (LM-O's
models: a cat, a can, a duck, a glue bottle ...). Here those meshes (mm on disk, vertex colours) stand on the table
around the object, close enough to hide part of it from some views. Each keeps its own colours or, with a
setting's ``recolour`` probability, gets new ones: its hue turned, or a built-in texture laid over it from
above, so that the networks cannot learn "anything in these colours is clutter". The meshes are named in the
:class:`~.scene.Setting` (``distractors``), so a scene rebuilt from its setting and seed has the same clutter.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from ..core import io
from ..core.geometry import R_x, R_y, R_z
from ..core.raycast import RayCaster
from .objects import HELD_OUT_TEXTURES, face_albedo, load_texture, mesh_has_colors, obj_id_from_name, texture_names

__all__ = ["distractor_files", "load_distractor", "recoloured_albedo", "place_distractors", "MESH_SUFFIXES"]

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb")
#: the share of distractors that stand right beside the object, this far from its rectangle (m)
P_BESIDE = 0.6
GAP_M = (0.0, 0.04)
#: the others stand on a ring around the orbit's centre, this far from it (m)
RING_M = (0.12, 0.34)


def distractor_files(sources, exclude=None) -> list[Path]:
    """The mesh files named by ``sources``: files, or folders whose meshes (:data:`MESH_SUFFIXES`) are all taken.

    ``exclude``: the object's own mesh file, or its BOP obj_id (``obj_000008.ply`` is then left out), so that
    the object never stands beside a copy of itself. Raises FileNotFoundError for a path that does not exist
    and ValueError when no mesh is left, naming the sources.
    """
    sources = [sources] if isinstance(sources, (str, Path)) else list(sources)
    files = []
    for s in map(Path, sources):
        if s.is_dir():
            files += sorted(f for f in s.iterdir() if f.suffix.lower() in MESH_SUFFIXES)
        elif s.is_file():
            files.append(s)
        else:
            raise FileNotFoundError(f"distractor mesh source {s} does not exist")
    if isinstance(exclude, (str, Path)):
        files = [f for f in files if f.resolve() != Path(exclude).resolve()]
    elif exclude is not None:
        files = [f for f in files if obj_id_from_name(f) != int(exclude)]
    if not files:
        raise ValueError(f"no distractor mesh ({', '.join(MESH_SUFFIXES)}) in {[str(s) for s in sources]}"
                         + (f" once the object's own ({exclude}) is left out" if exclude is not None else ""))
    return files


@lru_cache(maxsize=32)
def load_distractor(path: str) -> tuple[np.ndarray, np.ndarray, bool]:
    """A distractor mesh (mm on disk): its triangles (F, 3, 3) in metres about its centre, their linear albedo
    (F, 3) float32 and whether the file has colours (grey otherwise). Cached: a video loads each file once."""
    mesh = io.read_mesh(path)
    tris = np.asarray(mesh.triangles, dtype=np.float64) - mesh.bounds.mean(axis=0)
    return tris, face_albedo(mesh), mesh_has_colors(mesh)


def recoloured_albedo(albedo: np.ndarray, tris: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """New colours for a distractor: half the time its albedo (F, 3) with the hue turned by a random angle (its
    shading pattern kept), else a random built-in texture (never a held-out test texture) laid over it from
    above at the face centroids of ``tris`` (F, 3, 3) m. Returns (F, 3) float32 linear albedo in [0, 1]."""
    if rng.random() < 0.5:
        angle = rng.uniform(0.15, 0.85) * 2 * np.pi
        axis = np.ones(3) / np.sqrt(3)  # the grey axis: a rotation about it turns hue, keeps brightness
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        return np.clip(albedo @ R.T.astype(np.float32), 0, 1).astype(np.float32)
    names = [t for t in texture_names() if t not in HELD_OUT_TEXTURES]
    tex = load_texture(str(rng.choice(names)))
    h, w = tex.shape[:2]
    c = tris.mean(axis=1)
    span = max(float(np.ptp(c[:, 0])), float(np.ptp(c[:, 1])), 1e-6)
    scale = rng.uniform(0.5, 2.0) * min(h, w) / span  # texture pixels per metre: a tile or a part of one
    u = ((c[:, 0] - c[:, 0].min()) * scale + rng.uniform(0, w)) % w
    v = ((c[:, 1] - c[:, 1].min()) * scale + rng.uniform(0, h)) % h
    return np.clip(tex[v.astype(int), u.astype(int)], 0, 1).astype(np.float32)


def _rest_rotation(rng: np.random.Generator) -> np.ndarray:
    """How a distractor lies, as R (3, 3) from its model frame to the marker frame (z down into the table):
    mostly upright as BOP models are scanned (model z up), else on one of its four sides; any turn about up."""
    upright = R_x(np.pi)  # model +z -> marker -z (up)
    if rng.random() < 0.7:
        R = upright
    else:
        R = upright @ (R_x(np.pi / 2) if rng.random() < 0.5 else R_y(np.pi / 2)) @ R_z(rng.integers(4) * np.pi / 2)
    return R_z(rng.uniform(0, 2 * np.pi)) @ R


def place_distractors(rng: np.random.Generator, files, recolour: float, keep_out: list, target: np.ndarray,
                      object_rect=None) -> list:
    """One :class:`~.scene.Stray` per mesh file of ``files``, standing on the table (z = 0), each recoloured with
    probability ``recolour`` (:func:`recoloured_albedo`). A mesh without colours is grey, and said.

    As on a cluttered table, :data:`P_BESIDE` of them stand right beside the object, ``object_rect`` (x0, x1, y0,
    y1) m, with a gap of :data:`GAP_M` (so they hide part of it from some views); the others on a ring of
    :data:`RING_M` around ``target`` (3,) m. None enters a ``keep_out`` rectangle (x0, x1, y0, y1) m, the object's
    rectangle grown by 5 mm, or another distractor's place. A mesh that finds no free place in 200 tries is left
    out."""
    from .scene import Stray

    out, taken = [], []
    rects = list(keep_out)
    if object_rect is not None:
        ox0, ox1, oy0, oy1 = object_rect
        rects.append((ox0 - 0.005, ox1 + 0.005, oy0 - 0.005, oy1 + 0.005))
    for f in files:
        tris, albedo, has_colors = load_distractor(str(f))
        if not has_colors:
            print(f"renders: the distractor {f} has no colors; it is rendered in flat grey")
        R = _rest_rotation(rng)
        t = (tris.reshape(-1, 3) @ R.T).reshape(tris.shape)
        t[..., 2] -= t[..., 2].max()  # the lowest point (largest z, z is down) on the table
        r = float(np.linalg.norm(t[..., :2].reshape(-1, 2), axis=1).max())  # its footprint's radius, any turn
        colours = recoloured_albedo(albedo, t, rng) if rng.random() < recolour else albedo
        amp = rng.uniform(0.0, 0.005, 2)  # clutter barely moves: a nudge between frames at most
        rr = r + float(np.linalg.norm(amp))
        beside = object_rect is not None and rng.random() < P_BESIDE
        for _try in range(200):
            ang = rng.uniform(0, 2 * np.pi)
            if beside:  # a point just outside the object's rectangle, in a random direction from its middle
                oc = np.array([(ox0 + ox1) / 2, (oy0 + oy1) / 2])
                half = np.array([(ox1 - ox0) / 2, (oy1 - oy0) / 2]) + 0.005 + rr + rng.uniform(*GAP_M)
                u = np.array([np.cos(ang), np.sin(ang)])
                c = oc + u * float(np.min(half / np.maximum(np.abs(u), 1e-9)))
            else:
                c = target[:2] + rng.uniform(*RING_M) * np.array([np.cos(ang), np.sin(ang)])
            free = all(not (x0 - rr < c[0] < x1 + rr and y0 - rr < c[1] < y1 + rr) for x0, x1, y0, y1 in rects)
            if free and all(np.linalg.norm(c - c2) > rr + r2 for c2, r2 in taken):
                break
        else:
            continue
        taken.append((c, rr))
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)
        out.append(Stray(tris=t, normals=n, albedo=colours, centre=c, amplitude=amp,
                         phase=rng.uniform(0, 2 * np.pi, 2), yaw0=0.0, spin=rng.uniform(-0.1, 0.1),
                         caster=RayCaster([t])))
    return out
