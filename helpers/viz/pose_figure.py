"""The pose figure of notebook 06: each estimate as the model's projected outline on a crop around the object."""

from __future__ import annotations

import cv2
import numpy as np

from ..core.geometry import project_points, transform_points

__all__ = ["pose_outline", "draw_pose_outlines"]

#: Outline colors by method name (others cycle through matplotlib's defaults); the ground truth is drawn in each panel.
OUTLINE_COLORS = {"gt": "lime", "pnp": "deepskyblue", "horn": "magenta", "horn+icp": "orange"}


def pose_outline(T_cam_obj, model_points, K, dist=None) -> np.ndarray:
    """The convex hull (M, 2) px of the model points (N, 3, object frame) projected under ``T_cam_obj``: the
    object's silhouette outline (the paper's hull mask), closed (first point repeated); (0, 2) if none in front."""
    uv = project_points(transform_points(T_cam_obj, model_points), K, dist, behind="nan")
    uv = uv[np.isfinite(uv).all(axis=1)]
    if len(uv) < 3:
        return np.zeros((0, 2))
    hull = cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    return np.vstack([hull, hull[:1]])


def draw_pose_outlines(image, K, model_points, poses: dict, T_gt=None, dist=None, margin_px: int = 40,
                       titles: dict | None = None, size: float = 3.2):
    """One panel per estimate: the image cropped around the object, the estimate's outline over the ground truth's.

    Parameters
    ----------
    image : (H, W, 3) RGB. K, dist : its camera. model_points : (N, 3) metres, object frame (e.g. mesh vertices).
    poses : {method name: T_cam_obj (4, 4) or None (no pose: the panel says so)}, e.g. PnP, HORN, HORN+ICP.
    T_gt : (4, 4) ground truth, drawn in green in every panel (and its extent sets the crop), or None.
    titles : {method name: panel title} (default the name).

    Returns
    -------
    The matplotlib figure.
    """
    import matplotlib.pyplot as plt

    outlines = {name: None if T is None else pose_outline(T, model_points, K, dist) for name, T in poses.items()}
    gt = None if T_gt is None else pose_outline(T_gt, model_points, K, dist)
    pts = [o for o in [gt, *outlines.values()] if o is not None and len(o)]
    H, W = image.shape[:2]
    if pts:
        lo = np.clip(np.min(np.vstack(pts), axis=0) - margin_px, 0, [W - 1, H - 1])
        hi = np.clip(np.max(np.vstack(pts), axis=0) + margin_px, 0, [W - 1, H - 1])
    else:
        lo, hi = np.zeros(2), np.array([W - 1, H - 1])
    fig, axes = plt.subplots(1, max(len(poses), 1), figsize=(size * max(len(poses), 1), size), squeeze=False)
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (ax, (name, o)) in enumerate(zip(axes[0], outlines.items())):
        ax.imshow(image)
        if gt is not None and len(gt):
            ax.plot(gt[:, 0], gt[:, 1], color=OUTLINE_COLORS["gt"], lw=1.5, label="ground truth")
        if o is not None and len(o):
            ax.plot(o[:, 0], o[:, 1], color=OUTLINE_COLORS.get(name.lower(), cycle[i % len(cycle)]), lw=1.5,
                    ls="--", label=name)
        title = (titles or {}).get(name, name)
        ax.set_title(title if o is not None else f"{title}: no pose", fontsize=9)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(hi[1], lo[1])
        ax.legend(loc="lower right", fontsize=7)
        ax.axis("off")
    fig.tight_layout()
    return fig
