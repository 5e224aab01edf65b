"""Prediction as the paper describes it (Section III-D): the detector's box (one pass), the hourglass on the square
crop around it, its heatmaps' integer peaks back in the frame. ``python -m helpers predict`` runs :mod:`.inference`.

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
from .training import select_device

__all__ = ["keypoint_crop", "frame_keypoints", "frame_prediction", "predict_frame", "predict_scene",
           "write_predictions"]


def keypoint_crop(img: np.ndarray, bbox, config) -> tuple[np.ndarray, np.ndarray]:
    """(A (2, 3) frame->crop affine, crop (S, S, 3)): the keypoint network's crop around a box [x, y, w, h] (frame
    px) of a frame (H, W, 3) (``config.in_size``, ``config.margin``); the whole frame when the box is empty."""
    if min(bbox[2:]) > 0:
        A = square_crop(bbox, config.in_size, config.margin)
    else:  # no box: the whole frame
        A = square_crop([0, 0, img.shape[1], img.shape[0]], config.in_size, 1.0)
    return A, crop_image(img, A, config.in_size)


def frame_keypoints(xyc: np.ndarray, A: np.ndarray, stride: int) -> np.ndarray:
    """Decoded keypoints (K, 3) x, y heatmap px, confidence -> (K, 3) u, v frame px, confidence (crop affine ``A``)."""
    return np.c_[crop_to_frame(heatmap_to_crop(xyc[:, :2], stride), A), xyc[:, 2]]


def frame_prediction(det: dict, keypoints: np.ndarray, A: np.ndarray, config, heatmaps=None) -> dict:
    """One frame's prediction, as :func:`predict_frame` returns it, from its parts."""
    out = {"bbox": det["bbox"], "score": det["score"], "keypoints": keypoints, "A": A, "obj_id": int(config.obj_id)}
    if heatmaps is not None:
        out["heatmaps"] = heatmaps.cpu().numpy()
    return out


@torch.no_grad()
def predict_frame(img: np.ndarray, detector: nn.Module, hourglass: nn.Module, device=None,
                  return_heatmaps: bool = False, bbox=None) -> dict:
    """Detector box, then hourglass keypoints, for one RGB frame (H, W, 3) uint8: the paper's one detector pass
    (:func:`~helpers.networks.detector.detect`) and the heatmaps' integer peaks
    (:func:`~helpers.networks.hourglass.decode_heatmaps`).

    ``bbox`` [x, y, w, h] (frame px): crop there instead of at the detector's box (score 1), e.g. at the true box
    to score the hourglass alone.

    Returns {"bbox": [x, y, w, h] frame px, "score", "keypoints": (K, 3) u, v frame px and confidence,
    "A": (2, 3) frame->crop affine, "obj_id"} (+ "heatmaps" (S, K, h, h) with ``return_heatmaps``).
    """
    dev = next(detector.parameters()).device if device is None else torch.device(device)
    hc = hourglass.config
    det = detect(img, detector, dev) if bbox is None else {"bbox": [float(b) for b in bbox], "score": 1.0}
    A, crop = keypoint_crop(img, det["bbox"], hc)
    hms = hourglass(image_to_tensor(crop)[None].to(dev))[0]
    keypoints = frame_keypoints(decode_heatmaps(hms[-1]), A, hc.stride)
    return frame_prediction(det, keypoints, A, hc, hms if return_heatmaps else None)


def predict_scene(scene_dir, checkpoint_dir_or_file, device=None, frame_ids=None, progress: bool = False) -> dict:
    """Run detector + hourglass (:func:`predict_frame`) on every frame of a scene folder (its rgb/ images).

    Returns {frame_id: {"bbox": [x, y, w, h], "score": float, "keypoints": (K, 3) u, v, confidence, "obj_id"}}.
    ``checkpoint_dir_or_file``: a folder with a detector and a keypoint network (e.g. detector.pt and
    hourglass.pt), or one of those files.
    """
    scene = Path(scene_dir)
    ids = scene_frame_ids(scene) if frame_ids is None else [int(f) for f in frame_ids]
    dev = select_device(device)
    det, hg = load_models(checkpoint_dir_or_file, device=dev)
    out = {}
    for fid in tqdm(ids, desc=f"predict {scene.name}", disable=not progress, leave=False):
        out[fid] = predict_frame(io.read_image(rgb_path(scene, fid)), det, hg, device=dev)
        out[fid].pop("A")
    return out


def write_predictions(path, predictions: dict, min_confidence: float = 0.3, overwrite: bool = False) -> Path:
    """Write :func:`predict_scene`'s output (or the refined prediction's, :mod:`.inference`) as a predictions file
    (scene_kpts.json format, module docstring); a keypoint is marked visible when its confidence is >=
    ``min_confidence``."""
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
