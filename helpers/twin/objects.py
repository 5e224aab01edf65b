"""The synthetic twin's assets: a procedural hand tool, its 20 surface keypoints, the model files and the
textures of tables and surroundings, the test videos' held-out ones included.

The default object is a hand tool in the spirit of the paper's drywall cutout tool (Section IV): a lathe-turned
motor body with a bit, collet and rear cap, plus a switch block, a depth-guide plate and a cord that break its
rotational symmetry. Any PLY/OBJ mesh can replace it (:func:`load_object`).

Keypoints are farthest-point samples of the visible, locally flat surface ("evenly distributed on all faces",
Section III-A; :func:`surface_keypoints`).

Units: metres in memory; the files written by :func:`write_model_files` are in millimetres (BOP).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import trimesh

from ..core import io
from ..core.raycast import RayCaster

__all__ = ["TwinObject", "make_tool_mesh", "mesh_has_colors", "face_albedo", "surface_keypoints", "models_info_entry",
           "load_object", "default_object", "write_model_files", "N_KEYPOINTS", "obj_id_from_name", "load_texture",
           "texture_names", "background_files", "sample_texture", "HELD_OUT_TEXTURES", "held_out_texture",
           "LOOKALIKE_TEXTURES", "TRAINING_LOOKALIKE_TEXTURES", "object_palette", "lookalike_texture"]

N_KEYPOINTS = 20


@dataclass
class TwinObject:
    """An object the twin can render: ``mesh`` (object frame, metres), ``albedo`` (F, 3) float32 (linear
    reflectance of each face in [0, 1]), ``keypoints`` (K, 3) (object frame, metres), ``keypoint_normals`` (K, 3)
    (outward unit surface normals), keypoint ``names`` (kp00, kp01, ...) and the BOP ``obj_id``."""

    mesh: trimesh.Trimesh
    albedo: np.ndarray
    keypoints: np.ndarray
    keypoint_normals: np.ndarray
    names: list
    obj_id: int = 1


# --------------------------------------------------------------------------- the procedural tool

_YELLOW = (0.92, 0.62, 0.03)
_BLACK = (0.035, 0.035, 0.04)
_DARK = (0.10, 0.10, 0.11)
_STEEL = (0.62, 0.63, 0.66)
_GREY = (0.30, 0.30, 0.32)


def _srgb8(rgb) -> np.ndarray:
    """Linear reflectance (3,) -> sRGB uint8 (4,) RGBA, for the PLY's vertex colors."""
    c = np.clip(np.asarray(rgb, dtype=np.float64), 0, 1) ** (1 / 2.2)
    return np.append(np.round(c * 255), 255).astype(np.uint8)


def _colored(mesh: trimesh.Trimesh, face_rgb: np.ndarray) -> trimesh.Trimesh:
    """Unmerge vertices so each face carries its own color exactly (BOP PLYs store vertex colors)."""
    v = mesh.vertices[mesh.faces].reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    cols = np.repeat(np.asarray(face_rgb, dtype=np.uint8), 3, axis=0)
    return trimesh.Trimesh(v, f, vertex_colors=cols, process=False)


def make_tool_mesh() -> trimesh.Trimesh:
    """The default object: a procedural drywall-cutout-style hand tool, about 27 cm long, metres.

    The body axis is the object's z axis (bit towards -z), the switch block sits on +x, the depth-guide plate on
    -x; the origin is the centre of the bounding box. About 3000 faces, 96 facets around the axis; colors are
    vertex colors (sRGB) on unmerged vertices, so that they change sharply between parts.
    """
    # (radius, z) profile from the bit tip to the rear cap, metres.
    profile = np.array([
        [0.0, -0.136], [0.0016, -0.136], [0.0016, -0.112],  # bit
        [0.0070, -0.112], [0.0070, -0.098],  # collet nut
        [0.0120, -0.097], [0.0230, -0.084],  # nose taper
        [0.0300, -0.082], [0.0300, -0.064],  # collar
        [0.0360, -0.062], [0.0360, -0.035], [0.0360, 0.030],  # motor body, front half (the label, -35 to +30 mm)
        [0.0360, 0.040], [0.0355, 0.046],  # a groove between the two shells
        [0.0360, 0.052], [0.0360, 0.062], [0.0360, 0.080],  # motor body, rear half (the grip band, 62 to 80 mm)
        [0.0360, 0.094], [0.0330, 0.098], [0.0330, 0.118],  # rear cap
        [0.0200, 0.124], [0.0, 0.125],
    ])
    lathe = trimesh.creation.revolve(profile, sections=96)
    c = lathe.triangles_center
    z, ang = c[:, 2], np.arctan2(c[:, 1], c[:, 0])
    rgb = np.tile(_YELLOW, (len(c), 1))
    rgb[z < -0.097] = _STEEL
    rgb[(z >= -0.097) & (z < -0.062)] = _BLACK
    rgb[z > 0.096] = _BLACK
    # a dark label on the body's -y side and a dark grip band: texture that breaks the symmetry of the shading
    rgb[(np.abs(ang + np.pi / 2) < 0.45) & (z > -0.035) & (z < 0.030)] = _DARK
    rgb[(z > 0.062) & (z < 0.080)] = _DARK
    parts = [_colored(lathe, np.array([_srgb8(x) for x in rgb]))]

    def box(extents, centre, color):
        b = trimesh.creation.box(extents=extents)
        b.apply_translation(centre)
        return _colored(b, np.tile(_srgb8(color), (len(b.faces), 1)))

    # switch block on +x, embedded 4 mm into the body
    parts.append(box((0.024, 0.022, 0.072), (0.036 + 0.012 - 0.004, 0.0, 0.010), _DARK))
    # the switch slider on top of the block
    parts.append(box((0.006, 0.012, 0.020), (0.036 + 0.024 - 0.004 + 0.0025, 0.0, 0.022), _YELLOW))
    # depth-guide plate on -x, through the collar
    parts.append(box((0.060, 0.016, 0.005), (-0.022, 0.0, -0.072), _STEEL))
    # cord leaving the rear cap at an angle towards -x
    cord = trimesh.creation.cylinder(radius=0.0065, height=0.036, sections=24)
    cord.apply_transform(trimesh.transformations.rotation_matrix(-0.5, [0, 1, 0]))
    cord.apply_translation((-0.008, 0.0, 0.133))
    parts.append(_colored(cord, np.tile(_srgb8(_GREY), (len(cord.faces), 1))))
    mesh = trimesh.util.concatenate(parts)
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh


def mesh_has_colors(mesh: trimesh.Trimesh) -> bool:
    """Whether a mesh carries vertex, face or texture colors (else the twin renders it grey)."""
    return getattr(mesh.visual, "kind", None) in ("vertex", "face", "texture")


def face_albedo(mesh: trimesh.Trimesh) -> np.ndarray:
    """Linear reflectance (F, 3) of each face from the mesh's colors; grey where it has none."""
    kind = getattr(mesh.visual, "kind", None)
    if kind in ("vertex", "face"):
        fc = np.asarray(mesh.visual.face_colors, dtype=np.float64)[:, :3] / 255.0
        return (fc**2.2).astype(np.float32)
    if kind == "texture":
        try:
            vc = mesh.visual.to_color().vertex_colors
            fc = np.asarray(vc, dtype=np.float64)[mesh.faces, :3].mean(axis=1) / 255.0
            return (fc**2.2).astype(np.float32)
        except Exception:  # a texture trimesh cannot bake: fall back to grey
            pass
    return np.full((len(mesh.faces), 3), 0.45, dtype=np.float32)


# --------------------------------------------------------------------------- keypoints


def surface_keypoints(mesh: trimesh.Trimesh, n: int = N_KEYPOINTS, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` keypoints spread evenly over the visible surface of ``mesh`` (metres) by farthest-point sampling.

    Candidates are 12000 random surface points (seeded) that (a) can be seen from outside the object (a ray from
    the point escapes in some direction of its normal's hemisphere; points on faces buried inside another part do
    not) and (b) lie on a locally flat patch of radius 3 mm (no crease, edge or part junction within it), so that
    their depth and visibility are well defined in any image. The first keypoint is the candidate farthest from
    the centroid; each next one is the candidate farthest from those chosen.

    Returns points (n, 3) (object frame, metres) and their outward unit normals (n, 3).
    """
    if int(n) <= 0:
        raise ValueError(f"n (number of keypoints) must be positive; got {n}")
    n_candidates, flat_radius = 12000, 0.003
    rng = np.random.default_rng(seed)
    areas = mesh.area_faces
    if areas.sum() <= 0:
        raise ValueError("mesh has zero surface area")
    fid = rng.choice(len(areas), size=n_candidates, p=areas / areas.sum())
    r1, r2 = rng.random(n_candidates), rng.random(n_candidates)
    s = np.sqrt(r1)
    tri = mesh.triangles[fid]
    pts = tri[:, 0] * (1 - s)[:, None] + tri[:, 1] * (s * (1 - r2))[:, None] + tri[:, 2] * (s * r2)[:, None]
    nrm = mesh.face_normals[fid]
    eps = 1e-5 * max(float(mesh.scale), 1e-3)
    a = np.cross(nrm, np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]]))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(nrm, a)  # (a, b) span the tangent plane
    caster = RayCaster(mesh)
    escapes = ~np.isfinite(caster.first_hit(pts + eps * nrm, nrm))
    lift = 2.0 * flat_radius
    flat = np.ones(len(pts), dtype=bool)
    for th in 2 * np.pi * np.arange(8) / 8:
        tangent = np.cos(th) * a + np.sin(th) * b
        # (a) seen from outside: some ray within the normal's hemisphere escapes the mesh
        escapes |= ~np.isfinite(caster.first_hit(pts + eps * nrm, 0.6 * nrm + 0.8 * tangent))
        # (b) locally flat: rays cast back along -n from a ring around the point all hit its tangent plane
        flat &= np.abs(caster.first_hit(pts + flat_radius * tangent + lift * nrm, -nrm) - lift) < 0.1 * flat_radius
    ok = escapes & flat
    if ok.sum() < n:
        ok = escapes if escapes.sum() >= n else np.ones(len(pts), dtype=bool)
    pts, nrm = pts[ok], nrm[ok]
    chosen = [int(np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))]
    dmin = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(int(n) - 1):
        nxt = int(np.argmax(dmin))
        chosen.append(nxt)
        dmin = np.minimum(dmin, np.linalg.norm(pts - pts[nxt], axis=1))
    return pts[chosen].copy(), nrm[chosen].copy()


# --------------------------------------------------------------------------- model files


def models_info_entry(mesh: trimesh.Trimesh) -> dict:
    """BOP models_info.json entry of a mesh in metres, written in mm: diameter, min_*, size_*."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    try:
        hull = mesh.convex_hull.vertices
    except Exception:  # a degenerate mesh: fall back to all vertices
        hull = v
    if len(hull) > 4000:
        hull = hull[:: int(np.ceil(len(hull) / 4000))]
    d = np.sqrt(((hull[:, None, :] - hull[None, :, :]) ** 2).sum(-1)).max()
    lo, hi = v.min(axis=0), v.max(axis=0)
    mm = io.MM_PER_M
    return {"diameter": float(d * mm), **{f"min_{a}": float(lo[i] * mm) for i, a in enumerate("xyz")},
            **{f"size_{a}": float((hi - lo)[i] * mm) for i, a in enumerate("xyz")}}


def write_model_files(folder, obj: TwinObject, overwrite: bool = False) -> list[Path]:
    """Write a BOP models folder for ``obj``: PLY (mm, vertex colors), models_info.json, keypoints JSON, .pp;
    returns their paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    oid = int(obj.obj_id)
    ply, info = folder / f"obj_{oid:06d}.ply", folder / "models_info.json"
    kp_json, pp = folder / f"obj_{oid:06d}_keypoints.json", folder / f"obj_{oid:06d}.pp"
    mesh_mm = obj.mesh.copy()
    mesh_mm.apply_scale(io.MM_PER_M)
    io.atomic_write_bytes(ply, mesh_mm.export(file_type="ply", encoding="binary"), overwrite=overwrite)
    io.write_json(info, {str(oid): models_info_entry(obj.mesh)}, overwrite=overwrite)
    kp = io.Keypoints(points=obj.keypoints, names=list(obj.names), obj_id=oid)
    io.write_keypoints(kp_json, kp, overwrite=overwrite)
    io.write_pp(pp, kp, overwrite=overwrite, mesh_name=ply.name)
    return [ply, info, kp_json, pp]


def default_object() -> TwinObject:
    """The procedural tool (obj_id 1) with its 20 farthest-point keypoints, computed from scratch."""
    mesh = make_tool_mesh()
    pts, nrm = surface_keypoints(mesh)
    return TwinObject(mesh, face_albedo(mesh), pts, nrm, [f"kp{i:02d}" for i in range(len(pts))], obj_id=1)


def obj_id_from_name(path) -> int | None:
    """The BOP object id in a model file's name (``obj_000008.ply`` -> 8), or None for another name."""
    m = re.fullmatch(r"obj_(\d+)", Path(path).stem)
    return int(m.group(1)) if m else None


def load_object(mesh_path, keypoints_path=None, obj_id: int | None = None) -> TwinObject:
    """Load any PLY/OBJ mesh (mm on disk, as BOP's) as a twin object.

    ``obj_id`` defaults to the id in a BOP file name (``obj_000008.ply`` -> 8), else 1; an ``obj_id`` that
    contradicts the file name raises ValueError. Keypoints come from ``keypoints_path`` (a keypoints JSON or
    MeshLab .pp, mm) when given, else from :func:`surface_keypoints`. A file that fails to load raises
    ValueError naming it.
    """
    mesh_path = Path(mesh_path)
    named = obj_id_from_name(mesh_path)
    if obj_id is None:
        obj_id = 1 if named is None else named
    elif named is not None and int(obj_id) != named:
        raise ValueError(f"obj_id {obj_id} contradicts the model file name {mesh_path.name} (object {named})")
    mesh = io.read_mesh(mesh_path)
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{mesh_path} has non-finite vertices")
    if keypoints_path is not None:
        per_object = Path(keypoints_path).suffix.lower() == ".json" and isinstance(
            io.read_json(keypoints_path).get("keypoints"), dict)  # one file for many objects (LM-O's): pick ours
        kp = io.read_keypoints(keypoints_path, obj_id=int(obj_id) if per_object else None)
        pts, names, tri = kp.points, list(kp.names), mesh.triangles
        nrm = np.empty((len(pts), 3))
        for i, p in enumerate(pts):  # the normal of the nearest face, by brute force (no spatial index needed)
            q = trimesh.triangles.closest_point(tri, np.tile(p, (len(tri), 1)))
            nrm[i] = mesh.face_normals[int(np.argmin(((q - p) ** 2).sum(1)))]
    else:
        pts, nrm = surface_keypoints(mesh)
        names = [f"kp{i:02d}" for i in range(len(pts))]
    return TwinObject(mesh, face_albedo(mesh), pts, nrm, names, obj_id=int(obj_id))


# --------------------------------------------------------------------------- textures


_PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "brick", "grass", "gravel", "camera", "coins", "moon")
_PROCEDURAL = ("wood", "cloth", "felt", "marble")
# color tints for the grey photos (linear RGB)
_TINTS = {"brick": (0.85, 0.45, 0.32), "grass": (0.45, 0.75, 0.35), "gravel": (0.80, 0.74, 0.66)}


def texture_names() -> list[str]:
    """Names of the built-in textures: scikit-image's CC0 photos, procedural ones and the held-out ones."""
    return list(_PHOTOS + _PROCEDURAL) + list(HELD_OUT_TEXTURES)


def _noise(rng: np.random.Generator, size: int, sigma: float) -> np.ndarray:
    """Smooth unit-variance noise (size, size), Gaussian-blurred white noise of scale ``sigma`` px."""
    n = rng.standard_normal((size, size)).astype(np.float32)
    n = cv2.GaussianBlur(n, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    return (n - n.mean()) / (n.std() + 1e-9)


def _procedural(name: str, size: int = 512) -> np.ndarray:
    rng = np.random.default_rng(sum(map(ord, name)))
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if name == "wood":
        warp = _noise(rng, size, 24) * 0.05
        ring = np.sin(2 * np.pi * (x * 9 + warp * 6 + 0.3 * np.sin(2 * np.pi * y)))
        fine = _noise(rng, size, 1.5) * 0.04
        g = 0.5 + 0.18 * ring + fine
        rgb = np.stack([0.55 * g + 0.12, 0.33 * g + 0.06, 0.16 * g + 0.02], -1)
    elif name == "cloth":
        weave = 0.5 + 0.25 * np.sin(2 * np.pi * x * 160) * np.sin(2 * np.pi * y * 160)
        blot = _noise(rng, size, 30) * 0.06
        g = 0.35 + 0.12 * weave + blot
        rgb = np.stack([0.35 * g, 0.45 * g, 0.95 * g], -1)
    elif name == "felt":
        g = 0.32 + 0.03 * _noise(rng, size, 2) + 0.04 * _noise(rng, size, 40)
        rgb = np.stack([0.55 * g, 0.75 * g, 0.60 * g], -1)
    else:  # marble
        veins = np.abs(np.sin(2 * np.pi * (x * 3 + y * 2 + _noise(rng, size, 20) * 0.3)))
        g = 0.75 - 0.35 * veins**6 + 0.03 * _noise(rng, size, 3)
        rgb = np.stack([g, 0.97 * g, 0.94 * g], -1)
    return np.clip(rgb, 0, 1).astype(np.float32)


# Held-out textures for the test videos: procedural, seeded, and used by nothing else. The training and tuning
# videos dress the table and the surroundings in scikit-image's photos, the same photos the compositing stage pastes
# behind the cut-outs, so a figure measured on them says little about a scene the networks have never seen. The
# test videos (``test_*`` in :data:`.samples.SAMPLE_SCENES`) use these instead, drawn from their name's seed.

#: name -> (kind, linear RGB base color); every name starts with "heldout_", so a setting says what it uses.
HELD_OUT_TEXTURES = {
    "heldout_slate": ("noise", (0.16, 0.19, 0.24)),
    "heldout_terrazzo": ("speckle", (0.62, 0.58, 0.52)),
    "heldout_tiles": ("tiles", (0.55, 0.30, 0.22)),
    "heldout_plaid": ("plaid", (0.45, 0.08, 0.08)),
    "heldout_cork": ("speckle", (0.42, 0.26, 0.12)),
    "heldout_mosaic": ("cells", (0.30, 0.45, 0.55)),
    "heldout_concrete": ("noise", (0.40, 0.40, 0.38)),
    "heldout_burlap": ("weave", (0.50, 0.40, 0.22)),
    "heldout_linoleum": ("cells", (0.25, 0.42, 0.20)),
    "heldout_stripes": ("plaid", (0.15, 0.22, 0.45)),
}


def held_out_texture(name: str) -> np.ndarray:
    """The held-out texture ``name`` (a key of :data:`HELD_OUT_TEXTURES`): linear RGB float32 (512, 512, 3) in
    [0, 1], the same for a name on every run (seeded by the name)."""
    if name not in HELD_OUT_TEXTURES:
        raise ValueError(f"unknown held-out texture {name!r}; known: {sorted(HELD_OUT_TEXTURES)}")
    kind, base = HELD_OUT_TEXTURES[name]
    size = 512
    rng = np.random.default_rng([sum(map(ord, name)), 0x4E1D])
    base = np.asarray(base, np.float32)
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    hue = 0.5 + 0.5 * rng.random(3).astype(np.float32)  # a second color the pattern mixes in
    mix = np.zeros((size, size), np.float32)  # where it does
    if kind == "noise":  # mottled stone: two scales of noise
        g = 1 + 0.25 * _noise(rng, size, 30) + 0.10 * _noise(rng, size, 2)
    elif kind == "speckle":  # chips of another color in a fine-grained matrix
        g = 1 + 0.08 * _noise(rng, size, 1.5)
        mix = (_noise(rng, size, 3) > 1.3).astype(np.float32)
    elif kind == "tiles":  # square tiles of varying shade, light grout between them
        n = int(rng.integers(6, 10))
        shade = rng.uniform(0.75, 1.25, (n, n)).astype(np.float32)
        i, j = np.minimum((y * n).astype(int), n - 1), np.minimum((x * n).astype(int), n - 1)
        g = shade[i, j] * (1 + 0.05 * _noise(rng, size, 2))
        fy, fx = (y * n) % 1, (x * n) % 1
        mix = ((np.minimum(fy, 1 - fy) < 0.04) | (np.minimum(fx, 1 - fx) < 0.04)).astype(np.float32)
        hue = np.full(3, 0.8, np.float32)
    elif kind == "plaid":  # crossing bands of two periods
        p1, p2 = rng.integers(4, 9), rng.integers(12, 24)
        g = 1 + 0.2 * np.sin(2 * np.pi * p2 * x) * np.sin(2 * np.pi * p2 * y) + 0.04 * _noise(rng, size, 1)
        mix = 0.5 * ((np.sin(2 * np.pi * p1 * x) > 0.6).astype(np.float32) + (np.sin(2 * np.pi * p1 * y) > 0.6))
    elif kind == "cells":  # irregular patches, each its own shade (nearest of jittered seeds)
        n = int(rng.integers(5, 9))
        small = rng.uniform(0.7, 1.3, (n, n)).astype(np.float32)
        g = cv2.resize(small, (size, size), interpolation=cv2.INTER_NEAREST)
        warp = (6 * _noise(rng, size, 12)).astype(np.float32)
        gx, gy = np.meshgrid(np.arange(size, dtype=np.float32), np.arange(size, dtype=np.float32))
        g = cv2.remap(g, gx + warp, gy + warp.T, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REFLECT)
        mix = (g > 1.15).astype(np.float32)
    else:  # "weave": a coarse over-under thread pattern
        p = int(rng.integers(40, 70))
        g = 1 + 0.3 * np.sign(np.sin(2 * np.pi * p * x)) * np.sin(2 * np.pi * p * y) + 0.06 * _noise(rng, size, 1)
    rgb = g[..., None] * base * (1 - mix[..., None]) + mix[..., None] * hue * 0.7
    return np.ascontiguousarray(np.clip(rgb, 0, 1).astype(np.float32))


#: Look-alike textures: patterns in the object's own palette (:func:`object_palette`), for settings whose table and
#: surroundings share the object's colours, on which a detector that learnt colours fires. Never a training texture
#: (not in :func:`texture_names`); stripes and cells dress the test setting, checks and rings the tuning one.
LOOKALIKE_TEXTURES = ("lookalike_stripes", "lookalike_cells", "lookalike_checks", "lookalike_rings")
#: Look-alike textures for training renders only (``renders --lookalikes``): other patterns in the object's palette,
#: never a tuning or test texture, so the look-alike settings above stay unseen.
TRAINING_LOOKALIKE_TEXTURES = ("lookalike_blobs", "lookalike_dots", "lookalike_patches")


def object_palette(obj: TwinObject, n: int = 3) -> np.ndarray:
    """The object's ``n`` main colours (n, 3), linear RGB in [0, 1], the largest share of its surface first: k-means
    (scikit-learn) of the faces' albedo weighted by their areas."""
    from sklearn.cluster import KMeans

    area = np.asarray(obj.mesh.area_faces, dtype=np.float64)
    n = min(int(n), len(np.unique(obj.albedo, axis=0)))
    km = KMeans(n, n_init=4, random_state=0).fit(obj.albedo.astype(np.float64), sample_weight=area)
    share = np.bincount(km.labels_, weights=area, minlength=n)
    return np.clip(km.cluster_centers_[np.argsort(-share)], 0, 1).astype(np.float32)


def lookalike_texture(name: str, palette: np.ndarray, size: int = 512) -> np.ndarray:
    """A look-alike texture (:data:`LOOKALIKE_TEXTURES`) in ``palette`` (n, 3) linear RGB: linear RGB float32 (size,
    size, 3) in [0, 1], the same for a name and palette on every run. "lookalike_stripes": diagonal bands of the
    palette's colours, as hazard tape; "lookalike_cells": irregular patches, each one of its colours;
    "lookalike_checks": a turned checkerboard of random cell sizes; "lookalike_rings": concentric bands. For training
    only (:data:`TRAINING_LOOKALIKE_TEXTURES`): "lookalike_blobs", smooth noise cut into its colours;
    "lookalike_dots", discs of its colours scattered on one of them; "lookalike_patches", overlapping rectangles."""
    known = LOOKALIKE_TEXTURES + TRAINING_LOOKALIKE_TEXTURES
    if name not in known:
        raise ValueError(f"unknown look-alike texture {name!r}; known: {list(known)}")
    palette = np.asarray(palette, np.float32).reshape(-1, 3)
    rng = np.random.default_rng([sum(map(ord, name)), 0x1A1C])
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if name == "lookalike_stripes":  # bands of random widths across the diagonal, the colours in turn
        widths = rng.uniform(0.03, 0.09, 64)
        edges = np.cumsum(widths)
        band = np.searchsorted(edges, ((x + y) / 2 * 4) % edges[-1])
        colour = band % len(palette)
    elif name == "lookalike_checks":  # a checkerboard turned by a random angle, its squares in turn
        a, n = rng.uniform(0, np.pi / 2), int(rng.integers(5, 12))
        u, v = np.cos(a) * x + np.sin(a) * y, -np.sin(a) * x + np.cos(a) * y
        colour = (np.floor(u * n).astype(int) + 2 * np.floor(v * n).astype(int)) % len(palette)
    elif name == "lookalike_rings":  # rings of random widths about a point off the centre
        widths = rng.uniform(0.02, 0.07, 64)
        r = np.hypot(x - rng.uniform(0.2, 0.8), y - rng.uniform(0.2, 0.8))
        colour = np.searchsorted(np.cumsum(widths), r) % len(palette)
    elif name == "lookalike_blobs":  # smooth noise cut at its quantiles: irregular blobs, a colour each
        field = _noise(rng, size, 18)
        colour = np.searchsorted(np.quantile(field, np.linspace(0, 1, len(palette) + 1)[1:-1]), field)
    elif name == "lookalike_dots":  # discs of random radii and colours on the first colour
        colour = np.zeros((size, size), int)
        for cx, cy, r, c in zip(rng.random(160), rng.random(160), rng.uniform(0.01, 0.05, 160),
                                rng.integers(1, len(palette), 160)):
            colour[np.hypot(x - cx, y - cy) < r] = c
    elif name == "lookalike_patches":  # rectangles of random sizes and colours, each over the last
        colour = np.zeros((size, size), int)
        sizes = rng.uniform(0.05, 0.3, (2, 60))
        for x0, y0, w, h, c in zip(rng.random(60), rng.random(60), *sizes, rng.integers(0, len(palette), 60)):
            colour[(x >= x0) & (x < x0 + w) & (y >= y0) & (y < y0 + h)] = c
    else:  # cells: the nearest of jittered seeds (as the held-out "cells"), each a colour of the palette
        n = int(rng.integers(6, 10))
        small = rng.integers(0, len(palette), (n, n))
        colour = cv2.resize(small.astype(np.float32), (size, size), interpolation=cv2.INTER_NEAREST)
        warp = (8 * _noise(rng, size, 12)).astype(np.float32)
        gx, gy = np.meshgrid(np.arange(size, dtype=np.float32), np.arange(size, dtype=np.float32))
        colour = cv2.remap(colour, gx + warp, gy + warp.T, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REFLECT)
        colour = colour.astype(int)
    shade = 1 + 0.06 * _noise(rng, size, 2)
    return np.ascontiguousarray(np.clip(palette[colour] * shade[..., None], 0, 1).astype(np.float32))


@lru_cache(maxsize=32)
def load_texture(name: str) -> np.ndarray:
    """A texture as linear RGB float32 (H, W, 3) in [0, 1]: a built-in name or the path of an image file.

    Built-ins are scikit-image's CC0 sample photos (``skimage.data``; grey ones are tinted) and procedural
    textures (wood, cloth, felt, marble, and the test videos' ``heldout_*``); nothing is downloaded.
    """
    if name in _PROCEDURAL:
        return _procedural(name)
    if name in HELD_OUT_TEXTURES:
        return held_out_texture(name)
    if name in _PHOTOS:
        from skimage import data as skdata

        img = np.asarray(getattr(skdata, name)())
    elif Path(name).is_file():
        img = io.read_image(name)  # RGB (H, W, 3)
    else:
        raise ValueError(f"unknown texture {name!r}: not a built-in ({texture_names()}) nor an image file")
    if img.ndim == 2:  # a grey photo, tinted
        tint = np.asarray(_TINTS.get(name, (0.9, 0.9, 0.9)), dtype=np.float32)
        return (img[..., None].astype(np.float32) / 255.0) ** 2.2 * tint
    return np.ascontiguousarray((img[..., :3].astype(np.float32) / 255.0) ** 2.2)


_IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def background_files(folder) -> list[str]:
    """The image files of a folder of background photos, sorted; FileNotFoundError or ValueError when there are
    none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"background folder {folder} does not exist")
    files = sorted(str(p) for p in folder.iterdir() if p.suffix.lower() in _IMAGE_EXTS)
    if not files:
        raise ValueError(f"background folder {folder} holds no images ({', '.join(_IMAGE_EXTS)})")
    return files


def sample_texture(tex: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear lookup of ``tex`` at texel coordinates (N,) with mirrored tiling; returns (N, 3)."""
    h, w = tex.shape[:2]
    u = np.mod(u, 2 * w)
    u = np.where(u < w, u, 2 * w - 1 - u)
    v = np.mod(v, 2 * h)
    v = np.where(v < h, v, 2 * h - 1 - v)
    n = len(u)
    cols = 1024  # remap wants maps under 32767 rows: lay the lookups out as a (rows, 1024) image
    pad = (-n) % cols
    mu = np.pad(u.astype(np.float32), (0, pad)).reshape(-1, cols)
    mv = np.pad(v.astype(np.float32), (0, pad)).reshape(-1, cols)
    out = cv2.remap(tex, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return out.reshape(-1, 3)[:n]
