"""The object cut out of labelled frames (Section III-C): the paper's convex-hull mask, or the exact silhouette.

The paper segments the object "by projecting the 3D object model on the 2D image and then cropping the image
inside a convex hull of the projected model vertices". The labelling stage writes that hull as ``mask_hull/``;
where it is absent, the hull comes from the model vertices projected with the frame's pose label, or from the
full silhouette ``mask/``, the same region up to rasterisation.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core import io
from ..core.geometry import project_points, transform_points
from ..core.masks import hull_mask, mask_bbox

__all__ = ["CutOut", "silhouette_hull", "load_cutout", "cutouts_from_scenes"]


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


def silhouette_hull(mask) -> np.ndarray:
    """Convex hull (H, W) bool of a silhouette mask (H, W): the paper's mask where only a silhouette is at hand.

    Rasterised with ``cv2.fillConvexPoly`` (rim pixels included), so the twin's scenes, which have no
    ``mask_hull/``, give the cut-outs the shipped networks were trained on.
    """
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask must be (H, W); got {m.shape}")
    m8 = (m > 0).astype(np.uint8)
    out = np.zeros_like(m8)
    pts = cv2.findNonZero(m8)
    if pts is None:
        return out.astype(bool)
    cv2.fillConvexPoly(out, cv2.convexHull(pts).reshape(-1, 2), 1, lineType=cv2.LINE_8)
    return (out > 0) | (m8 > 0)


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
    scene : helpers.core.io.BopScene or path of a labelled BOP scene (rgb/, scene_kpts.json, masks).
    mask : "hull" (the paper: convex hull of the projected model; from ``mask_hull/`` if present, else from
        ``vertices`` projected with scene_gt.json and the camera, else the hull of ``mask/`` (full silhouette)
        or of ``mask_visib/``) or "visib" (the exact visible silhouette ``mask_visib/``).
    vertices : (V, 3) model vertices in metres, optional: used for the hull when ``mask_hull/`` is absent.
    pad : margin (px) of the crop around the mask's box.

    Raises FileNotFoundError when the frame's needed masks are absent and ValueError when the mask is empty or
    the frame has no keypoint labels.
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
    full = _read_mask(scene.root / "mask" / name)
    visib = _read_mask(scene.root / "mask_visib" / name)
    if mask == "visib":
        if visib is None:
            raise FileNotFoundError(f"{scene.root / 'mask_visib' / name} does not exist (needed for mask='visib')")
        alpha, hull_from = visib, "mask_visib"
    else:
        hull_file = _read_mask(scene.root / "mask_hull" / name)
        if hull_file is not None:  # written by the labelling stage
            alpha, hull_from = hull_file, "mask_hull"
        elif vertices is not None and scene.gt is not None and fid in scene.gt and len(scene.gt[fid]) > inst:
            cam = scene.cameras[fid]
            P = transform_points(scene.gt[fid][inst].T_cam_obj, np.asarray(vertices, dtype=np.float64))
            P = P[P[:, 2] > 1e-6]  # vertices behind the camera project nowhere
            some = full if full is not None else visib
            h, w = some.shape if some is not None else scene.rgb(fid).shape[:2]
            uv = project_points(P, cam.K, cam.dist) if len(P) else np.zeros((0, 2))
            alpha, hull_from = hull_mask(uv, (w, h)), "vertices"
        elif full is not None:
            alpha, hull_from = silhouette_hull(full), "mask"
        elif visib is not None:
            alpha, hull_from = silhouette_hull(visib), "mask_visib"
        else:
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


def cutouts_from_scenes(
    scenes: Iterable,
    mask: str = "hull",
    max_cutouts: int | None = 400,
    min_pixels: int = 64,
    vertices=None,
    stats: Counter | None = None,
    skip_truncated: bool = True,
) -> list[CutOut]:
    """Cut-outs from every labelled frame of ``scenes`` (paths or BopScene), evenly thinned to ``max_cutouts``.

    Frames whose mask is missing or empty, or smaller than ``min_pixels``, are skipped and counted in ``stats``
    (a Counter; keys ``missing_mask``, ``empty_mask``, ``small_mask``, ``no_labels``), and with
    ``skip_truncated`` those whose cut-out touches the frame's border (``truncated``): pasted elsewhere, the
    frame's straight edge would cut the object. Raises ValueError when no frame of any scene gives a cut-out.
    Cut-outs are small crops, but all of them are held in memory: ``max_cutouts`` bounds that.
    """
    stats = Counter() if stats is None else stats
    pairs = []
    opened = []
    for s in scenes:
        sc = s if isinstance(s, io.BopScene) else io.BopScene(s)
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
            stats["no_labels"] += 1
            continue
        try:
            co = load_cutout(sc, fid, mask=mask, vertices=vertices)
        except FileNotFoundError:
            stats["missing_mask"] += 1
            continue
        except ValueError as e:
            if "empty" not in str(e):
                raise
            stats["empty_mask"] += 1
            continue
        if int(np.count_nonzero(co.alpha)) < min_pixels:
            stats["small_mask"] += 1
            continue
        if skip_truncated and _touches_border(co):
            stats["truncated"] += 1
            continue
        out.append(co)
    if not out:
        roots = ", ".join(str(s.root) for s in opened)
        raise ValueError(f"no usable cut-out in {roots or 'the given scenes'} (skipped: {dict(stats)})")
    stats["cutouts"] = len(out)
    return out
