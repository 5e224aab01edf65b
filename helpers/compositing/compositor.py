"""Domain randomization (Section III-C): cut the object out of labelled frames, paste it on other photos.

The paper segments the object "by projecting the 3D object model on the 2D image and then cropping the image
inside a convex hull of the projected model vertices", and pastes the cut-outs "on a subset of 2000 images from
the COCO dataset, at varying orientations and color intensities". This module does that, with the labels kept
exact:

* :func:`load_cutout` / :func:`cutouts_from_scenes`: cut-outs from labelled BOP scenes, with the paper's
  convex-hull mask (``mask_hull/`` when the labelling stage wrote it, otherwise the hull of the projected model
  vertices or of the full silhouette ``mask/``) or the exact visible silhouette ``mask_visib/``.
* :func:`paste_affine`, :func:`transform_keypoints`: the 2x3 similarity of a paste (rotation, scale,
  translation, optional mirror) and the keypoint transform. :class:`Compositor` uses the *same* matrix for
  ``cv2.warpAffine`` (pixel centres at integers, as the keypoints), so transformed keypoints land exactly where
  the warped pixels go.
* Background sources streamed from disk (any folder of photos), scikit-image's public-domain/CC0 sample photos,
  or procedural textures (:func:`background_source`), through a small :class:`BackgroundPool`: never all in
  memory at once.
* :class:`Compositor`: colour jitter of the object and of the background separately (hue, saturation,
  brightness, contrast as one 3x4 colour matrix), blur, noise, random occluders (shapes or other cut-outs),
  optional edge blending. Work is done on the object's region only and in uint8.
* :func:`write_composite_scene`: a BOP-like scene of composites, streamed (memory flat in N);
  :func:`write_dataset_index` / :func:`read_dataset_index`: the real:DR mixer.

Conventions: pixels (u, v) = (right, down), integer coordinates at pixel centres; boxes are ``[x, y, w, h]``
with ``w = x_max - x_min + 1`` over the pixels of the mask (``cv2.boundingRect``, as the twin's labels). A
pasted pixel is one where the warped cut-out alpha is at least 50 %: image and mask use the same rule. In a
composite, ``mask/`` is the pasted region and ``mask_visib/`` the part no occluder covers (BOP's full / visible
pair); a keypoint is visible when it was visible at the source, lands inside the frame on a pasted pixel, and no
occluder covers it; its coordinates are kept either way. A composite is not a pinhole image of a posed camera:
``scene_camera.json`` of a composite scene carries its source frame's ``cam_K`` only (BOP readers need one),
flagged ``"composite": true``, and no ``cam_R_w2c``; the paste's affine lives in ``composites.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core import io as bio
from ..core.geometry import project_points, transform_points

__all__ = [
    "IMAGE_EXTS",
    "SKIMAGE_PHOTOS",
    "CutOut",
    "ColorJitter",
    "DRConfig",
    "Composite",
    "Stats",
    "mask_bbox",
    "hull_mask",
    "hull_mask_from_points",
    "hull_background_fraction",
    "load_cutout",
    "cutouts_from_scenes",
    "paste_affine",
    "transform_keypoints",
    "affine_label_error",
    "color_matrix",
    "apply_color",
    "procedural_background",
    "background_source",
    "folder_backgrounds",
    "skimage_backgrounds",
    "procedural_backgrounds",
    "BackgroundPool",
    "Compositor",
    "write_composite_scene",
    "mix_dataset",
    "write_dataset_index",
    "read_dataset_index",
    "parse_ratio",
    "main",
]

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")

#: Photos shipped inside scikit-image (``skimage/data``), all public domain or CC0 per their docstrings in
#: ``skimage.data``; read from the installed package, never downloaded.
SKIMAGE_PHOTOS = (
    "astronaut.png",
    "brick.png",
    "camera.png",
    "chelsea.png",
    "clock_motion.png",
    "coffee.png",
    "coins.png",
    "grass.png",
    "gravel.png",
    "hubble_deep_field.jpg",
    "ihc.png",
    "retina.jpg",
    "rocket.jpg",
)

# A label pixel is "object" where the warped alpha is at least half: the same rule for image and mask.
_ALPHA_THRESHOLD = 127


# --------------------------------------------------------------------------- small geometry


def mask_bbox(mask) -> list[int]:
    """Tight box ``[x, y, w, h]`` (px) of the non-zero pixels of ``mask`` (H, W); ``[-1, -1, -1, -1]`` if empty."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask must be (H, W); got {m.shape}")
    m8 = m.astype(np.uint8) if m.dtype != np.uint8 else m
    if cv2.countNonZero(m8) == 0:
        return [-1, -1, -1, -1]
    x, y, w, h = cv2.boundingRect(m8)
    return [int(x), int(y), int(w), int(h)]


def hull_mask_from_points(uv, shape) -> np.ndarray:
    """Filled convex hull (H, W) bool of pixels ``uv`` (N, 2), e.g. the projected model vertices (the paper's mask).

    Rasterised with 1/16 px vertex precision; a pixel is in when its centre is inside the hull.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    h, w = int(shape[0]), int(shape[1])
    out = np.zeros((h, w), np.uint8)
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    if uv.shape[0] < 3:
        return out.astype(bool)
    hull = cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2)
    cv2.fillConvexPoly(out, np.round(hull * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
    return out.astype(bool)


def hull_mask(mask) -> np.ndarray:
    """Convex hull (H, W) bool of a silhouette mask (H, W): the paper's cut-out from an exact mask."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask must be (H, W); got {m.shape}")
    m8 = (m > 0).astype(np.uint8)
    out = np.zeros_like(m8)
    pts = cv2.findNonZero(m8)
    if pts is None:
        return out.astype(bool)
    hull = cv2.convexHull(pts).reshape(-1, 2).astype(np.int32)
    cv2.fillConvexPoly(out, hull, 1, lineType=cv2.LINE_8)
    return (out > 0) | (m8 > 0)


def hull_background_fraction(hull, silhouette) -> float:
    """Fraction of the hull's pixels that are not the object (the background the paper's hull pastes along)."""
    hull = np.asarray(hull) > 0
    n = int(hull.sum())
    if n == 0:
        raise ValueError("hull mask is empty")
    return float((hull & ~(np.asarray(silhouette) > 0)).sum()) / n


def paste_affine(angle_deg: float, scale: float, center_src, center_dst, flip: bool = False) -> np.ndarray:
    """The 2x3 similarity of a paste: rotate by ``angle_deg`` and scale by ``scale`` about ``center_src``, then
    move ``center_src`` to ``center_dst`` (both (2,) px). ``flip`` mirrors left-right about ``center_src`` first.

    Angles follow ``cv2.getRotationMatrix2D``: positive turns the image counter-clockwise as displayed (v down).
    ``uv_dst = A[:, :2] @ uv_src + A[:, 2]``; the same matrix drives ``cv2.warpAffine``.
    """
    c = np.asarray(center_src, dtype=np.float64).reshape(2)
    d = np.asarray(center_dst, dtype=np.float64).reshape(2)
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be finite and > 0; got {scale}")
    th = np.deg2rad(float(angle_deg))
    a, b = scale * np.cos(th), scale * np.sin(th)
    L = np.array([[a, b], [-b, a]])
    if flip:
        L = L @ np.diag([-1.0, 1.0])
    return np.concatenate([L, (d - L @ c)[:, None]], axis=1)


def transform_keypoints(uv, A) -> np.ndarray:
    """Apply a 2x3 affine ``A`` to pixels ``uv`` (N, 2) (or (N, 3) rows u, v, visible: visibility kept)."""
    uv = np.asarray(uv, dtype=np.float64)
    A = np.asarray(A, dtype=np.float64)
    if A.shape != (2, 3):
        raise ValueError(f"A must be 2x3; got {A.shape}")
    if uv.ndim != 2 or uv.shape[1] not in (2, 3):
        raise ValueError(f"uv must be (N, 2) or (N, 3); got {uv.shape}")
    out = uv.copy()
    out[:, :2] = uv[:, :2] @ A[:, :2].T + A[:, 2]
    return out


def affine_label_error(uv_src, A, out_size, sigma: float = 2.0) -> np.ndarray:
    """How far each transformed keypoint is from where ``cv2.warpAffine`` moves its pixels (px, (N,)).

    A Gaussian spot (``sigma`` px) is drawn at each source keypoint ``uv_src`` (N, 2), warped by ``A`` (2x3) into
    an ``out_size`` = (W, H) image exactly as the compositor warps the cut-out, and its centroid compared with
    ``A`` applied to the keypoint. Keypoints whose spot leaves the image get NaN. A check of the convention
    (pixel centres at integers) that any paste pipeline can run on its own matrices.
    """
    uv = np.asarray(uv_src, dtype=np.float64).reshape(-1, 2)
    A = np.asarray(A, dtype=np.float64)
    W, H = int(out_size[0]), int(out_size[1])
    uv_dst = transform_keypoints(uv, A)
    r = int(np.ceil(4 * sigma))
    lin = np.abs(np.linalg.det(A[:, :2])) ** 0.5
    R = int(np.ceil(4 * sigma * lin)) + 2
    out = np.full(len(uv), np.nan)
    for j, ((u, v), (ud, vd)) in enumerate(zip(uv, uv_dst, strict=True)):
        x0, y0 = int(np.floor(u)) - r, int(np.floor(v)) - r
        ys, xs = np.mgrid[y0:y0 + 2 * r + 2, x0:x0 + 2 * r + 2]
        spot = np.exp(-((xs - u) ** 2 + (ys - v) ** 2) / (2 * sigma**2)).astype(np.float32)
        X0, Y0 = int(np.floor(ud)) - R, int(np.floor(vd)) - R
        if X0 < 0 or Y0 < 0 or X0 + 2 * R + 2 > W or Y0 + 2 * R + 2 > H:
            continue
        # spot patch at (x0, y0) -> output patch at (X0, Y0): the same matrix with both offsets folded in
        Ap = A.copy()
        Ap[:, 2] = A[:, :2] @ (x0, y0) + A[:, 2] - (X0, Y0)
        w = cv2.warpAffine(spot, Ap, (2 * R + 2, 2 * R + 2), flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        yy, xx = np.mgrid[0:2 * R + 2, 0:2 * R + 2]
        cu, cv = (w * xx).sum() / w.sum() + X0, (w * yy).sum() / w.sum() + Y0
        out[j] = float(np.hypot(cu - ud, cv - vd))
    return out


def _compose(A2, A1) -> np.ndarray:
    """2x3 affine of ``A2 after A1``."""
    return np.concatenate([A2[:, :2] @ A1[:, :2], (A2[:, :2] @ A1[:, 2] + A2[:, 2])[:, None]], axis=1)


# Scalar draws from rng.random(): Generator.uniform / .integers cost ~10x more per call, and a composite makes
# dozens of them.
def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return lo + (hi - lo) * rng.random()


def _i(rng: np.random.Generator, lo: int, hi: int) -> int:
    """An integer in [lo, hi)."""
    return min(hi - 1, lo + int((hi - lo) * rng.random()))


# --------------------------------------------------------------------------- colour


@dataclass(frozen=True)
class ColorJitter:
    """Ranges of a colour jitter: hue rotation (deg, +-), saturation, brightness and contrast factors (lo, hi)."""

    hue_deg: float = 8.0
    saturation: tuple[float, float] = (0.7, 1.3)
    brightness: tuple[float, float] = (0.7, 1.3)
    contrast: tuple[float, float] = (0.7, 1.3)

    def sample(self, rng: np.random.Generator) -> dict:
        return {
            "hue_deg": _u(rng, -self.hue_deg, self.hue_deg),
            "saturation": _u(rng, *self.saturation),
            "brightness": _u(rng, *self.brightness),
            "contrast": _u(rng, *self.contrast),
        }


_LUMA_T = (0.299, 0.587, 0.114)


def color_matrix(hue_deg: float = 0.0, saturation: float = 1.0, brightness: float = 1.0, contrast: float = 1.0):
    """3x4 matrix ``M`` with ``rgb_out = M[:, :3] @ rgb + M[:, 3]`` (0-255 scale) applying, in order: a hue
    rotation about the grey axis, a saturation change about the luma, a contrast change about mid-grey (128) and
    a brightness gain. One ``cv2.transform`` applies it to a uint8 image with saturation.
    """
    # Rodrigues rotation about the grey axis k = (1, 1, 1) / sqrt(3): R = c I + s [k]x + (1 - c) k k^T. It keeps
    # grey, so R @ S = sat R + (1 - sat) 1 luma^T for S = sat I + (1 - sat) 1 luma^T.
    th = math.radians(hue_deg)
    c, s = math.cos(th), math.sin(th) / math.sqrt(3.0)
    d, o = c + (1 - c) / 3.0, (1 - c) / 3.0
    R = ((d, o - s, o + s), (o + s, d, o - s), (o - s, o + s, d))
    g, sat = brightness * contrast, saturation
    off = brightness * 128.0 * (1 - contrast)
    return np.array([[g * (sat * R[i][j] + (1 - sat) * _LUMA_T[j]) for j in range(3)] + [off] for i in range(3)])


def apply_color(img: np.ndarray, M) -> np.ndarray:
    """Apply a 3x4 colour matrix (from :func:`color_matrix`) to an RGB uint8 image, saturating to 0-255."""
    img = np.asarray(img)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"img must be RGB uint8 (H, W, 3); got {img.dtype} {img.shape}")
    return cv2.transform(img, np.asarray(M, dtype=np.float32))


# --------------------------------------------------------------------------- cut-outs


@dataclass
class CutOut:
    """The object cut out of one labelled frame.

    ``rgb`` (h, w, 3) uint8 is the frame inside the box of the mask (padded by a few pixels so bilinear warps
    sample real pixels at the rim); ``alpha`` (h, w) uint8 0/255 the pasted region (the paper's hull, or the
    exact visible silhouette); ``visib`` (h, w) bool the exact visible silhouette where known (else None);
    ``keypoints`` (K, 3) u, v, visible in *source frame* pixels; ``outline`` (M, 2) the convex hull of the full
    object in source frame pixels (for ``bbox_obj``); ``origin`` (2,) the crop's top-left pixel in the frame.
    """

    rgb: np.ndarray
    alpha: np.ndarray
    keypoints: np.ndarray
    outline: np.ndarray
    origin: np.ndarray
    obj_id: int = 1
    visib: np.ndarray | None = None
    K: np.ndarray | None = None
    source: dict = field(default_factory=dict)

    @property
    def center(self) -> np.ndarray:
        """Centre (2,) of the alpha box in crop pixels: the point a paste rotates about."""
        x, y, w, h = mask_bbox(self.alpha)
        return np.array([x + (w - 1) / 2.0, y + (h - 1) / 2.0])

    @property
    def size(self) -> float:
        """Longer side of the alpha box (px)."""
        _, _, w, h = mask_bbox(self.alpha)
        return float(max(w, h))


def _read_mask(path: Path) -> np.ndarray | None:
    if not path.is_file():
        return None
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise ValueError(f"{path} could not be decoded as a mask image")
    return m > 127


def load_cutout(scene, fid: int, mask: str = "hull", inst: int = 0, vertices=None, pad: int = 2) -> CutOut:
    """Cut the object (instance ``inst``) out of frame ``fid`` of a labelled scene.

    Parameters
    ----------
    scene : helpers.io.BopScene or path of a labelled BOP scene (rgb/, scene_kpts.json, masks).
    mask : "hull" (the paper: convex hull of the projected model; from ``mask_hull/`` if present, else from
        ``vertices`` projected with scene_gt.json and the camera, else the hull of ``mask/`` (full silhouette)
        or of ``mask_visib/``) or "visib" (the exact visible silhouette ``mask_visib/``).
    vertices : (V, 3) model vertices in metres, optional: used for the hull when ``mask_hull/`` is absent.

    Raises FileNotFoundError when the frame's needed masks are absent and ValueError when the mask is empty or
    the frame has no keypoint labels.
    """
    if not isinstance(scene, bio.BopScene):
        scene = bio.BopScene(scene)
    fid = int(fid)
    if mask not in ("hull", "visib"):
        raise ValueError(f"mask must be 'hull' or 'visib'; got {mask!r}")
    if scene.kpts is None:
        raise ValueError(f"{scene.root} is not a labelled scene: scene_kpts.json is absent")
    if fid not in scene.kpts or len(scene.kpts[fid]) <= inst:
        raise ValueError(f"{scene.root}: frame {fid} has no keypoint labels for instance {inst}")
    kp_row = scene.kpts[fid][inst]
    name = f"{fid:06d}_{inst:06d}.png"
    full = _read_mask(scene.root / "mask" / name)
    visib = _read_mask(scene.root / "mask_visib" / name)
    if mask == "visib":
        if visib is None:
            raise FileNotFoundError(f"{scene.root / 'mask_visib' / name} does not exist (needed for mask='visib')")
        alpha, hull_from = visib, "mask_visib"
    else:
        hull_file = _read_mask(scene.root / "mask_hull" / name)
        alpha, hull_from = None, None
        if hull_file is not None:
            alpha, hull_from = hull_file, "mask_hull"
        elif vertices is not None and scene.gt is not None and fid in scene.gt and len(scene.gt[fid]) > inst:
            cam = scene.cameras[fid]
            P = transform_points(scene.gt[fid][inst].T_cam_obj, np.asarray(vertices, dtype=np.float64))
            P = P[P[:, 2] > 1e-6]  # vertices behind the camera project nowhere
            shape = (full if full is not None else visib).shape if (full is not None or visib is not None) else None
            if shape is None:
                shape = scene.rgb(fid).shape[:2]
            uv = project_points(P, cam.K, cam.dist) if len(P) else np.zeros((0, 2))
            alpha, hull_from = hull_mask_from_points(uv, shape), "vertices"
        elif full is not None:
            alpha, hull_from = hull_mask(full), "mask"
        elif visib is not None:
            alpha, hull_from = hull_mask(visib), "mask_visib"
        if alpha is None:
            raise FileNotFoundError(f"{scene.root}: frame {fid} has no mask_hull/, mask/ or mask_visib/ {name}")
    if not alpha.any():
        raise ValueError(f"{scene.root}: frame {fid} has an empty {hull_from} mask")
    rgb = scene.rgb(fid)
    H, W = rgb.shape[:2]
    if alpha.shape != (H, W):
        raise ValueError(f"{scene.root}: frame {fid} mask is {alpha.shape[::-1]} but the image is {W}x{H}")
    x, y, w, h = mask_bbox(alpha)
    x0, y0 = max(0, x - pad), max(0, y - pad)
    x1, y1 = min(W, x + w + pad), min(H, y + h + pad)
    crop = (slice(y0, y1), slice(x0, x1))
    ref = full if full is not None else (visib if visib is not None else alpha)
    pts = cv2.findNonZero(ref.astype(np.uint8))
    outline = cv2.convexHull(pts).reshape(-1, 2).astype(np.float64) if pts is not None else np.zeros((0, 2))
    return CutOut(
        rgb=np.ascontiguousarray(rgb[crop]),
        alpha=np.ascontiguousarray(alpha[crop]).astype(np.uint8) * 255,
        keypoints=np.asarray(kp_row["keypoints"], dtype=np.float64).copy(),
        outline=outline,
        origin=np.array([x0, y0], dtype=np.float64),
        obj_id=int(kp_row["obj_id"]),
        visib=None if visib is None else np.ascontiguousarray(visib[crop]),
        K=scene.cameras[fid].K.copy(),
        source={"scene": str(scene.root), "frame": fid, "inst": int(inst), "mask": mask, "hull_from": hull_from,
                "frame_size": [int(W), int(H)]},
    )


def _touches_border(co: CutOut) -> bool:
    W, H = co.source["frame_size"]
    x, y, w, h = mask_bbox(co.alpha)
    x, y = x + int(co.origin[0]), y + int(co.origin[1])
    return x <= 0 or y <= 0 or x + w >= W or y + h >= H


class Stats(dict):
    """Counters of skipped and adjusted inputs (a dict of str -> int); ``add(key)`` increments."""

    def add(self, key: str, n: int = 1) -> None:
        self[key] = self.get(key, 0) + n


def cutouts_from_scenes(
    scenes: Iterable,
    mask: str = "hull",
    max_cutouts: int | None = 400,
    min_pixels: int = 64,
    vertices=None,
    stats: Stats | None = None,
    skip_truncated: bool = True,
) -> list[CutOut]:
    """Cut-outs from every labelled frame of ``scenes`` (paths or BopScene), evenly thinned to ``max_cutouts``.

    Frames whose mask is missing or empty, or smaller than ``min_pixels``, are skipped and counted in ``stats``
    (keys ``missing_mask``, ``empty_mask``, ``small_mask``, ``no_labels``), and with ``skip_truncated`` those
    whose cut-out touches the frame's border (``truncated``): pasted elsewhere, the frame's straight edge would
    cut the object. Raises ValueError when no frame of any scene gives a cut-out. Cut-outs are small crops, but
    all of them are held in memory: ``max_cutouts`` bounds that.
    """
    stats = Stats() if stats is None else stats
    pairs = []
    opened = []
    for s in scenes:
        sc = s if isinstance(s, bio.BopScene) else bio.BopScene(s)
        if sc.kpts is None:
            raise ValueError(f"{sc.root} is not a labelled scene: scene_kpts.json is absent")
        opened.append(sc)
        pairs += [(sc, fid) for fid in sc.frame_ids]
    if max_cutouts is not None and len(pairs) > max_cutouts:
        idx = np.unique(np.linspace(0, len(pairs) - 1, int(max_cutouts)).round().astype(int))
        pairs = [pairs[i] for i in idx]
    out = []
    for sc, fid in pairs:
        if fid not in sc.kpts or not sc.kpts[fid]:
            stats.add("no_labels")
            continue
        try:
            co = load_cutout(sc, fid, mask=mask, vertices=vertices)
        except FileNotFoundError:
            stats.add("missing_mask")
            continue
        except ValueError as e:
            if "empty" not in str(e):
                raise
            stats.add("empty_mask")
            continue
        if int(np.count_nonzero(co.alpha)) < min_pixels:
            stats.add("small_mask")
            continue
        if skip_truncated and _touches_border(co):
            stats.add("truncated")
            continue
        out.append(co)
    if not out:
        roots = ", ".join(str(s.root) for s in opened)
        raise ValueError(f"no usable cut-out in {roots or 'the given scenes'} (skipped: {dict(stats)})")
    stats["cutouts"] = len(out)
    return out


# --------------------------------------------------------------------------- backgrounds


def procedural_background(rng: np.random.Generator, size) -> np.ndarray:
    """A random texture (H, W, 3) uint8 for ``size`` = (W, H): multi-octave colour noise, optionally stripes or
    tiles, and clutter shapes; cheap (a few ms at 640x480)."""
    W, H = int(size[0]), int(size[1])
    img = np.zeros((H, W, 3), np.float32)
    amp = 1.0
    for octave in range(int(rng.integers(2, 5))):
        cells = int(rng.integers(2, 6)) * (2**octave)
        grid = rng.uniform(0, 255, (cells, cells, 3)).astype(np.float32)
        img += amp * cv2.resize(grid, (W, H), interpolation=cv2.INTER_CUBIC)
        amp *= 0.5
    img /= img.max() / 255.0 + 1e-6
    kind = int(rng.integers(3))
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    if kind == 1:  # stripes at a random angle and period
        th, period = rng.uniform(0, np.pi), rng.uniform(8, 60)
        s = 0.5 + 0.5 * np.sin((np.cos(th) * xx + np.sin(th) * yy) * (2 * np.pi / period))
        img = img * (0.5 + 0.5 * s[..., None])
    elif kind == 2:  # tiles
        t = int(rng.integers(12, 64))
        chk = ((xx // t + yy // t) % 2).astype(np.float32)
        img = img * (0.6 + 0.4 * chk[..., None])
    out = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(3, 12))):  # clutter: the distractors a real scene has
        color = tuple(int(c) for c in rng.integers(0, 256, 3))
        c = (int(rng.integers(0, W)), int(rng.integers(0, H)))
        r = int(rng.integers(5, max(6, min(W, H) // 5)))
        if rng.random() < 0.5:
            axes = (r, int(rng.integers(3, r + 4)))
            cv2.ellipse(out, c, axes, float(rng.uniform(0, 180)), 0, 360, color, -1, cv2.LINE_AA)
        else:
            pts = np.array(c) + rng.integers(-r, r + 1, (4, 2))
            cv2.fillPoly(out, [pts.astype(np.int32)], color, cv2.LINE_AA)
    return out


def _fit_background(img: np.ndarray, size, zoom: float, stats: Stats) -> np.ndarray:
    """Resize so the image covers ``size`` = (W, H) at ``zoom`` (>= 1) times the covering scale, aspect kept."""
    W, H = int(size[0]), int(size[1])
    h, w = img.shape[:2]
    cover = max(W / w, H / h)
    if cover > 1:
        stats.add("backgrounds_upscaled")
    s = cover * zoom
    new = (max(W, int(np.ceil(w * s))), max(H, int(np.ceil(h * s))))
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    return cv2.resize(img, new, interpolation=interp)


def _decode(path: Path) -> np.ndarray | None:
    """BGR uint8 image or None; swapped to RGB only after resizing, so a large photo costs one copy."""
    return cv2.imread(str(path), cv2.IMREAD_COLOR)


def folder_backgrounds(
    paths, size, seed: int = 0, stats: Stats | None = None, min_side: int = 32, zoom=(1.0, 1.5)
) -> Iterator[tuple[str, np.ndarray]]:
    """Stream backgrounds from a folder (or an explicit list of files), forever, one decoded image at a time.

    Files are visited in a seeded random order, reshuffled each pass. Unreadable files are skipped and counted
    (``stats["backgrounds_unreadable"]``, each file once), as are images with a side under ``min_side`` px
    (``backgrounds_small``). Each image is resized so it covers the output ``size`` = (W, H) at a random 1-1.5x
    of the covering scale (upscaled when smaller than the output, counted in ``backgrounds_upscaled``; never
    stretched); the compositor then takes a random crop. Yields (name, RGB uint8 image).

    Raises FileNotFoundError for a missing folder and ValueError for a folder without images, or when a whole
    pass finds no readable image.
    """
    stats = Stats() if stats is None else stats
    if isinstance(paths, (str, Path)):
        folder = Path(paths)
        if not folder.is_dir():
            raise FileNotFoundError(f"background folder {folder} does not exist")
        files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_EXTS and p.is_file())
        where = str(folder)
        if not files:
            raise ValueError(f"background folder {folder} holds no images (looked for {', '.join(IMAGE_EXTS)})")
    else:
        files = [Path(p) for p in paths]
        where = "the background list"
        if not files:
            raise ValueError("the background list is empty")
    bad: set[str] = set()
    small: set[str] = set()
    n_pass = n_read = 0
    while True:
        order = np.random.default_rng([int(seed), 101, n_pass]).permutation(len(files))
        good = 0
        for j in order:
            p = files[int(j)]
            if str(p) in bad or str(p) in small:
                continue
            img = _decode(p) if p.is_file() else None
            if img is None:
                bad.add(str(p))
                stats.add("backgrounds_unreadable")
                continue
            if min(img.shape[:2]) < min_side:
                small.add(str(p))
                stats.add("backgrounds_small")
                continue
            good += 1
            n_read += 1
            stats.add("backgrounds_read")
            z = float(np.random.default_rng([int(seed), 103, n_read]).uniform(*zoom))
            fitted = _fit_background(img, size, z, stats)
            del img
            yield p.name, cv2.cvtColor(fitted, cv2.COLOR_BGR2RGB, dst=fitted)
        if good == 0:
            raise ValueError(
                f"no readable background image in {where}: {len(bad)} unreadable, {len(small)} smaller than "
                f"{min_side} px, of {len(files)} files"
            )
        n_pass += 1


def skimage_backgrounds(size, seed: int = 0, stats: Stats | None = None) -> Iterator[tuple[str, np.ndarray]]:
    """Stream the public-domain/CC0 photos shipped inside scikit-image (:data:`SKIMAGE_PHOTOS`), read from the
    installed package's data folder (no download); grayscale ones become 3-channel."""
    import skimage.data

    folder = Path(skimage.data.__file__).parent
    files = [folder / n for n in SKIMAGE_PHOTOS if (folder / n).is_file()]
    if not files:
        raise ValueError(f"none of scikit-image's sample photos is in {folder}")
    yield from folder_backgrounds(files, size, seed=seed, stats=stats)


def procedural_backgrounds(size, seed: int = 0, stats: Stats | None = None, zoom=(1.0, 1.5)):
    """Stream procedural textures (:func:`procedural_background`), forever, deterministic from ``seed``."""
    stats = Stats() if stats is None else stats
    W, H = int(size[0]), int(size[1])
    i = 0
    while True:
        rng = np.random.default_rng([int(seed), 107, i])
        z = float(rng.uniform(*zoom))
        stats.add("backgrounds_read")
        yield f"procedural_{i:06d}", procedural_background(rng, (int(np.ceil(W * z)), int(np.ceil(H * z))))
        i += 1


def background_source(spec, size, seed: int = 0, stats: Stats | None = None):
    """A background stream from ``spec``: a folder path, ``"skimage"`` or ``"procedural"``."""
    if str(spec) == "skimage":
        return skimage_backgrounds(size, seed=seed, stats=stats)
    if str(spec) == "procedural":
        return procedural_backgrounds(size, seed=seed, stats=stats)
    return folder_backgrounds(spec, size, seed=seed, stats=stats)


class BackgroundPool:
    """A few decoded backgrounds held at once, one replaced from the stream every ``reuse`` draws.

    So N composites decode about N / ``reuse`` photos and memory stays at ``slots`` images whatever N is. The
    contents at draw ``i`` depend on ``i`` only (draws must come in order 0, 1, 2, ...), so a composite is the
    same for a seed whatever N.
    """

    def __init__(self, stream: Iterator[tuple[str, np.ndarray]], slots: int = 8, reuse: int = 4):
        if slots < 1 or reuse < 1:
            raise ValueError(f"slots and reuse must be >= 1; got {slots}, {reuse}")
        self.stream = iter(stream)
        self.slots = [self._next() for _ in range(int(slots))]
        self.reuse = int(reuse)
        self._i = 0

    def _next(self) -> tuple[str, np.ndarray]:
        try:
            return next(self.stream)
        except StopIteration:
            raise ValueError("the background stream ended: give an endless one (the sources here cycle)") from None

    def draw(self, i: int, rng: np.random.Generator) -> tuple[str, np.ndarray]:
        """Background (name, image) for composite ``i``, picked by ``rng`` among the slots."""
        if i < self._i:
            raise ValueError(f"draws must come in order; asked for {i} after {self._i}")
        while self._i < i:
            self._i += 1
            if self._i % self.reuse == 0:
                k = (self._i // self.reuse - 1) % len(self.slots)
                self.slots[k] = self._next()
        return self.slots[_i(rng, 0, len(self.slots))]


# --------------------------------------------------------------------------- compositing


@dataclass(frozen=True)
class DRConfig:
    """Parameters of the randomization (sizes in px; probabilities in [0, 1]).

    ``size`` (W, H) of the output. ``scale_mode`` "canvas": the object's longer side becomes ``size_range``
    times the canvas's shorter side; "source": scaled by ``scale_range`` from its size in the source frame.
    Either way a cut-out whose rotated box would not fit the canvas is scaled down to fit (counted in
    ``scale_clamped``). ``max_outside``: at most this fraction of the rotated box may leave the canvas (keypoints
    that leave get visible 0). ``flip_perm``: keypoint permutation of a mirror image; flips happen only when
    given (a mirrored object is not the object unless its keypoints map onto each other).
    """

    size: tuple[int, int] = (640, 480)
    scale_mode: str = "canvas"
    size_range: tuple[float, float] = (0.25, 0.65)
    scale_range: tuple[float, float] = (0.7, 1.3)
    rotation_deg: tuple[float, float] = (-180.0, 180.0)
    max_outside: float = 0.15
    flip_perm: tuple[int, ...] | None = None
    p_flip: float = 0.5
    obj_jitter: ColorJitter = ColorJitter()
    bg_jitter: ColorJitter = ColorJitter(hue_deg=40.0, saturation=(0.4, 1.5), brightness=(0.5, 1.4),
                                         contrast=(0.5, 1.4))
    p_occluder: float = 0.4
    max_occluders: int = 2
    occluder_size: tuple[float, float] = (0.15, 0.4)
    p_occluder_cutout: float = 0.5
    min_visible: float = 0.4
    p_edge_blend: float = 0.5
    edge_sigma: tuple[float, float] = (0.5, 1.5)
    p_blur: float = 0.3
    blur_sigma: tuple[float, float] = (0.5, 1.5)
    p_noise: float = 0.5
    noise_sigma: tuple[float, float] = (2.0, 8.0)

    def __post_init__(self):
        if len(self.size) != 2 or min(int(s) for s in self.size) < 16:
            raise ValueError(f"size must be (W, H) with both >= 16 px; got {self.size}")
        if self.scale_mode not in ("canvas", "source"):
            raise ValueError(f"scale_mode must be 'canvas' or 'source'; got {self.scale_mode!r}")
        for name in ("size_range", "scale_range"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name} must be 0 < lo <= hi; got {(lo, hi)}")
        if not 0 <= self.max_outside < 0.5:
            raise ValueError(f"max_outside must be in [0, 0.5); got {self.max_outside}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Composite:
    """One composite image with exact labels.

    ``rgb`` (H, W, 3) uint8; ``keypoints`` (K, 3) u, v, visible in composite pixels; ``roi`` (x0, y0, x1, y1) the
    region the object was pasted in; ``mask_roi`` / ``visib_roi`` (y1-y0, x1-x0) bool the pasted mask before
    and after occluders; ``affine`` (2, 3) maps source-frame pixels to composite pixels; ``record`` the drawn
    parameters (JSON-able).
    """

    rgb: np.ndarray
    keypoints: np.ndarray
    obj_id: int
    roi: tuple[int, int, int, int]
    mask_roi: np.ndarray
    visib_roi: np.ndarray
    affine: np.ndarray
    bbox_obj: list[int]
    record: dict

    def mask(self, visible: bool = True) -> np.ndarray:
        """Full-size (H, W) bool mask of the pasted object (``visible``: minus occluders)."""
        out = np.zeros(self.rgb.shape[:2], bool)
        x0, y0, x1, y1 = self.roi
        out[y0:y1, x0:x1] = self.visib_roi if visible else self.mask_roi
        return out

    def _bbox(self, m) -> list[int]:
        b = mask_bbox(m)
        if b[0] < 0:
            return b
        return [b[0] + self.roi[0], b[1] + self.roi[1], b[2], b[3]]

    @property
    def bbox_visib(self) -> list[int]:
        return self._bbox(self.visib_roi)

    def gt_info(self) -> dict:
        """The BOP ``scene_gt_info.json`` row of this composite."""
        n_all = int(np.count_nonzero(self.mask_roi))
        n_vis = int(np.count_nonzero(self.visib_roi))
        return {
            "bbox_obj": self.bbox_obj,
            "bbox_visib": self.bbox_visib,
            "px_count_all": n_all,
            "px_count_valid": n_all,
            "px_count_visib": n_vis,
            "visib_fract": float(n_vis / n_all) if n_all else 0.0,
        }


class Compositor:
    """Make composites: ``comp(i)`` for i = 0, 1, 2, ... (in order), deterministic for ``seed``.

    Parameters
    ----------
    cutouts : list of CutOut (e.g. from :func:`cutouts_from_scenes`).
    backgrounds : a BackgroundPool, or a stream of (name, image) (wrapped in a pool).
    config : DRConfig.
    seed : int. Composite ``i`` draws from ``np.random.default_rng([seed, i])``.
    """

    def __init__(self, cutouts: Sequence[CutOut], backgrounds, config: DRConfig = DRConfig(), seed: int = 0,
                 stats: Stats | None = None):
        if not cutouts:
            raise ValueError("cutouts is empty: nothing to paste")
        self.cutouts = list(cutouts)
        self.pool = backgrounds if isinstance(backgrounds, BackgroundPool) else BackgroundPool(backgrounds)
        self.config = config
        self.seed = int(seed)
        self.stats = Stats() if stats is None else stats
        W, H = (int(s) for s in config.size)
        nk = {len(c.keypoints) for c in self.cutouts}
        if config.flip_perm is not None:
            perm = np.asarray(config.flip_perm, dtype=int)
            if any(n != len(perm) for n in nk) or sorted(perm.tolist()) != list(range(len(perm))):
                raise ValueError(f"flip_perm must be a permutation of the {sorted(nk)} keypoints; got {perm.tolist()}")
        # A Gaussian noise tile (centred at 128) cropped at random offsets: no per-image random draw.
        nrng = np.random.default_rng([self.seed, 109])
        self._noise = np.clip(nrng.normal(128, 32, (H + 64, W + 64, 3)), 0, 255).astype(np.uint8)
        self._centers = [c.center for c in self.cutouts]
        self._sizes = [c.size for c in self.cutouts]
        self._boxes = [mask_bbox(c.alpha) for c in self.cutouts]
        # RGBA copies: one warp moves colour and alpha together
        self._rgba = [np.ascontiguousarray(np.dstack([c.rgb, c.alpha])) for c in self.cutouts]

    # -- geometry of one paste
    def _draw_affine(self, k: int, rng, size_frac=None) -> tuple[np.ndarray, dict]:
        """Affine (crop pixels -> canvas) for cut-out ``k`` and its record; ``size_frac`` pins the size (px) of an
        occluder, whose clamping is not counted."""
        cfg = self.config
        W, H = (int(s) for s in cfg.size)
        _, _, bw, bh = self._boxes[k]
        angle = _u(rng, *cfg.rotation_deg)
        if size_frac is not None:
            s = size_frac / self._sizes[k]
        elif cfg.scale_mode == "canvas":
            s = _u(rng, *cfg.size_range) * min(W, H) / self._sizes[k]
        else:
            s = _u(rng, *cfg.scale_range)
        flip = cfg.flip_perm is not None and rng.random() < cfg.p_flip
        c, si = abs(np.cos(np.deg2rad(angle))), abs(np.sin(np.deg2rad(angle)))
        ext = np.array([bw * c + bh * si, bw * si + bh * c])
        fit = min(W / (s * ext[0]), H / (s * ext[1]))
        clamped = fit < 1
        if clamped:  # the cut-out would not fit the canvas: scale it down (policy, counted)
            s *= fit * 0.999
            if size_frac is None:
                self.stats.add("scale_clamped")
        ext = ext * s
        lo = ext * (0.5 - cfg.max_outside) - 0.5
        hi = np.array([W, H]) - 0.5 - ext * (0.5 - cfg.max_outside)
        dst = np.array([_u(rng, lo[0], max(lo[0], hi[0])), _u(rng, lo[1], max(lo[1], hi[1]))])
        A = paste_affine(angle, s, self._centers[k], dst, flip=flip)
        rec = {"rotation_deg": angle, "scale": float(s), "flip": bool(flip), "center": dst.tolist(),
               "scale_clamped": bool(clamped)}
        return A, rec

    def _warp(self, k: int, A: np.ndarray, pad: int, M=None):
        """Warp cut-out ``k`` by ``A`` (crop -> canvas) into its canvas region only, colour matrix ``M`` (3x4) applied.

        Returns ((x0, y0, x1, y1), rgb (h, w, 3) uint8, mask (h, w) uint8 0/255) or None if off the canvas.
        """
        W, H = (int(s) for s in self.config.size)
        h, w = self._rgba[k].shape[:2]
        corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
        q = corners @ A[:, :2].T + A[:, 2]
        x0 = max(0, int(np.floor(q[:, 0].min())) - pad)
        y0 = max(0, int(np.floor(q[:, 1].min())) - pad)
        x1 = min(W, int(np.ceil(q[:, 0].max())) + 1 + pad)
        y1 = min(H, int(np.ceil(q[:, 1].max())) + 1 + pad)
        if x1 <= x0 or y1 <= y0:
            return None
        Ar = A.copy()
        Ar[:, 2] -= (x0, y0)
        dsz = (x1 - x0, y1 - y0)
        wa = cv2.warpAffine(self._rgba[k], Ar, dsz, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                            borderValue=(0, 0, 0, 0))
        _, m = cv2.threshold(cv2.extractChannel(wa, 3), _ALPHA_THRESHOLD, 255, cv2.THRESH_BINARY)
        rgb = cv2.cvtColor(wa, cv2.COLOR_RGBA2RGB)  # (cv2.transform of 4 channels is several times slower)
        if M is not None:
            rgb = cv2.transform(rgb, np.asarray(M, dtype=np.float32))
        return (x0, y0, x1, y1), rgb, m

    def _paste(self, canvas, roi, rgb, m, rng, edge: bool) -> float:
        x0, y0, x1, y1 = roi
        view = canvas[y0:y1, x0:x1]
        if edge:  # feathered alpha: the label stays the hard mask (alpha >= 50%)
            sigma = _u(rng, *self.config.edge_sigma)
            kf = 2 * int(math.ceil(2 * sigma)) + 1  # +-2 sigma: the rest of the Gaussian changes nothing in uint8
            a = cv2.max(cv2.GaussianBlur(m, (kf, kf), sigma), cv2.min(m, 128))
            a3 = cv2.merge((a, a, a))
            fg = cv2.multiply(rgb, a3, scale=1 / 255)
            bgw = cv2.multiply(view, cv2.bitwise_not(a3), scale=1 / 255)
            cv2.add(fg, bgw, dst=view)
            return sigma
        cv2.copyTo(rgb, m, view)
        return 0.0

    def _occluders(self, canvas, roi, m, k: int, scale: float, rng):
        """Draw occluders (random polygons or other cut-outs) over the object pasted at ``roi`` with mask ``m``;
        one that would leave less than ``min_visible`` of the object uncovered is not drawn.

        Returns the occluded part of the ROI (uint8 0/255) and the records of the occluders drawn.
        """
        cfg = self.config
        x0, y0, x1, y1 = roi
        mask = m > 0
        occ = np.zeros_like(m)
        # occluders: shapes or other cut-outs over the object, kept only if enough of the object stays visible
        occ_rec = []
        n_occ = _i(rng, 1, cfg.max_occluders + 1) if rng.random() < cfg.p_occluder else 0
        n_mask = max(1, int(np.count_nonzero(m)))
        obj_size = self._sizes[k] * scale
        for _ in range(n_occ):
            r = _u(rng, *cfg.occluder_size) * obj_size
            # centre on the object: rejection-sample a pixel of the pasted mask (box of the ROI)
            for _ in range(32):
                cx, cy = _i(rng, x0, x1), _i(rng, y0, y1)
                if m[cy - y0, cx - x0]:
                    break
            if len(self.cutouts) > 1 and rng.random() < cfg.p_occluder_cutout:
                k2 = _i(rng, 0, len(self.cutouts) - 1)
                k2 += k2 >= k
                A2, _ = self._draw_affine(k2, rng, size_frac=2 * r)
                A2[:, 2] += np.array([cx, cy]) - (A2[:, :2] @ self._centers[k2] + A2[:, 2])
                got = self._warp(k2, A2, 0)
                if got is None:
                    continue
                (u0, v0, u1, v1), rgb2, m2 = got
                new = np.zeros_like(m)
                ix0, iy0, ix1, iy1 = max(u0, x0), max(v0, y0), min(u1, x1), min(v1, y1)
                if ix1 > ix0 and iy1 > iy0:
                    new[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0] = m2[iy0 - v0:iy1 - v0, ix0 - u0:ix1 - u0]
                if np.count_nonzero(mask & ~((occ | new) > 0)) < cfg.min_visible * n_mask:
                    continue
                self._paste(canvas, (u0, v0, u1, v1), rgb2, m2, rng, False)
                occ |= new
                src2 = self.cutouts[k2].source
                occ_rec.append({"kind": "cutout", "scene": src2.get("scene"), "frame": src2.get("frame")})
            else:
                nv = _i(rng, 3, 8)
                ang = np.sort(rng.uniform(0, 2 * np.pi, nv))
                rad = r * rng.uniform(0.5, 1.0, nv)
                pts = np.round(np.c_[cx + rad * np.cos(ang), cy + rad * np.sin(ang)]).astype(np.int32)
                new = np.zeros_like(m)
                cv2.fillPoly(new, [pts], 255, cv2.LINE_8, 0, (-x0, -y0))
                if np.count_nonzero(mask & ~((occ | new) > 0)) < cfg.min_visible * n_mask:
                    continue
                color = tuple(int(c) for c in rng.integers(0, 256, 3))
                cv2.fillPoly(canvas, [pts], color, cv2.LINE_8)
                occ |= new
                occ_rec.append({"kind": "shape", "vertices": nv})
        return occ, occ_rec

    def __call__(self, i: int) -> Composite:
        cfg = self.config
        W, H = (int(s) for s in cfg.size)
        rng = np.random.default_rng([self.seed, int(i)])
        # background: a random crop of a pooled photo, flipped at random, colour-jittered
        bg_name, bg = self.pool.draw(int(i), rng)
        bh, bw = bg.shape[:2]
        oy, ox = _i(rng, 0, bh - H + 1), _i(rng, 0, bw - W + 1)
        bgj = cfg.bg_jitter.sample(rng)
        canvas = cv2.transform(bg[oy:oy + H, ox:ox + W], color_matrix(**bgj).astype(np.float32))
        bg_flip = bool(rng.random() < 0.5)
        if bg_flip:
            canvas = cv2.flip(canvas, 1)
        # the object
        k = _i(rng, 0, len(self.cutouts))
        co = self.cutouts[k]
        edge = rng.random() < cfg.p_edge_blend
        pad = 4 if edge else 0
        objj = cfg.obj_jitter.sample(rng)
        for _ in range(8):  # a paste that leaves no pixel (a sliver of a cut-out) is drawn again, never labelled
            A, rec = self._draw_affine(k, rng)
            got = self._warp(k, A, pad, color_matrix(**objj))
            if got is not None and cv2.countNonZero(got[2]) > 0:
                break
            self.stats.add("empty_paste_redrawn")
        else:
            raise ValueError(f"cut-out {k} ({co.source}) leaves no pixel on a {W}x{H} canvas in 8 draws")
        roi, rgb, m = got
        edge_sigma = self._paste(canvas, roi, rgb, m, rng, edge)
        x0, y0, x1, y1 = roi
        mask = m > 0
        occ, occ_rec = self._occluders(canvas, roi, m, k, rec["scale"], rng)
        visib = mask & ~(occ > 0)
        # sensor effects on the whole frame (they move no label)
        blur = _u(rng, *cfg.blur_sigma) if rng.random() < cfg.p_blur else 0.0
        if blur > 0:
            kb = 2 * int(math.ceil(2 * blur)) + 1
            cv2.GaussianBlur(canvas, (kb, kb), blur, dst=canvas)
        noise = _u(rng, *cfg.noise_sigma) if rng.random() < cfg.p_noise else 0.0
        if noise > 0:
            ny, nx = _i(rng, 0, 65), _i(rng, 0, 65)
            g = noise / 32.0
            canvas = cv2.addWeighted(canvas, 1.0, self._noise[ny:ny + H, nx:nx + W], g, -128.0 * g)
        # labels: the paste's affine from source-frame pixels, visibility from source, border and occluders
        A_frame = _compose(A, np.array([[1.0, 0, -co.origin[0]], [0, 1.0, -co.origin[1]]]))
        kp = transform_keypoints(co.keypoints, A_frame)
        if rec["flip"]:
            kp = kp[np.asarray(cfg.flip_perm, dtype=int)]
        ui, vi = np.round(kp[:, 0]).astype(np.int64), np.round(kp[:, 1]).astype(np.int64)
        inside = (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H)
        in_roi = inside & (ui >= x0) & (ui < x1) & (vi >= y0) & (vi < y1)
        occluded = np.zeros(len(kp), bool)
        on_obj = np.zeros(len(kp), bool)
        occluded[in_roi] = occ[vi[in_roi] - y0, ui[in_roi] - x0] > 0
        on_obj[in_roi] = m[vi[in_roi] - y0, ui[in_roi] - x0] > 0
        # visible: visible at the source, inside the canvas, on the pasted pixels, under no occluder
        kp[:, 2] = ((kp[:, 2] > 0) & in_roi & on_obj & ~occluded).astype(np.float64)
        # bbox_obj: the whole transformed object (it may reach past the border), and at least the pasted mask
        bx, by, bw_, bh_ = mask_bbox(m)
        lo_, hi_ = np.array([bx + x0, by + y0]), np.array([bx + x0 + bw_ - 1, by + y0 + bh_ - 1])
        if len(co.outline):
            q = transform_keypoints(co.outline, A_frame)
            lo_ = np.minimum(lo_, np.round(q.min(axis=0)).astype(int))
            hi_ = np.maximum(hi_, np.round(q.max(axis=0)).astype(int))
        bbox_obj = [int(lo_[0]), int(lo_[1]), int(hi_[0] - lo_[0] + 1), int(hi_[1] - lo_[1] + 1)]
        rec.update({
            "index": int(i),
            "source": dict(co.source),
            "cutout": k,
            "affine": A_frame.tolist(),
            "background": bg_name,
            "background_crop": [ox, oy],
            "background_flip": bg_flip,
            "bg_jitter": bgj,
            "obj_jitter": objj,
            "edge_blend_sigma": edge_sigma,
            "occluders": occ_rec,
            "blur_sigma": blur,
            "noise_sigma": noise,
        })
        return Composite(rgb=canvas, keypoints=kp, obj_id=co.obj_id, roi=roi, mask_roi=mask, visib_roi=visib,
                         affine=A_frame, bbox_obj=bbox_obj, record=rec)


# --------------------------------------------------------------------------- writing


class _JsonStream:
    """Write a JSON object ``{"0": ..., "1": ...}`` one entry at a time to a temporary file, renamed on close."""

    def __init__(self, path: Path, overwrite: bool, head: dict | None = None):
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"{self.path} exists; pass overwrite=True to replace it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self.tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        self.f = os.fdopen(fd, "w", encoding="utf-8")
        self.f.write("{")
        self.first = True
        self.nested = head is not None
        if head is not None:
            for k, v in head.items():
                self._entry(k, v)
            self._raw('"frames": {')
            self.first = True

    def _raw(self, text: str) -> None:
        self.f.write(("" if self.first else ",") + "\n" + text)
        self.first = False

    def _entry(self, key, value) -> None:
        self._raw(json.dumps(str(key)) + ": " + json.dumps(value))

    def add(self, key, value) -> None:
        self._entry(key, value)

    def close(self, tail: dict | None = None) -> None:
        """Finish the file (``tail`` entries go after the frames of a nested stream) and rename it in place."""
        if self.nested:
            self.f.write("\n}")
            self.first = False
            for k, v in (tail or {}).items():
                self._entry(k, v)
        self.f.write("\n}\n")
        self.f.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        self.f.close()
        if os.path.exists(self.tmp):
            os.unlink(self.tmp)


def write_composite_scene(
    out,
    cutouts,
    backgrounds,
    n: int,
    seed: int = 0,
    config: DRConfig = DRConfig(),
    overwrite: bool = False,
    stats: Stats | None = None,
    progress: bool = False,
) -> Stats:
    """Write ``n`` composites as a BOP-like scene in ``out`` and return the counters.

    Writes ``rgb/NNNNNN.png``, ``mask/NNNNNN_000000.png`` (pasted mask), ``mask_visib/NNNNNN_000000.png`` (minus
    occluders), ``scene_kpts.json``, ``scene_gt_info.json`` (bbox_visib tight to the visible pasted mask;
    bbox_obj of the transformed full object), ``scene_camera.json`` (the source frame's cam_K, ``"composite":
    true``, no camera pose: a composite is no pinhole view) and ``composites.json`` (per image: source scene and
    frame, the 2x3 affine source -> composite, every drawn parameter; and the counters). Streams: one composite
    in memory at a time, labels written entry by entry. Refuses to replace an existing scene unless
    ``overwrite``.

    ``cutouts`` is a list of CutOut (then ``backgrounds``, ``config`` and ``seed`` make the Compositor) or a
    ready Compositor (then those three are ignored).
    """
    out = Path(out)
    n = int(n)
    if n < 1:
        raise ValueError(f"n must be >= 1; got {n}")
    if (out / "scene_camera.json").exists() and not overwrite:
        raise FileExistsError(f"{out} already holds a scene; pass overwrite=True (--overwrite) to replace it")
    if isinstance(cutouts, Compositor):  # a ready compositor: its config, seed and counters
        comp = cutouts
        stats = comp.stats if stats is None else stats
        seed = comp.seed
    else:
        stats = Stats() if stats is None else stats
        comp = Compositor(cutouts, backgrounds, config, seed, stats)
    head = {"seed": int(seed), "n": n, "config": comp.config.to_dict(),
            "sources": sorted({c.source.get("scene", "") for c in comp.cutouts})}
    streams = {}
    try:
        streams = {
            "kpts": _JsonStream(out / "scene_kpts.json", overwrite),
            "info": _JsonStream(out / "scene_gt_info.json", overwrite),
            "cam": _JsonStream(out / "scene_camera.json", overwrite),
            "rec": _JsonStream(out / "composites.json", overwrite, head=head),
        }
        it = range(n)
        if progress:
            from tqdm.auto import tqdm

            it = tqdm(it, desc="composites")
        for i in it:
            c = comp(i)
            name = f"{i:06d}"
            bio.write_image(out / "rgb" / f"{name}.png", c.rgb, overwrite=overwrite)
            bio.write_image(out / "mask" / f"{name}_000000.png", c.mask(False).astype(np.uint8) * 255, overwrite)
            bio.write_image(out / "mask_visib" / f"{name}_000000.png", c.mask(True).astype(np.uint8) * 255,
                            overwrite)
            kp = [[float(u), float(v), int(vis)] for u, v, vis in c.keypoints]
            streams["kpts"].add(i, [{"obj_id": c.obj_id, "keypoints": kp}])
            streams["info"].add(i, [c.gt_info()])
            K = comp.cutouts[c.record["cutout"]].K
            cam = {"cam_K": (K if K is not None else np.eye(3)).reshape(-1).tolist(), "depth_scale": 1.0,
                   "composite": True}
            streams["cam"].add(i, cam)
            streams["rec"].add(i, c.record)
            stats.add("composites")
        streams["rec"].close(tail={"stats": dict(stats)})
        for key in ("kpts", "info", "cam"):
            streams[key].close()
    except BaseException:
        for s in streams.values():
            if not s.f.closed:
                s.abort()
        raise
    return stats


# --------------------------------------------------------------------------- the real:DR mixer


def parse_ratio(ratio) -> float | None:
    """The real fraction of a mix from ``0.25``, ``"0.25"`` or ``"1:3"`` (real:DR); None stays None."""
    if ratio is None:
        return None
    if isinstance(ratio, str) and ":" in ratio:
        a, b = (float(x) for x in ratio.split(":", 1))
        if a < 0 or b < 0 or a + b == 0:
            raise ValueError(f"ratio {ratio!r} must be real:DR with non-negative parts, not both 0")
        return a / (a + b)
    f = float(ratio)
    if not 0 <= f <= 1:
        raise ValueError(f"ratio must be the real fraction in [0, 1] or 'real:DR'; got {ratio!r}")
    return f


def _labelled_frames(scene) -> list[int]:
    p = Path(scene) / "scene_kpts.json"
    return sorted(bio.read_scene_kpts(p))


def mix_dataset(real_scenes: Sequence, dr_scenes: Sequence, ratio=None, n_total: int | None = None, seed: int = 0):
    """Pick (scene, frame, kind) items mixing real and DR frames with real fraction ``ratio``.

    ``ratio`` None takes every labelled frame of both. Otherwise the largest dataset with that fraction the
    available frames allow (or ``n_total`` items; ValueError if there are not enough), sampled without
    replacement and shuffled with ``seed``. Returns a list of dicts {"scene": str, "frame": int, "kind"}.
    """
    f = parse_ratio(ratio)
    real = [(str(s), fid, "real") for s in real_scenes for fid in _labelled_frames(s)]
    dr = [(str(s), fid, "dr") for s in dr_scenes for fid in _labelled_frames(s)]
    rng = np.random.default_rng([int(seed), 113])
    if f is None:
        items = real + dr
    else:
        R, D = len(real), len(dr)
        cap = min(R / f if f > 0 else np.inf, D / (1 - f) if f < 1 else np.inf)
        total = int(np.floor(cap + 1e-9)) if n_total is None else int(n_total)
        n_real = int(round(f * total))
        n_dr = total - n_real
        if n_real > R or n_dr > D:
            raise ValueError(f"ratio {ratio!r} with {total} items needs {n_real} real and {n_dr} DR frames; "
                             f"there are {R} real and {D} DR")
        items = [real[j] for j in np.sort(rng.choice(R, n_real, replace=False))]
        items += [dr[j] for j in np.sort(rng.choice(D, n_dr, replace=False))]
    order = rng.permutation(len(items))
    return [{"scene": items[j][0], "frame": int(items[j][1]), "kind": items[j][2]} for j in order]


def write_dataset_index(path, real_scenes, dr_scenes, ratio=None, n_total=None, seed: int = 0,
                        overwrite: bool = False) -> Path:
    """Write ``dataset.json``: the mixed list of (scene, frame) with scene paths relative to the file."""
    path = Path(path)
    items = mix_dataset(real_scenes, dr_scenes, ratio, n_total, seed)
    base = path.parent.resolve()
    for it in items:
        it["scene"] = os.path.relpath(Path(it["scene"]).resolve(), base)
    n_real = sum(it["kind"] == "real" for it in items)
    data = {"ratio_real": parse_ratio(ratio), "n_real": n_real, "n_dr": len(items) - n_real, "seed": int(seed),
            "items": items}
    return bio.write_json(path, data, overwrite=overwrite, indent=None)


def read_dataset_index(path) -> list[tuple[Path, int, str]]:
    """Read ``dataset.json``: a list of (scene folder, frame id, "real" | "dr"), scene paths resolved."""
    path = Path(path)
    data = bio.read_json(path)
    if not isinstance(data, dict) or "items" not in data:
        raise ValueError(f"{path}: not a dataset index (no 'items')")
    out = []
    for j, it in enumerate(data["items"]):
        try:
            out.append(((path.parent / it["scene"]).resolve(), int(it["frame"]), str(it["kind"])))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: item {j} must have scene, frame and kind") from e
    return out


# --------------------------------------------------------------------------- command line


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m helpers composite",
        description="Paste the object cut out of labelled scenes on backgrounds (Section III-C); writes a BOP-like "
        "scene of composites and a dataset index mixing real and composite frames.",
    )
    p.add_argument("scenes", nargs="+", help="labelled BOP scene folders (rgb/, scene_kpts.json, masks)")
    p.add_argument("--backgrounds", required=True,
                   help="a folder of photos (searched recursively), or 'skimage' or 'procedural'")
    p.add_argument("--n", type=int, required=True, help="number of composites")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output scene folder")
    p.add_argument("--ratio", default=None,
                   help="real fraction of OUT/dataset.json (e.g. 0.3 or 1:2 real:DR); default: all frames")
    p.add_argument("--size", type=int, nargs=2, metavar=("W", "H"), default=None,
                   help="output size (default: the first source frame's size)")
    p.add_argument("--mask", choices=("hull", "visib"), default="hull",
                   help="cut-out region: the paper's convex hull (default) or the exact visible silhouette")
    p.add_argument("--mesh", default=None,
                   help="object mesh (PLY/OBJ, mm): where mask_hull/ is absent, the hull of its projected vertices "
                   "(needs scene_gt.json) instead of the hull of mask/")
    p.add_argument("--max-cutouts", type=int, default=400)
    p.add_argument("--no-occluders", action="store_true")
    p.add_argument("--overwrite", action="store_true")
    a = p.parse_args(argv)
    if a.n < 1:
        raise ValueError(f"--n must be >= 1; got {a.n}")
    parse_ratio(a.ratio)
    stats = Stats()
    vertices = None if a.mesh is None else np.asarray(bio.read_mesh(a.mesh).vertices)
    cutouts = cutouts_from_scenes(a.scenes, mask=a.mask, max_cutouts=a.max_cutouts, vertices=vertices, stats=stats)
    if a.size is None:
        size = tuple(int(x) for x in cutouts[0].source["frame_size"])
    else:
        size = (int(a.size[0]), int(a.size[1]))
    cfg = DRConfig(size=size, p_occluder=0.0 if a.no_occluders else DRConfig.p_occluder)
    bg = BackgroundPool(background_source(a.backgrounds, size, seed=a.seed, stats=stats))
    write_composite_scene(a.out, cutouts, bg, a.n, seed=a.seed, config=cfg, overwrite=a.overwrite, stats=stats)
    idx = write_dataset_index(Path(a.out) / "dataset.json", a.scenes, [a.out], ratio=a.ratio, seed=a.seed,
                              overwrite=a.overwrite)
    print(f"wrote {a.n} composites ({size[0]}x{size[1]}) from {len(cutouts)} cut-outs to {a.out}")
    print(f"dataset index: {idx}")
    print("counters: " + ", ".join(f"{k}={v}" for k, v in sorted(stats.items())))
    return 0
