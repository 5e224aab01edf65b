"""A toy labelled scene for tests and for trying the training loop without rendered data (not the paper's data:
the synthetic twin, ``helpers.twin``, renders the real test videos)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..core import io
from ..core.masks import mask_bbox

__all__ = ["make_toy_scene"]


def make_toy_scene(root, n_frames: int = 8, n_keypoints: int = 20, size=(320, 240), seed: int = 0,
                   overwrite: bool = False) -> Path:
    """Write a small BOP-like labelled scene: a four-colored square on a textured background.

    Each frame places the square with a random 2D rotation, scale and position; its ``n_keypoints`` keypoints
    are fixed points of the square (corners first), so labels are exact. Writes rgb/, scene_kpts.json and
    scene_gt_info.json (bbox_obj = bbox_visib) under ``root`` and returns ``root``.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    W, H = size
    # corners first, then the other points of a 5 x 5 grid on the square, then random ones if more are asked
    g = np.linspace(-1, 1, 5)
    grid = np.array([[x, y] for y in g for x in g])
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
    others = grid[~(np.abs(grid) == 1).all(1)]
    rest = rng.uniform(-0.9, 0.9, (max(n_keypoints - 25, 0), 2))
    obj_pts = np.vstack([corners, others, rest])[:n_keypoints] * 0.5  # object units: the square's side is 1
    kpts, info = {}, {}
    yy, xx = np.mgrid[0:H, 0:W]
    for fid in range(n_frames):
        bg = cv2.GaussianBlur(rng.uniform(0, 255, (H // 8, W // 8, 3)).astype(np.float32), (0, 0), 1.0)
        img = cv2.resize(bg, (W, H), interpolation=cv2.INTER_LINEAR).astype(np.uint8)
        side = rng.uniform(0.25, 0.4) * min(W, H)
        ang = rng.uniform(-0.6, 0.6)
        c = np.array([rng.uniform(0.35, 0.65) * W, rng.uniform(0.35, 0.65) * H])
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        # object coordinates of every pixel -> quadrant colors
        rel = np.stack([xx - c[0], yy - c[1]], -1) @ R / side
        inside = (np.abs(rel) <= 0.5).all(-1)
        colors = np.array([[230, 40, 40], [40, 200, 40], [40, 60, 230], [240, 220, 30]], dtype=np.uint8)
        quad = (rel[..., 0] > 0).astype(int) + 2 * (rel[..., 1] > 0).astype(int)
        img[inside] = colors[quad[inside]]
        uv = obj_pts @ R.T * side + c
        vis = ((uv >= 0) & (uv <= [W - 1, H - 1])).all(1)
        kpts[fid] = [{"obj_id": 1, "keypoints": np.c_[uv, vis.astype(float)]}]
        box = mask_bbox(inside)
        info[fid] = [{"bbox_obj": box, "bbox_visib": box, "px_count_visib": int(inside.sum()), "visib_fract": 1.0}]
        io.write_image(root / "rgb" / f"{fid:06d}.png", img, overwrite=overwrite)
    io.write_scene_kpts(root / "scene_kpts.json", kpts, overwrite=overwrite)
    io.write_scene_gt_info(root / "scene_gt_info.json", info, overwrite=overwrite)
    return root
