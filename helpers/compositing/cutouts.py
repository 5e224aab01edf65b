"""The object cut out of a labelled frame (Section III-C) inside the paper's convex-hull mask: the paper crops "the
image inside a convex hull of the projected model vertices". The labelling stage writes that hull as ``mask_hull/``;
where it is absent, :func:`load_cutout` projects the model vertices with the frame's pose label."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core import io
from ..core.geometry import project_points, transform_points
from ..core.masks import hull_mask, mask_bbox

__all__ = ["CutOut", "load_cutout", "labelled_frame", "hull_region", "cut_out", "read_mask"]

# margin (px) of a crop around its mask's box, so bilinear warps sample real pixels at the rim
_PAD = 2


@dataclass
class CutOut:
    """The object cut out of one labelled frame.

    ``rgb`` (h, w, 3) uint8 the frame inside the padded box of the mask; ``alpha`` (h, w) uint8 0/255 the pasted
    region (the paper's hull, or the exact visible silhouette); ``visib`` (h, w) bool the exact visible silhouette
    where known; ``keypoints`` (K, 3) u, v, visible in *source frame* pixels; ``outline`` (M, 2) the convex hull
    of the full object in source frame pixels (for ``bbox_obj``); ``origin`` (2,) the crop's top-left pixel;
    ``K`` (3, 3) the source frame's camera matrix.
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


def read_mask(path: Path) -> np.ndarray | None:
    """A mask file as (H, W) bool (grey > 127), or None when the file is absent."""
    return io.read_image(path, color=False) > 127 if path.is_file() else None


def labelled_frame(scene, fid: int, inst: int = 0) -> io.BopScene:
    """The scene (a BopScene or its path) of frame ``fid``; ValueError unless it has labels for instance ``inst``."""
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    if scene.kpts is None:
        raise ValueError(f"{scene.root} is not a labelled scene: scene_kpts.json is absent")
    if fid not in scene.kpts or len(scene.kpts[fid]) <= inst:
        raise ValueError(f"{scene.root}: frame {fid} has no keypoint labels for instance {inst}")
    return scene


def hull_region(scene: io.BopScene, fid: int, inst: int, vertices, size) -> tuple[np.ndarray | None, str]:
    """The paper's hull (H, W) bool of instance ``inst`` in frame ``fid``, images of ``size`` = (W, H), and where
    it came from: ``mask_hull/`` ("mask_hull", written by the labelling stage), else the hull of the model
    ``vertices`` (V, 3) m projected with the frame's pose in ``scene_gt.json`` ("vertices"); (None, "") when
    neither is at hand."""
    hull = read_mask(scene.root / "mask_hull" / f"{fid:06d}_{inst:06d}.png")
    if hull is not None:
        return hull, "mask_hull"
    if vertices is None or scene.gt is None or len(scene.gt.get(fid, ())) <= inst:
        return None, ""
    cam = scene.cameras[fid]
    P = transform_points(scene.gt[fid][inst].T_cam_obj, np.asarray(vertices, dtype=np.float64))
    P = P[P[:, 2] > 1e-6]  # vertices behind the camera project nowhere
    uv = project_points(P, cam.K, cam.dist) if len(P) else np.zeros((0, 2))
    return hull_mask(uv, size), "vertices"


def cut_out(scene: io.BopScene, fid: int, inst: int, rgb: np.ndarray, alpha: np.ndarray, hull_from: str,
            mask: str = "hull", full=None, visib=None) -> CutOut:
    """Crop frame ``fid`` (its image ``rgb`` (H, W, 3) uint8) to the box, padded by 2 px, of ``alpha`` (H, W) bool,
    the region to paste (ValueError if empty or not the image's size), with its labels and camera matrix.

    ``hull_from`` and ``mask`` (kept in ``source``) name where ``alpha`` came from. The outline is the convex hull
    of the silhouette ``full`` (H, W) bool where given, else of ``visib`` (H, W) bool (kept cropped), else of ``alpha``.
    """
    H, W = rgb.shape[:2]
    if not alpha.any():
        raise ValueError(f"{scene.root}: frame {fid} has an empty {hull_from} mask")
    if alpha.shape != (H, W):
        raise ValueError(f"{scene.root}: frame {fid} mask is {alpha.shape[::-1]} but the image is {W}x{H}")
    x, y, w, h = mask_bbox(alpha)
    x0, y0 = max(0, x - _PAD), max(0, y - _PAD)
    crop = (slice(y0, min(H, y + h + _PAD)), slice(x0, min(W, x + w + _PAD)))
    pts = cv2.findNonZero(next(m for m in (full, visib, alpha) if m is not None).astype(np.uint8))
    outline = np.zeros((0, 2)) if pts is None else cv2.convexHull(pts).reshape(-1, 2).astype(np.float64)
    kp_row = scene.kpts[fid][inst]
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


def load_cutout(scene, fid: int, inst: int = 0, vertices=None) -> CutOut:
    """Cut the object (instance ``inst``) out of frame ``fid`` of a labelled scene (a BopScene or its path) along
    the paper's hull (:func:`hull_region`). Raises ValueError when the frame has no keypoint labels or the hull is
    empty, and FileNotFoundError when there is neither ``mask_hull/`` nor ``vertices`` (V, 3) m with a pose.
    """
    fid = int(fid)
    scene = labelled_frame(scene, fid, inst)
    rgb = scene.rgb(fid)
    alpha, hull_from = hull_region(scene, fid, inst, vertices, rgb.shape[1::-1])
    if alpha is None:
        raise FileNotFoundError(f"{scene.root}: frame {fid} has no mask_hull/ {fid:06d}_{inst:06d}.png, and no "
                                "model vertices with a scene_gt.json pose to project")
    return cut_out(scene, fid, inst, rgb, alpha, hull_from)
