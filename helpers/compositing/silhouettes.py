"""Cut-outs from silhouette masks, beyond the paper's hull of the projected model vertices: the exact visible
silhouette (``mask="visib"``), and the hull of a silhouette where neither ``mask_hull/`` nor the mesh is at hand
(the same region up to rasterisation). :func:`load_silhouette_cutout` is the cut the command line makes."""

from __future__ import annotations

import cv2
import numpy as np

from .cutouts import CutOut, cut_out, hull_region, labelled_frame, read_mask

__all__ = ["silhouette_hull", "silhouette_region", "load_silhouette_cutout"]


def silhouette_hull(mask) -> np.ndarray:
    """Convex hull (H, W) bool of a silhouette mask (H, W), the paper's mask where only a silhouette is at hand;
    rasterised by ``cv2.fillConvexPoly`` (rim pixels included), as for the cut-outs the shipped networks saw."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask must be (H, W); got {m.shape}")
    out = (m > 0).astype(np.uint8)
    pts = cv2.findNonZero(out)
    if pts is not None:
        cv2.fillConvexPoly(out, cv2.convexHull(pts).reshape(-1, 2), 1, lineType=cv2.LINE_8)
    return out > 0


def silhouette_region(root, fid: int, name: str, mask: str, full, visib) -> tuple[np.ndarray, str]:
    """The pasted region (H, W) bool of frame ``fid`` and the mask it came from, given its ``mask/`` and
    ``mask_visib/`` files ``name`` (scene ``root``) read as ``full`` / ``visib`` (H, W) bool or None: ``visib`` for
    ``mask`` "visib", else the hull of ``full`` or of ``visib``. Raises FileNotFoundError when the needed one is absent.
    """
    if mask == "visib":
        if visib is None:
            raise FileNotFoundError(f"{root / 'mask_visib' / name} does not exist (needed for mask='visib')")
        return visib, "mask_visib"
    if full is not None:
        return silhouette_hull(full), "mask"
    if visib is not None:
        return silhouette_hull(visib), "mask_visib"
    raise FileNotFoundError(f"{root}: frame {fid} has no mask_hull/, mask/ or mask_visib/ {name}")


def load_silhouette_cutout(scene, fid: int, mask: str = "hull", inst: int = 0, vertices=None) -> CutOut:
    """Cut the object (instance ``inst``) out of frame ``fid`` of a labelled scene (a BopScene or its path), with
    its silhouette masks where the scene has them.

    ``mask`` "hull" (the paper): the paper's hull (:func:`.cutouts.hull_region`: ``mask_hull/``, else ``vertices``
    (V, 3) m projected with scene_gt.json), else the hull of ``mask/`` or of ``mask_visib/``; "visib": the exact
    ``mask_visib/``. The outline is the hull of ``mask/`` where present, and ``visib`` the cropped ``mask_visib/``.
    Raises FileNotFoundError when the needed masks are absent and ValueError when the mask is empty or the frame
    has no keypoint labels.
    """
    fid = int(fid)
    if mask not in ("hull", "visib"):
        raise ValueError(f"mask must be 'hull' or 'visib'; got {mask!r}")
    scene = labelled_frame(scene, fid, inst)
    name = f"{fid:06d}_{inst:06d}.png"
    full, visib = (read_mask(scene.root / sub / name) for sub in ("mask", "mask_visib"))
    rgb = scene.rgb(fid)
    alpha, hull_from = hull_region(scene, fid, inst, vertices, rgb.shape[1::-1]) if mask == "hull" else (None, "")
    if alpha is None:
        alpha, hull_from = silhouette_region(scene.root, fid, name, mask, full, visib)
    return cut_out(scene, fid, inst, rgb, alpha, hull_from, mask=mask, full=full, visib=visib)
