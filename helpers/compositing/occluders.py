"""Occluders over the pasted object, beyond the paper: random polygons or other cut-outs, so the network also
learns objects seen in part. An occluder that would hide too much of the object is not drawn."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["draw_occluders"]


def draw_occluders(comp, canvas: np.ndarray, roi, mask: np.ndarray, k: int, scale: float,
                   rng: np.random.Generator) -> tuple[np.ndarray, list[dict]]:
    """Draw occluders on ``canvas`` (H, W, 3) uint8 over cut-out ``k`` of the Compositor ``comp``, pasted at
    ``scale`` in ``roi`` = (x0, y0, x1, y1) with ``mask`` (y1-y0, x1-x0) uint8 0/255.

    ``comp.config`` (DRConfig) gives how many (``p_occluder``, ``max_occluders``), their size as a fraction of the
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
