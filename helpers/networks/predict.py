"""Prediction: the detector's box, the hourglass on the square crop around it, keypoints back in the frame (Section
III-D); ``python -m helpers predict`` (:mod:`.cli`) writes them for the pose stage.

The predictions file is the labels' ``scene_kpts.json`` format with the network's confidences:
``{"<frame id>": [{"obj_id", "keypoints": [[u, v, visible], ...], "confidence": [...], "bbox": [x, y, w, h],
"score"}]}``, visible = confidence >= ``--min-confidence``; the pose stage reads it with ``--keypoints-from``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from ..core import io
from .checkpoint import load_models
from .data import rgb_path, scene_frame_ids
from .detector import crop_image, crop_to_frame, detect, image_to_tensor, square_crop
from .hourglass import decode_heatmaps, heatmap_to_crop
from .network_tools import fuse_conv_bn
from .training import select_device

__all__ = ["predict_frame", "predict_scene", "write_predictions"]


@torch.no_grad()
def predict_frame(img: np.ndarray, detector: nn.Module, hourglass: nn.Module, device=None,
                  return_heatmaps: bool = False, bbox=None) -> dict:
    """Detector box, then hourglass keypoints, for one RGB frame (H, W, 3) uint8.

    ``bbox`` [x, y, w, h] (frame px): crop there instead of at the detector's box (score 1), e.g. at the true box
    to score the hourglass alone.

    Returns {"bbox": [x, y, w, h] frame px, "score", "keypoints": (K, 3) u, v frame px and confidence,
    "A": (2, 3) frame->crop affine} (+ "heatmaps" (S, K, h, h) with ``return_heatmaps``).
    """
    dev = next(detector.parameters()).device if device is None else torch.device(device)
    hc = hourglass.config
    det = detect(img, detector, dev) if bbox is None else {"bbox": [float(b) for b in bbox], "score": 1.0}
    if min(det["bbox"][2:]) > 0:
        A = square_crop(det["bbox"], hc.in_size, hc.margin)
    else:  # no box: the whole frame
        A = square_crop([0, 0, img.shape[1], img.shape[0]], hc.in_size, 1.0)
    crop = crop_image(img, A, hc.in_size)
    hms = hourglass(image_to_tensor(crop)[None].to(dev))[0]
    xyc = decode_heatmaps(hms[-1], blur_sigma=1.0)
    uv = crop_to_frame(heatmap_to_crop(xyc[:, :2], hc.stride), A)
    out = {"bbox": det["bbox"], "score": det["score"], "keypoints": np.c_[uv, xyc[:, 2]], "A": A,
           "obj_id": int(hc.obj_id)}
    if return_heatmaps:
        out["heatmaps"] = hms.cpu().numpy()
    return out


def predict_scene(scene_dir, checkpoint_dir_or_file, device=None, frame_ids=None, progress: bool = False) -> dict:
    """Run detector + hourglass on every frame of a scene folder (its rgb/ images).

    Returns {frame_id: {"bbox": [x, y, w, h], "score": float, "keypoints": (K, 3) u, v, confidence, "obj_id"}}.
    ``checkpoint_dir_or_file``: a folder with detector.pt and hourglass.pt, or one of those files.
    """
    scene = Path(scene_dir)
    ids = scene_frame_ids(scene) if frame_ids is None else [int(f) for f in frame_ids]
    dev = select_device(device)
    det, hg = load_models(checkpoint_dir_or_file, device=dev)
    det, hg = fuse_conv_bn(det), fuse_conv_bn(hg)
    out = {}
    for fid in tqdm(ids, desc=f"predict {scene.name}", disable=not progress, leave=False):
        out[fid] = predict_frame(io.read_image(rgb_path(scene, fid)), det, hg, device=dev)
        out[fid].pop("A")
    return out


def write_predictions(path, predictions: dict, min_confidence: float = 0.3, overwrite: bool = False) -> Path:
    """Write :func:`predict_scene`'s output as a predictions file (scene_kpts.json format, module docstring);
    a keypoint is marked visible when its confidence is >= ``min_confidence``."""
    rows = {}
    for fid, p in predictions.items():
        kp = np.asarray(p["keypoints"])
        rows[fid] = [{"obj_id": int(p["obj_id"]),
                      "keypoints": np.c_[kp[:, :2], (kp[:, 2] >= min_confidence).astype(float)],
                      "confidence": [round(float(c), 4) for c in kp[:, 2]],
                      "bbox": [round(float(b), 2) for b in p["bbox"]], "score": round(float(p["score"]), 4)}]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    io.write_scene_kpts(path, rows, overwrite=overwrite)
    return path
