"""The object cut out of a labelled frame (Section III-C) inside the paper's convex-hull mask.

The paper crops "the image inside a convex hull of the projected model vertices". The labelling stage writes that
hull as ``mask_hull/``; where it is absent, the hull comes from the model vertices projected with the frame's pose
label, or from the silhouette masks (:mod:`.silhouettes`). Cut-outs of whole scenes: :mod:`.cutout_selection`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core import io
from ..core.geometry import project_points, transform_points
from ..core.masks import hull_mask, mask_bbox
from .silhouettes import silhouette_region

__all__ = ["CutOut", "load_cutout"]

# margin (px) of a crop around its mask's box, so bilinear warps sample real pixels at the rim
_PAD = 2


@dataclass
class CutOut:
    """The object cut out of one labelled frame.

    ``rgb`` (h, w, 3) uint8 the frame inside the padded box of the mask; ``alpha`` (h, w) uint8 0/255 the pasted
    region (the paper's hull, or the exact visible silhouette); ``visib`` (h, w) bool the exact visible silhouette
    where known; ``keypoints`` (K, 3) u, v, visible in *source frame* pixels; ``outline`` (M, 2) the convex hull
    of the full object in source frame pixels (for ``bbox_obj``); ``origin`` (2,) the crop's top-left pixel.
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
        return float(max(mask_bbox(self.alpha)[2:]))


def _read_mask(path: Path) -> np.ndarray | None:
    return io.read_image(path, color=False) > 127 if path.is_file() else None


def load_cutout(scene, fid: int, mask: str = "hull", inst: int = 0, vertices=None) -> CutOut:
    """Cut the object (instance ``inst``) out of frame ``fid`` of a labelled scene (a BopScene or its path).

    ``mask`` "hull" (the paper): from ``mask_hull/`` if present, else the hull of ``vertices`` (V, 3) m projected
    with scene_gt.json, else (:mod:`.silhouettes`) the hull of ``mask/`` or of ``mask_visib/``; "visib": the
    exact ``mask_visib/``. Raises FileNotFoundError when the needed masks are absent and ValueError when the mask
    is empty or the frame has no keypoint labels.
    """
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    fid = int(fid)
    if mask not in ("hull", "visib"):
        raise ValueError(f"mask must be 'hull' or 'visib'; got {mask!r}")
    if scene.kpts is None:
        raise ValueError(f"{scene.root} is not a labelled scene: scene_kpts.json is absent")
    if fid not in scene.kpts or len(scene.kpts[fid]) <= inst:
        raise ValueError(f"{scene.root}: frame {fid} has no keypoint labels for instance {inst}")
    kp_row = scene.kpts[fid][inst]
    name = f"{fid:06d}_{inst:06d}.png"
    full, visib = (_read_mask(scene.root / sub / name) for sub in ("mask", "mask_visib"))
    hull_file = _read_mask(scene.root / "mask_hull" / name) if mask == "hull" else None
    rgb = scene.rgb(fid)
    H, W = rgb.shape[:2]
    if hull_file is not None:  # written by the labelling stage
        alpha, hull_from = hull_file, "mask_hull"
    elif mask == "hull" and vertices is not None and scene.gt is not None and len(scene.gt.get(fid, ())) > inst:
        cam = scene.cameras[fid]
        P = transform_points(scene.gt[fid][inst].T_cam_obj, np.asarray(vertices, dtype=np.float64))
        P = P[P[:, 2] > 1e-6]  # vertices behind the camera project nowhere
        uv = project_points(P, cam.K, cam.dist) if len(P) else np.zeros((0, 2))
        alpha, hull_from = hull_mask(uv, (W, H)), "vertices"
    else:
        alpha, hull_from = silhouette_region(scene.root, fid, name, mask, full, visib)
    if not alpha.any():
        raise ValueError(f"{scene.root}: frame {fid} has an empty {hull_from} mask")
    if alpha.shape != (H, W):
        raise ValueError(f"{scene.root}: frame {fid} mask is {alpha.shape[::-1]} but the image is {W}x{H}")
    x, y, w, h = mask_bbox(alpha)
    x0, y0 = max(0, x - _PAD), max(0, y - _PAD)
    crop = (slice(y0, min(H, y + h + _PAD)), slice(x0, min(W, x + w + _PAD)))
    pts = cv2.findNonZero(next(m for m in (full, visib, alpha) if m is not None).astype(np.uint8))
    outline = np.zeros((0, 2)) if pts is None else cv2.convexHull(pts).reshape(-1, 2).astype(np.float64)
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
