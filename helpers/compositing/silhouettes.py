"""Cut-out regions from silhouette masks, beyond the paper's hull of the projected model vertices: the exact
visible silhouette (``mask="visib"``), and the hull of a silhouette where neither ``mask_hull/`` nor the mesh is at
hand (the same region up to rasterisation)."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["silhouette_hull", "silhouette_region"]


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
