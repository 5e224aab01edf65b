"""What a composite gets beyond the paper's hard paste: occluders (random polygons or other cut-outs, so the network
also learns objects seen in part), a feathered object edge, blur and sensor noise; and :class:`EffectsCompositor`,
the paper's compositor with them and with a :class:`.background_sources.BackgroundPool` (the composites the
command line writes and the shipped networks saw).

Only the occluders move a label, ``mask_visib`` and the keypoints' visibility (one that would hide too much of the
object is not drawn); the keypoints, boxes and full masks of a composite are those of the hard paste.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from .background_sources import BackgroundPool
from .compositor import Composite, Compositor, DRConfig, color_matrix
from .cutouts import CutOut

__all__ = ["EffectsConfig", "EffectsCompositor", "draw_occluders", "feathered_paste", "blur", "noise_tile",
           "add_noise", "sensor_effects"]


@dataclass(frozen=True)
class EffectsConfig(DRConfig):
    """The paper's :class:`.compositor.DRConfig` plus the effects (sizes in px; probabilities in [0, 1]).

    Occluders: how often (``p_occluder``), how many (1 to ``max_occluders``), their size as a fraction of the
    object's (``occluder_size``), how often one is another cut-out (``p_occluder_cutout``) and the fraction of the
    object that must stay visible (``min_visible``). A feathered edge (``p_edge_blend``, Gaussian ``edge_sigma``),
    blur (``p_blur``, ``blur_sigma``) and sensor noise (``p_noise``, ``noise_sigma`` grey levels).
    """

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


def draw_occluders(comp, canvas: np.ndarray, roi, mask: np.ndarray, k: int, scale: float,
                   rng: np.random.Generator) -> tuple[np.ndarray, list[dict]]:
    """Draw occluders on ``canvas`` (H, W, 3) uint8 over cut-out ``k`` of the Compositor ``comp``, pasted at
    ``scale`` in ``roi`` = (x0, y0, x1, y1) with ``mask`` (y1-y0, x1-x0) uint8 0/255.

    ``comp.config`` (EffectsConfig) gives how many (``p_occluder``, ``max_occluders``), their size as a fraction of the
    object's (``occluder_size``), how often one is another cut-out (``p_occluder_cutout``) and the fraction of the
    object that must stay visible (``min_visible``). Each is centred on a pixel of the object. Returns the
    occluded part of the ROI (uint8 0/255) and a record per occluder drawn.
    """
    cfg = comp.config
    x0, y0, x1, y1 = roi
    obj = mask > 0
    occ = np.zeros_like(mask)
    records = []
    n_occ = 1 + int(rng.uniform(0, cfg.max_occluders)) if rng.random() < cfg.p_occluder else 0
    n_obj = max(1, int(np.count_nonzero(mask)))
    obj_size = comp.cutouts[k].size * scale
    for _ in range(n_occ):
        r = rng.uniform(*cfg.occluder_size) * obj_size
        for _ in range(32):  # rejection-sample a pixel of the object in the box of the ROI
            cx, cy = x0 + int(rng.uniform(0, x1 - x0)), y0 + int(rng.uniform(0, y1 - y0))
            if mask[cy - y0, cx - x0]:
                break
        new = np.zeros_like(mask)
        if len(comp.cutouts) > 1 and rng.random() < cfg.p_occluder_cutout:
            k2 = int(rng.uniform(0, len(comp.cutouts) - 1))
            k2 += k2 >= k  # any cut-out but the object's own
            A2, _ = comp.draw_affine(k2, rng, size_px=2 * r)
            A2[:, 2] += np.array([cx, cy]) - (A2[:, :2] @ comp.cutouts[k2].center + A2[:, 2])
            got = comp.warp(k2, A2, 0)
            if got is None:
                continue
            (u0, v0, u1, v1), rgb2, m2 = got
            ix0, iy0, ix1, iy1 = max(u0, x0), max(v0, y0), min(u1, x1), min(v1, y1)
            if ix1 > ix0 and iy1 > iy0:
                new[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0] = m2[iy0 - v0:iy1 - v0, ix0 - u0:ix1 - u0]
            if np.count_nonzero(obj & ~((occ | new) > 0)) < cfg.min_visible * n_obj:
                continue
            cv2.copyTo(rgb2, m2, canvas[v0:v1, u0:u1])
            src = comp.cutouts[k2].source
            records.append({"kind": "cutout", "scene": src.get("scene"), "frame": src.get("frame")})
        else:
            nv = 3 + int(rng.uniform(0, 5))
            ang = np.sort(rng.uniform(0, 2 * np.pi, nv))
            rad = r * rng.uniform(0.5, 1.0, nv)
            pts = np.round(np.c_[cx + rad * np.cos(ang), cy + rad * np.sin(ang)]).astype(np.int32)
            cv2.fillPoly(new, [pts], 255, cv2.LINE_8, 0, (-x0, -y0))
            if np.count_nonzero(obj & ~((occ | new) > 0)) < cfg.min_visible * n_obj:
                continue
            color = tuple(int(c) for c in rng.integers(0, 256, 3))
            cv2.fillPoly(canvas, [pts], color, cv2.LINE_8)
            records.append({"kind": "shape", "vertices": nv})
        occ |= new
    return occ, records


def _odd_kernel(sigma: float) -> int:
    """Gaussian kernel width covering +-2 sigma: the rest of the Gaussian changes nothing in uint8."""
    return 2 * int(math.ceil(2 * sigma)) + 1


def feathered_paste(view: np.ndarray, rgb: np.ndarray, mask: np.ndarray, sigma: float) -> None:
    """Blend ``rgb`` (h, w, 3) uint8 over ``view`` (h, w, 3) uint8, in place, through the hard ``mask`` (h, w) uint8
    0/255 blurred by a Gaussian of ``sigma`` px; at least half opaque inside the mask, so the label stays the mask.
    ``sigma`` 0: the hard paste of the mask.
    """
    if sigma <= 0:
        cv2.copyTo(rgb, mask, view)
        return
    k = _odd_kernel(sigma)
    a = cv2.max(cv2.GaussianBlur(mask, (k, k), sigma), cv2.min(mask, 128))
    a3 = cv2.merge((a, a, a))
    fg = cv2.multiply(rgb, a3, scale=1 / 255)
    bg = cv2.multiply(view, cv2.bitwise_not(a3), scale=1 / 255)
    cv2.add(fg, bg, dst=view)


def blur(img: np.ndarray, sigma: float) -> None:
    """Gaussian blur of ``sigma`` px of an image (H, W, 3) uint8, in place (a defocused or moving camera)."""
    k = _odd_kernel(sigma)
    cv2.GaussianBlur(img, (k, k), sigma, dst=img)


#: Margin (px) of the noise tile around the image: a composite crops it at a random offset in [0, NOISE_MARGIN].
NOISE_MARGIN = 64


def noise_tile(seed: int, size) -> np.ndarray:
    """Gaussian noise (H + 64, W + 64, 3) uint8 centred at 128 (sigma 32) for images of ``size`` = (W, H), drawn
    once per compositor and cropped at a random offset per image: no large random draw per composite."""
    W, H = int(size[0]), int(size[1])
    rng = np.random.default_rng([int(seed), 109])
    return np.clip(rng.normal(128, 32, (H + NOISE_MARGIN, W + NOISE_MARGIN, 3)), 0, 255).astype(np.uint8)


def add_noise(img: np.ndarray, tile: np.ndarray, sigma: float, offset) -> np.ndarray:
    """``img`` (H, W, 3) uint8 plus zero-mean noise of ``sigma`` (grey levels) cut from ``tile`` at ``offset``
    = (x, y) (see :func:`noise_tile`), saturated to 0-255."""
    H, W = img.shape[:2]
    x, y = int(offset[0]), int(offset[1])
    g = sigma / 32.0
    return cv2.addWeighted(img, 1.0, tile[y:y + H, x:x + W], g, -128.0 * g)


def sensor_effects(img: np.ndarray, cfg, tile: np.ndarray, rng: np.random.Generator):
    """Blur (probability ``cfg.p_blur``) then noise (``cfg.p_noise``) of ``img`` (H, W, 3) uint8, sigmas drawn
    from ``cfg.blur_sigma`` / ``cfg.noise_sigma`` (0 when not applied). Returns (image, blur_sigma, noise_sigma)."""
    blur_sigma = rng.uniform(*cfg.blur_sigma) if rng.random() < cfg.p_blur else 0.0
    if blur_sigma > 0:
        blur(img, blur_sigma)
    noise_sigma = rng.uniform(*cfg.noise_sigma) if rng.random() < cfg.p_noise else 0.0
    if noise_sigma > 0:
        ny, nx = int(rng.uniform(0, NOISE_MARGIN + 1)), int(rng.uniform(0, NOISE_MARGIN + 1))
        img = add_noise(img, tile, noise_sigma, (nx, ny))
    return img, blur_sigma, noise_sigma


class EffectsCompositor(Compositor):
    """The paper's :class:`.compositor.Compositor` with the effects of an :class:`EffectsConfig`: composite ``i``
    draws its background from a :class:`.background_sources.BackgroundPool` (``backgrounds`` is one, or a stream it
    is made from), so it depends on ``seed`` and ``i`` only, whatever N; then a feathered or hard paste, occluders,
    blur and noise. ``stats`` as the paper's.
    """

    def __init__(self, cutouts: Sequence[CutOut], backgrounds, config: EffectsConfig = EffectsConfig(),
                 seed: int = 0, stats: Counter | None = None):
        if not isinstance(config, EffectsConfig):
            raise ValueError(f"config must be an EffectsConfig (the effects' parameters); got {type(config).__name__}")
        pool = backgrounds if isinstance(backgrounds, BackgroundPool) else None
        super().__init__(cutouts, backgrounds if pool is None else pool.stream, config, seed, stats)
        self.pool = BackgroundPool(self.backgrounds) if pool is None else pool
        self.noise = noise_tile(self.seed, config.size)

    def __call__(self, i: int) -> Composite:
        """Composite ``i``: background, paste, occluders, effects and labels."""
        cfg = self.config
        rng = np.random.default_rng([self.seed, int(i)])
        canvas, bg_rec = self.background(*self.pool.draw(int(i), rng), rng)
        k = int(rng.uniform(0, len(self.cutouts)))
        edge = rng.random() < cfg.p_edge_blend
        obj_jitter = cfg.obj_jitter.sample(rng)
        A, rec, roi, rgb, m = self.draw_paste(k, rng, color_matrix(**obj_jitter), pad=4 if edge else 0)
        x0, y0, x1, y1 = roi
        edge_sigma = rng.uniform(*cfg.edge_sigma) if edge else 0.0
        feathered_paste(canvas[y0:y1, x0:x1], rgb, m, edge_sigma)  # sigma 0: the paper's hard paste
        occ, occ_rec = draw_occluders(self, canvas, roi, m, k, rec["scale"], rng)
        canvas, blur_sigma, noise_sigma = sensor_effects(canvas, cfg, self.noise, rng)  # they move no label
        c = self.labelled(i, canvas, k, A, rec, roi, m, seen=m > occ)
        c.record.update({**bg_rec, "obj_jitter": obj_jitter, "edge_blend_sigma": edge_sigma, "occluders": occ_rec,
                         "blur_sigma": blur_sigma, "noise_sigma": noise_sigma})
        return c
