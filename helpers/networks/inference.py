"""Beyond the paper: the prediction the pipeline runs — the detector's second pass
(:func:`~helpers.networks.zoom.detect_zoomed`), sub-pixel peaks
(:func:`~helpers.networks.subpixel.decode_heatmaps_subpixel`), Conv+BN folded and channels-last weights for speed
(:func:`~helpers.networks.network_tools.for_inference`). The crop, the keypoints in the frame and the predictions
file are the paper's (:mod:`.predict`); ``python -m helpers predict`` writes this prediction.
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
from .detector import image_to_tensor
from .network_tools import for_inference
from .predict import frame_keypoints, frame_prediction, keypoint_crop
from .subpixel import decode_heatmaps_subpixel
from .training import select_device
from .zoom import detect_zoomed

__all__ = ["PEAK_BLUR_SIGMA", "predict_frame_refined", "predict_scene_refined"]

#: smoothing of the heatmaps (heatmap px) before the sub-pixel step: a network's ragged peaks become closer to
#: Gaussians
PEAK_BLUR_SIGMA = 1.0


@torch.no_grad()
def predict_frame_refined(img: np.ndarray, detector: nn.Module, hourglass: nn.Module, device=None,
                          return_heatmaps: bool = False, bbox=None) -> dict:
    """:func:`~helpers.networks.predict.predict_frame` with the detector's second pass and sub-pixel keypoints:
    detector box, then keypoint-network keypoints, for one RGB frame (H, W, 3) uint8.

    ``bbox`` [x, y, w, h] (frame px): crop there instead of at the detector's box (score 1), e.g. at the true box
    to score the keypoint network alone.

    Returns {"bbox": [x, y, w, h] frame px, "score", "keypoints": (K, 3) u, v frame px and confidence,
    "A": (2, 3) frame->crop affine, "obj_id"} (+ "heatmaps" (S, K, h, h) with ``return_heatmaps``).
    """
    dev = next(detector.parameters()).device if device is None else torch.device(device)
    hc = hourglass.config
    det = detect_zoomed(img, detector, dev) if bbox is None else {"bbox": [float(b) for b in bbox], "score": 1.0}
    A, crop = keypoint_crop(img, det["bbox"], hc)
    hms = hourglass(image_to_tensor(crop)[None].to(dev))[0]
    keypoints = frame_keypoints(decode_heatmaps_subpixel(hms[-1], blur_sigma=PEAK_BLUR_SIGMA), A, hc.stride)
    return frame_prediction(det, keypoints, A, hc, hms if return_heatmaps else None)


def predict_scene_refined(scene_dir, checkpoint_dir_or_file, device=None, frame_ids=None,
                          progress: bool = False) -> dict:
    """Run detector + keypoint network (:func:`predict_frame_refined`, the networks made
    :func:`~helpers.networks.network_tools.for_inference`) on every frame of a scene folder (its rgb/ images).

    Returns {frame_id: {"bbox": [x, y, w, h], "score": float, "keypoints": (K, 3) u, v, confidence, "obj_id"}}.
    ``checkpoint_dir_or_file``: a folder with a detector and a keypoint network (e.g. detector.pt and
    hourglass.pt), or one of those files.
    """
    scene = Path(scene_dir)
    ids = scene_frame_ids(scene) if frame_ids is None else [int(f) for f in frame_ids]
    dev = select_device(device)
    det, hg = load_models(checkpoint_dir_or_file, device=dev)
    det, hg = for_inference(det), for_inference(hg)
    out = {}
    for fid in tqdm(ids, desc=f"predict {scene.name}", disable=not progress, leave=False):
        out[fid] = predict_frame_refined(io.read_image(rgb_path(scene, fid)), det, hg, device=dev)
        out[fid].pop("A")
    return out
