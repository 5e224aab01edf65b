"""Beyond the paper: the labels as a COCO keypoints dataset (``coco_keypoints.json`` of the ``label`` step), for
tools that read COCO (pycocotools' keypoint evaluation, most keypoint trainers)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..core import io
from ..core.masks import bbox_xywh
from .labels import LabelSet

__all__ = ["coco_keypoints", "write_coco_keypoints"]


def coco_keypoints(labels: LabelSet, names: Sequence[str], areas: np.ndarray | None = None) -> dict:
    """The labels as a COCO keypoints dataset (one image per frame, one annotation per frame).

    COCO visibility: 2 = visible, 1 = in the image but occluded, 0 = outside the image (then x = y = 0, as
    COCO requires). ``bbox`` is the projected-model box clipped to the image; ``area`` the visible mask's
    pixel count (``areas``) or the box area. Image ids are the BOP frame ids.
    """
    w, h = labels.image_size
    K = labels.keypoints.shape[1]
    images, anns = [], []
    for i, f in enumerate(labels.frame_ids):
        f = int(f)
        images.append({"id": f, "file_name": f"rgb/{f:06d}.png", "width": w, "height": h})
        uv = labels.keypoints[i]
        inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & \
            (uv[:, 1] <= h - 1)
        flag = np.where(inside, np.where(labels.visible[i], 2, 1), 0)
        kps = []
        for k in range(K):
            kps += [float(uv[k, 0]), float(uv[k, 1]), int(flag[k])] if flag[k] else [0.0, 0.0, 0]
        x, y, bw, bh = (float(v) for v in labels.bbox_obj[i])
        box = bbox_xywh(np.array([[x, y], [x + bw, y + bh]]), (w, h))
        area = float(areas[i]) if areas is not None and areas[i] > 0 else float(max(box[2], 0) * max(box[3], 0))
        anns.append({"id": len(anns) + 1, "image_id": f, "category_id": labels.obj_id, "keypoints": kps,
                     "num_keypoints": int((flag > 0).sum()), "bbox": box, "area": area, "iscrowd": 0})
    cat = {"id": labels.obj_id, "name": f"obj_{labels.obj_id:06d}", "supercategory": "object",
           "keypoints": list(names), "skeleton": []}
    return {"info": {"description": "keypoint labels propagated from clicks (helpers.labeling)"},
            "images": images, "annotations": anns, "categories": [cat]}


def write_coco_keypoints(path, labels: LabelSet, names=None, areas: np.ndarray | None = None, keep=None,
                         overwrite: bool = False):
    """Write :func:`coco_keypoints` of the frames ``keep`` (F,) bool (None: all) to ``path``; ``names`` default to
    kp00, kp01, ...; ``areas`` (F,) px, all zero: none."""
    names = list(names) if names is not None else [f"kp{k:02d}" for k in range(labels.keypoints.shape[1])]
    keep = np.ones(len(labels.frame_ids), dtype=bool) if keep is None else keep
    kept = labels if keep.all() else labels.subset(keep)
    areas = areas[keep] if areas is not None and areas.any() else None
    return io.write_json(path, coco_keypoints(kept, names, areas), overwrite=overwrite, indent=None)
