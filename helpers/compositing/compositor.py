"""Domain randomization (Section III-C): paste cut-outs on backgrounds "at varying orientations and color
intensities", with the labels carried along exactly.

One 2x3 similarity (:func:`paste_affine`) drives both ``cv2.warpAffine`` and :func:`transform_keypoints`, pixel
centres at integers in both. A pasted pixel is one where the warped alpha is at least 50 %, in image and mask
alike; boxes are ``[x, y, w, h]`` over a mask's pixels. Integer draws are ``int(rng.uniform(0, n))``, one double
each like every real draw, so a seed gives the composites the shipped networks saw (with :mod:`.effects`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..core.masks import mask_bbox
from .cutouts import CutOut

__all__ = ["paste_affine", "transform_keypoints", "ColorJitter", "color_matrix", "apply_color", "DRConfig",
           "Composite", "Compositor"]

_ALPHA_THRESHOLD = 127  # a pixel is pasted where the warped alpha is at least half


def paste_affine(angle_deg: float, scale: float, center_src, center_dst, flip: bool = False) -> np.ndarray:
    """The 2x3 similarity of a paste: rotate by ``angle_deg`` and scale by ``scale`` about ``center_src``, then
    move ``center_src`` to ``center_dst`` (both (2,) px). ``flip`` mirrors left-right about ``center_src`` first.

    Angles follow ``cv2.getRotationMatrix2D``: positive turns the image counter-clockwise as displayed (v down).
    ``uv_dst = A[:, :2] @ uv_src + A[:, 2]``.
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


@dataclass(frozen=True)
class ColorJitter:
    """Ranges of a color jitter: hue rotation (deg, +-), saturation, brightness and contrast factors (lo, hi)."""

    hue_deg: float = 8.0
    saturation: tuple[float, float] = (0.7, 1.3)
    brightness: tuple[float, float] = (0.7, 1.3)
    contrast: tuple[float, float] = (0.7, 1.3)

    def sample(self, rng: np.random.Generator) -> dict:
        """One draw: the keyword arguments of :func:`color_matrix`."""
        return {"hue_deg": rng.uniform(-self.hue_deg, self.hue_deg), "saturation": rng.uniform(*self.saturation),
                "brightness": rng.uniform(*self.brightness), "contrast": rng.uniform(*self.contrast)}


_LUMA = (0.299, 0.587, 0.114)


def color_matrix(hue_deg: float = 0.0, saturation: float = 1.0, brightness: float = 1.0, contrast: float = 1.0):
    """3x4 matrix ``M`` with ``rgb_out = M[:, :3] @ rgb + M[:, 3]`` (0-255 scale) applying, in order: a hue
    rotation about the grey axis, a saturation change about the luma, a contrast change about mid-grey (128) and
    a brightness gain.
    """
    # Rodrigues rotation about the grey axis k = (1, 1, 1) / sqrt(3): R = c I + s [k]x + (1 - c) k k^T. It keeps
    # grey, so R @ S = sat R + (1 - sat) 1 luma^T for S = sat I + (1 - sat) 1 luma^T.
    th = math.radians(hue_deg)
    c, s = math.cos(th), math.sin(th) / math.sqrt(3.0)
    d, o = c + (1 - c) / 3.0, (1 - c) / 3.0
    R = ((d, o - s, o + s), (o + s, d, o - s), (o - s, o + s, d))
    g, sat = brightness * contrast, saturation
    off = brightness * 128.0 * (1 - contrast)
    return np.array([[g * (sat * R[i][j] + (1 - sat) * _LUMA[j]) for j in range(3)] + [off] for i in range(3)])


def apply_color(img: np.ndarray, M) -> np.ndarray:
    """Apply a 3x4 color matrix (from :func:`color_matrix`) to an RGB uint8 image, saturating to 0-255."""
    img = np.asarray(img)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"img must be RGB uint8 (H, W, 3); got {img.dtype} {img.shape}")
    return cv2.transform(img, np.asarray(M, dtype=np.float32))


@dataclass(frozen=True)
class DRConfig:
    """Parameters of the paper's randomization (sizes in px; probabilities in [0, 1]).

    ``size`` (W, H) of the output. ``scale_mode`` "canvas": the object's longer side becomes ``size_range``
    times the canvas's shorter side; "source": scaled by ``scale_range``. A cut-out whose rotated box would not
    fit the canvas is scaled down to fit. At most ``max_outside`` of the rotated box may leave the canvas.
    ``flip_perm``: keypoint permutation of a mirror image; no flips without it (a mirrored object is not the
    object unless its keypoints map onto each other). ``obj_jitter`` / ``bg_jitter``: the color intensities.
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


@dataclass
class Composite:
    """One composite image with exact labels: ``rgb`` (H, W, 3) uint8; ``keypoints`` (K, 3) u, v, visible in
    composite pixels; ``mask`` / ``mask_visib`` (H, W) bool the pasted object and the part of it left visible;
    ``affine`` (2, 3) source-frame pixels -> composite pixels; ``bbox_obj`` the box of the whole transformed
    object (it may reach past the border); ``record`` the drawn parameters (JSON-able).
    """

    rgb: np.ndarray
    keypoints: np.ndarray
    obj_id: int
    mask: np.ndarray
    mask_visib: np.ndarray
    affine: np.ndarray
    bbox_obj: list[int]
    record: dict

    @property
    def bbox_visib(self) -> list[int]:
        """Box ``[x, y, w, h]`` of the visible pasted mask; ``[-1, -1, -1, -1]`` when all of it is occluded."""
        return mask_bbox(self.mask_visib)

    def gt_info(self) -> dict:
        """The BOP ``scene_gt_info.json`` row of this composite."""
        n_all, n_vis = int(np.count_nonzero(self.mask)), int(np.count_nonzero(self.mask_visib))
        return {"bbox_obj": self.bbox_obj, "bbox_visib": self.bbox_visib, "px_count_all": n_all,
                "px_count_valid": n_all, "px_count_visib": n_vis, "visib_fract": float(n_vis / n_all) if n_all else 0.0}


class Compositor:
    """The paper's composites ``comp(i)`` for i = 0, 1, 2, ... (in order): composite ``i`` draws from
    ``np.random.default_rng([seed, i])`` and is pasted on the next image of ``backgrounds``, a stream of (name,
    RGB uint8 image covering ``config.size``) such as :func:`.backgrounds.folder_backgrounds`. ``stats`` counts
    adjusted draws (``scale_clamped``, ``empty_paste_redrawn``).
    """

    def __init__(self, cutouts: Sequence[CutOut], backgrounds, config: DRConfig = DRConfig(), seed: int = 0,
                 stats: Counter | None = None):
        if not cutouts:
            raise ValueError("cutouts is empty: nothing to paste")
        self.cutouts = list(cutouts)
        self.backgrounds = iter(backgrounds)
        self.config = config
        self.seed = int(seed)
        self.stats = Counter() if stats is None else stats
        if config.flip_perm is not None:
            perm, nk = np.asarray(config.flip_perm, dtype=int), {len(c.keypoints) for c in self.cutouts}
            if nk != {len(perm)} or sorted(perm.tolist()) != list(range(len(perm))):
                raise ValueError(f"flip_perm must be a permutation of the {sorted(nk)} keypoints; got {perm.tolist()}")
        # RGBA copies: one warp moves color and alpha together
        self._rgba = [np.ascontiguousarray(np.dstack([c.rgb, c.alpha])) for c in self.cutouts]

    def draw_affine(self, k: int, rng: np.random.Generator, size_px: float | None = None) -> tuple[np.ndarray, dict]:
        """A random paste of cut-out ``k``: its affine (2x3, crop pixels -> canvas) and its record.

        ``size_px`` pins the cut-out's longer side (px), as for an occluder, whose clamping is not counted.
        """
        cfg = self.config
        W, H = (int(s) for s in cfg.size)
        co = self.cutouts[k]
        _, _, bw, bh = mask_bbox(co.alpha)
        angle = rng.uniform(*cfg.rotation_deg)
        if size_px is not None:
            s = size_px / co.size
        elif cfg.scale_mode == "canvas":
            s = rng.uniform(*cfg.size_range) * min(W, H) / co.size
        else:
            s = rng.uniform(*cfg.scale_range)
        flip = cfg.flip_perm is not None and rng.random() < cfg.p_flip
        c, si = abs(np.cos(np.deg2rad(angle))), abs(np.sin(np.deg2rad(angle)))
        ext = np.array([bw * c + bh * si, bw * si + bh * c])  # the rotated box
        fit = min(W / (s * ext[0]), H / (s * ext[1]))
        if fit < 1:
            s *= fit * 0.999
            if size_px is None:
                self.stats["scale_clamped"] += 1
        ext = ext * s
        lo = ext * (0.5 - cfg.max_outside) - 0.5
        hi = np.array([W, H]) - 0.5 - ext * (0.5 - cfg.max_outside)
        dst = np.array([rng.uniform(lo[0], max(lo[0], hi[0])), rng.uniform(lo[1], max(lo[1], hi[1]))])
        rec = {"rotation_deg": angle, "scale": float(s), "flip": bool(flip), "center": dst.tolist(),
               "scale_clamped": bool(fit < 1)}
        return paste_affine(angle, s, co.center, dst, flip=flip), rec

    def warp(self, k: int, A: np.ndarray, pad: int, M=None):
        """Warp cut-out ``k`` by ``A`` (crop -> canvas) into its canvas region only, color matrix ``M`` applied.

        Returns ((x0, y0, x1, y1), rgb (h, w, 3) uint8, mask (h, w) uint8 0/255), or None off the canvas.
        """
        W, H = (int(s) for s in self.config.size)
        h, w = self._rgba[k].shape[:2]
        q = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]]) @ A[:, :2].T + A[:, 2]
        x0 = max(0, int(np.floor(q[:, 0].min())) - pad)
        y0 = max(0, int(np.floor(q[:, 1].min())) - pad)
        x1 = min(W, int(np.ceil(q[:, 0].max())) + 1 + pad)
        y1 = min(H, int(np.ceil(q[:, 1].max())) + 1 + pad)
        if x1 <= x0 or y1 <= y0:
            return None
        A_roi = A.copy()
        A_roi[:, 2] -= (x0, y0)
        wa = cv2.warpAffine(self._rgba[k], A_roi, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
        _, m = cv2.threshold(cv2.extractChannel(wa, 3), _ALPHA_THRESHOLD, 255, cv2.THRESH_BINARY)
        rgb = cv2.cvtColor(wa, cv2.COLOR_RGBA2RGB)  # (cv2.transform of 4 channels is several times slower)
        return (x0, y0, x1, y1), (rgb if M is None else apply_color(rgb, M)), m

    def background(self, name: str, bg: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
        """The canvas (H, W, 3) uint8 cut from background ``bg`` (at least ``config.size``): a random crop,
        color-jittered, flipped left-right at random; and its record."""
        W, H = (int(s) for s in self.config.size)
        oy, ox = int(rng.uniform(0, bg.shape[0] - H + 1)), int(rng.uniform(0, bg.shape[1] - W + 1))
        bg_jitter = self.config.bg_jitter.sample(rng)
        canvas = apply_color(bg[oy:oy + H, ox:ox + W], color_matrix(**bg_jitter))
        flip = bool(rng.random() < 0.5)
        if flip:
            canvas = cv2.flip(canvas, 1)
        return canvas, {"background": name, "background_crop": [ox, oy], "background_flip": flip,
                        "bg_jitter": bg_jitter}

    def draw_paste(self, k: int, rng: np.random.Generator, M, pad: int = 0):
        """A random paste of cut-out ``k`` (:meth:`draw_affine`) warped with color matrix ``M`` (:meth:`warp`,
        ``pad`` px around its region), drawn again while it leaves no pixel on the canvas (a sliver of a cut-out
        is never labelled). Returns (A, record, roi (x0, y0, x1, y1), rgb (h, w, 3) uint8, mask (h, w) uint8 0/255).
        """
        for _ in range(8):
            A, rec = self.draw_affine(k, rng)
            got = self.warp(k, A, pad, M)
            if got is not None and cv2.countNonZero(got[2]) > 0:
                return (A, rec, *got)
            self.stats["empty_paste_redrawn"] += 1
        W, H = (int(s) for s in self.config.size)
        raise ValueError(f"cut-out {k} ({self.cutouts[k].source}) leaves no pixel on a {W}x{H} canvas in 8 draws")

    def labelled(self, i: int, canvas: np.ndarray, k: int, A: np.ndarray, rec: dict, roi, m: np.ndarray,
                 seen: np.ndarray | None = None) -> Composite:
        """Composite ``i``: ``canvas`` (H, W, 3) uint8 with cut-out ``k`` pasted by ``A`` (crop pixels -> canvas)
        in ``roi`` = (x0, y0, x1, y1) through ``m`` (y1-y0, x1-x0) uint8 0/255, and its labels. ``seen`` (same
        shape) bool: the pasted pixels left visible (default: all of them). ``rec`` gets the paste's labels."""
        co = self.cutouts[k]
        x0, y0, x1, y1 = roi
        seen = m > 0 if seen is None else seen
        # the paste's affine from source-frame pixels (crop pixels = frame pixels - origin)
        A_frame = A.copy()
        A_frame[:, 2] -= A[:, :2] @ co.origin
        kp = transform_keypoints(co.keypoints, A_frame)
        if rec["flip"]:
            kp = kp[np.asarray(self.config.flip_perm, dtype=int)]
        # visible: visible at the source and on a seen pasted pixel (the ROI lies inside the canvas)
        ui, vi = np.round(kp[:, 0]).astype(np.int64), np.round(kp[:, 1]).astype(np.int64)
        in_roi = (ui >= x0) & (ui < x1) & (vi >= y0) & (vi < y1)
        shown = np.zeros(len(kp), bool)
        shown[in_roi] = seen[vi[in_roi] - y0, ui[in_roi] - x0]
        kp[:, 2] = ((kp[:, 2] > 0) & shown).astype(np.float64)
        # bbox_obj: the whole transformed object (it may reach past the border), and at least the pasted mask
        bx, by, bw, bh = mask_bbox(m)
        lo, hi = np.array([bx + x0, by + y0]), np.array([bx + x0 + bw - 1, by + y0 + bh - 1])
        if len(co.outline):
            q = transform_keypoints(co.outline, A_frame)
            lo = np.minimum(lo, np.round(q.min(axis=0)).astype(int))
            hi = np.maximum(hi, np.round(q.max(axis=0)).astype(int))
        rec.update({"index": int(i), "source": dict(co.source), "cutout": k, "affine": A_frame.tolist()})
        H, W = canvas.shape[:2]
        full, visib = np.zeros((H, W), bool), np.zeros((H, W), bool)
        full[y0:y1, x0:x1], visib[y0:y1, x0:x1] = m > 0, seen
        bbox_obj = [int(lo[0]), int(lo[1]), int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)]
        return Composite(rgb=canvas, keypoints=kp, obj_id=co.obj_id, mask=full, mask_visib=visib, affine=A_frame,
                         bbox_obj=bbox_obj, record=rec)

    def __call__(self, i: int) -> Composite:
        """Composite ``i``: a background, the cut-out pasted hard (color-jittered, by a random similarity), labels."""
        rng = np.random.default_rng([self.seed, int(i)])
        got = next(self.backgrounds, None)
        if got is None:
            raise ValueError("the background stream ended: give an endless one (the sources here cycle)")
        canvas, bg_rec = self.background(*got, rng)
        k = int(rng.uniform(0, len(self.cutouts)))
        obj_jitter = self.config.obj_jitter.sample(rng)
        A, rec, roi, rgb, m = self.draw_paste(k, rng, color_matrix(**obj_jitter))
        x0, y0, x1, y1 = roi
        cv2.copyTo(rgb, m, canvas[y0:y1, x0:x1])
        c = self.labelled(i, canvas, k, A, rec, roi, m)
        c.record.update({**bg_rec, "obj_jitter": obj_jitter})
        return c
