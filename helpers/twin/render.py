"""The twin's renderer: one frame of a capture video, as captured (RGB, depth, masks), by ray casting.

Rendering is ray casting with embree (:class:`helpers.core.raycast.RayCaster`; trimesh's numpy caster is the
fallback): one cast for the primary rays, one towards the light for shadows. The table and the board are
intersected analytically, and the board's texture is box-filtered over each pixel's footprint so the corner
detector sees an antialiased pattern. The rays are the lens's (:func:`.camera.pixel_directions`). Shading:
ambient plus one directional light with Blinn-Phong highlights and cast shadows; then the lens's blur, an
optional motion blur and signal-dependent sensor noise drawn from the seed and the frame id.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from ..core.camera import Camera
from ..core.geometry import as_transform, invert_T, transform_points
from .camera import camera_pose, lens_projection, pixel_directions
from .objects import sample_texture
from .scene import TwinScene, stray_pose

__all__ = ["Frame", "render_frame"]


@dataclass
class Frame:
    """One rendered frame: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 (metres along the optical axis, 0
    where nothing is hit), ``mask`` (H, W) bool (the object's full silhouette, ignoring occluders), ``mask_visib``
    (its visible part), ``T_cam_marker`` and ``T_cam_obj`` (4, 4) (None without an object); ``info["casters"]``
    is the frame's geometry, for the labels."""

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    mask_visib: np.ndarray
    T_cam_marker: np.ndarray
    T_cam_obj: np.ndarray | None = None
    info: dict = field(default_factory=dict)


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
    # board's orientation in the image; the other coloring makes it start from the opposite end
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
    """Flat pixel indices whose rays may hit the axis-aligned box [lo, hi] (marker frame), all when it is not
    wholly in front of the camera.

    The box's edges are sampled and projected with the lens model; their bounding rectangle, padded, holds
    every pixel the box can cover."""
    P = lo + _box_edge_points(bool(hi[2] - lo[2] < 1e-3)) * (hi - lo)
    P_cam = transform_points(T_cam_marker, P)
    if np.any(P_cam[:, 2] <= 1e-3):
        return np.arange(camera.width * camera.height)
    uv, ok = lens_projection(P_cam, camera)
    # parts outside the lens model's field: their pinhole projections lie beyond the image border in the right
    # direction, which is all the bounding rectangle needs
    uv[~ok] = np.clip(uv[~ok], -pad - 1, [camera.width + pad, camera.height + pad])
    u0, v0 = np.maximum(np.floor(uv.min(0) - pad).astype(int), 0)
    u1, v1 = np.minimum(np.ceil(uv.max(0) + pad).astype(int), [camera.width - 1, camera.height - 1])
    if u1 < u0 or v1 < v0:
        return np.zeros(0, dtype=np.int64)
    vv, uu = np.mgrid[v0 : v1 + 1, u0 : u1 + 1]
    return (vv * camera.width + uu).ravel()


class _Part:
    """A rigid geometry of the frame: its caster (in its own frame), its pose, its marker-frame bounding box,
    and per-triangle normals (own frame) and albedo."""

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
        """Rays from ``o`` ((3,) or (N, 3)) along ``dirs`` (N, 3), brought into the part's own frame."""
        if self.T is None:
            return o, dirs
        R, t = self.T[:3, :3], self.T[:3, 3]
        return (o - t) @ R, np.asarray(dirs) @ R.astype(np.asarray(dirs).dtype)

    def occluded(self, origins, dirs) -> np.ndarray:
        """True (N,) where a ray hits the part."""
        return self.caster.occluded(*self.local_rays(origins, dirs))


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
            sub = np.arange(n) if T_cam_marker is None else _box_pixels(p.lo, p.hi, T_cam_marker, camera)
            ol, dl = p.local_rays(o, dirs[sub])
            tk, _, pk = p.caster.cast(ol, dl)
            better = tk < t[sub]
            s = sub[better]
            t[s], part[s], prim[s] = tk[better], k, pk[better]
        return t, part, prim

    def first_hit(self, o, dirs):
        return self.cast(o, dirs)[0]

    def occluded(self, origins, dirs, light_dir=None) -> np.ndarray:
        """True (N,) where a ray hits any part; with one ``light_dir`` only rays through a part's box are cast."""
        out = np.zeros(len(dirs), dtype=bool)
        for p in self.parts:
            if light_dir is None:
                cand = np.arange(len(dirs))
            else:
                cand = np.flatnonzero(_ray_box(origins, light_dir, p.lo, p.hi))
            cand = cand[~out[cand]]
            out[cand] = p.occluded(origins[cand], dirs[cand])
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
    """(x0, x1, y0, y1) on the table (z = 0) holding every point the box [lo, hi] can shadow: its corners and
    their shadows (the light is above the table: :func:`.scene.make_scene` keeps its elevation >= 25 deg)."""
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    q = np.concatenate([c - np.maximum(c[:, 2] / light_dir[2], 0)[:, None] * light_dir, c])
    return q[:, 0].min(), q[:, 0].max(), q[:, 1].min(), q[:, 1].max()


_SRGB_TO_LINEAR = ((np.arange(256, dtype=np.float64) / 255.0) ** 2.2).astype(np.float32).reshape(1, 256)
# linear radiance quantised to 1/4096 -> sRGB-like uint8 (gamma 2.2)
_GAMMA_LUT = np.round((np.arange(4097, dtype=np.float64) / 4096) ** (1 / 2.2) * 255.0).astype(np.uint8)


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
    d_cam = pixel_directions(cam)
    d = d_cam @ R_mc.T.astype(np.float32)  # marker frame, float32 like embree

    # geometry: the object and each stray, each with a caster built with the scene (strays move: rays are
    # brought into their frames instead of rebuilding)
    parts = [_Part(s.caster, stray_pose(s, t_video), s.tris, s.normals, s.albedo) for s in sc.strays]
    if sc._obj_caster is not None:
        parts.insert(0, _Part(sc._obj_caster, None, sc._obj_tris, sc._obj_normals, sc.obj.albedo))
    casters = _Casters(parts)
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
    light_col = (np.asarray(sc.light.color) * sc.light.intensity).astype(np.float32)
    amb = (np.asarray(sc.light.ambient_color) * sc.light.ambient).astype(np.float32)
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
    alb = cv2.LUT(srgb, _SRGB_TO_LINEAR).reshape(-1, 3)  # a 256-entry float LUT gives float output
    tick("table texture")
    table_px = on_table & ~use_mesh
    _board_sheet(sc, X, Y, table_px, alb, T_cam_marker)
    tick("board (box filter)")
    lit = on_table.copy()
    for p in casters.parts:
        rx0, rx1, ry0, ry1 = _shadow_rect(p.lo, p.hi, light_dir)
        sub = _box_pixels(np.array([rx0, ry0, -1e-4]), np.array([rx1, ry1, 1e-4]), T_cam_marker, cam)
        xs, ys = X[sub], Y[sub]
        sub = sub[(xs >= rx0) & (xs <= rx1) & (ys >= ry0) & (ys <= ry1) & table_px[sub] & lit[sub]]
        P = np.stack([X[sub], Y[sub], np.full(len(sub), -2e-5, np.float32)], 1).astype(np.float64)
        lit[sub] = ~p.occluded(P, np.broadcast_to(light_dir, (len(sub), 3)))
    tick("table shadows")
    ndl_tab = np.float32(max(-light_dir[2], 0.0))
    rad = alb * np.take(np.stack([amb, amb + ndl_tab * light_col]), lit.view(np.uint8), axis=0)
    tick("table shading")

    # the object and the strays
    mi = np.flatnonzero(use_mesh)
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
        rad[ms] = 0.8 * sample_texture(stex, (az / np.pi + 1) * tw, (0.5 - el / np.pi) * 2 * th)

    tick("surroundings")
    gains = sc.setting.exposure * np.asarray(sc.setting.white_balance, dtype=np.float32)
    if np.any(gains != 1):  # the camera's exposure and white balance act on linear radiance
        rad *= gains.astype(np.float32)
    idx = (np.clip(rad, 0, 1) * np.float32(4096)).astype(np.int32)
    img = np.take(_GAMMA_LUT, idx).reshape(H, W, 3)  # sRGB uint8
    if sc.setting.optics_blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), sc.setting.optics_blur, borderType=cv2.BORDER_REFLECT)
    if sc.setting.motion_blur > 0:
        img = _motion_blur(sc, img, int(fid))
    if sc.setting.noise > 0:
        # signal-dependent Gaussian noise: sigma^2 = noise^2 (1.5 + 0.02 level) DN^2 (read + shot noise)
        lut = float(sc.setting.noise) * np.sqrt(1.5 + 0.02 * np.arange(256, dtype=np.float64))  # sigma per level
        sigma = cv2.LUT(img, lut.astype(np.float32).reshape(1, 256))
        np.multiply(sigma, _noise(sc, fid), out=sigma)
        np.add(sigma, img, out=sigma)
        np.clip(sigma, 0, 255, out=sigma)
        img = (sigma + np.float32(0.5)).astype(np.uint8)
    tick("gamma, blur, noise")

    depth = np.where(hit, t_hit * d_cam[:, 2], np.float32(0)).astype(np.float32).reshape(H, W)
    mask_visib = (use_mesh & (part == 0) & (sc._obj_caster is not None)).reshape(H, W)  # part 0: the object
    mask = mask_visib.copy()
    if sc._obj_caster is not None:  # pixels where a stray hides the object: cast against the object alone
        occl = np.flatnonzero(use_mesh & (part >= 1))
        mask.reshape(-1)[occl[np.isfinite(sc._obj_caster.first_hit(o, d[occl]))]] = True
    T_cam_obj = None if sc.T_marker_obj is None else T_cam_marker @ sc.T_marker_obj
    tick("depth, masks")
    return Frame(rgb=img, depth=depth, mask=mask, mask_visib=mask_visib, T_cam_marker=T_cam_marker,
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
    rays. A pixel whose footprint corners all fall on one color takes that color; where a checker or sheet
    edge crosses the footprint, ``_EDGE_SUB`` x ``_EDGE_SUB`` samples over it average the reflectance, and the
    sheet's coverage mixes with the table beneath.
    """
    cam = sc.camera
    W, H = cam.width, cam.height
    x0, x1, y0, y1 = sc.paper_rect()
    pix = _box_pixels(np.array([x0, y0, -1e-4]), np.array([x1, y1, 1e-4]), T_cam_marker, cam, pad=3)
    if len(pix) == 0:
        return
    (r0, c0), (r1, c1) = divmod(pix[0], W), divmod(pix[-1], W)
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
    T_mid = camera_pose(sc, t)
    T_mc = invert_T(T_mid)
    grid = [(u, v) for u in (0.2, 0.5, 0.8) for v in (0.2, 0.5, 0.8)]
    d = pixel_directions(cam)[[int(v * cam.height) * cam.width + int(u * cam.width) for u, v in grid]]
    dm = d.astype(np.float64) @ T_mc[:3, :3].T
    ok = dm[:, 2] > 1e-3
    P = T_mc[:3, 3] + (-T_mc[2, 3] / dm[ok, 2])[:, None] * dm[ok]
    uv0, ok0 = lens_projection(transform_points(camera_pose(sc, t - e / 2), P), cam)
    uv1, ok1 = lens_projection(transform_points(camera_pose(sc, t + e / 2), P), cam)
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


