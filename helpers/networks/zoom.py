"""The detector's second pass, beyond the paper's one-shot YOLO: the frame window ``zoom`` x the first box, resized
to the detector's input, shows the object at a few times the resolution (``DetectorConfig.zoom`` > 0).
:func:`detect_zoomed` is the detection the pipeline runs (the paper's :func:`~helpers.networks.detector.detect`,
then the second pass); :func:`zoomed_sample` makes the training inputs that teach it."""

from __future__ import annotations

import cv2
import numpy as np
from torch import nn

from .detector import DetectorConfig, detect, run_detector

__all__ = ["detect_zoomed", "zoom_window", "window_input", "zoomed_sample", "visible_part"]

#: the second pass's box replaces the first when its score is at least this fraction of the first's
SECOND_PASS_MIN_SCORE = 0.5


def detect_zoomed(img: np.ndarray, detector: nn.Module, device=None) -> dict:
    """The detection in a frame (H, W, 3) uint8: {"bbox": [x, y, w, h] frame px, "score", "first": pass-1 box}.

    The paper's one pass over the whole frame (:func:`~helpers.networks.detector.detect`); with ``config.zoom``
    > 0, a second pass over the window ``zoom`` x the first box gives the box when its score is at least half the
    first's.
    """
    c = detector.config
    det = detect(img, detector, device)
    det["first"] = list(det["bbox"])
    if c.zoom > 0 and min(det["bbox"][2:]) > 0:
        win = zoom_window(det["bbox"], c, c.zoom, (img.shape[1], img.shape[0]))
        small2, scale2 = window_input(img, win, c)
        d2 = run_detector(small2, scale2, detector, device)
        if d2["score"] >= SECOND_PASS_MIN_SCORE * det["score"] and min(d2["bbox"][2:]) > 0:
            b = d2["bbox"]
            det["bbox"] = [b[0] + win[0], b[1] + win[1], b[2], b[3]]
            det["score"] = d2["score"]
    return det


def zoom_window(bbox, config: DetectorConfig, zoom: float, frame_size: tuple[int, int] | None = None,
                center_shift=(0.0, 0.0)) -> tuple[int, int, int, int]:
    """The frame window (x0, y0, w, h), integer px in the detector's aspect, ``zoom`` x a box (x, y, w, h).

    Centred on the box (moved by ``center_shift`` x its size), ``zoom`` x the box's longer side in the detector's
    aspect, never larger than the frame (``frame_size`` = (W, H)); it may reach past the frame's edge.
    """
    x, y, w, h = (float(b) for b in np.asarray(bbox, dtype=np.float64).reshape(4))
    aspect = config.in_w / config.in_h
    ww = max(zoom * max(w, h * aspect), 8.0)
    if frame_size is not None:
        ww = min(ww, max(frame_size[0], frame_size[1] * aspect))
    wi = int(round(ww))
    hi = max(int(round(wi / aspect)), 1)
    cu = x + w / 2 + center_shift[0] * w  # pixel-edge coordinates
    cv = y + h / 2 + center_shift[1] * h
    return int(round(cu - wi / 2)), int(round(cv - hi / 2)), wi, hi


def window_input(img: np.ndarray, window, config: DetectorConfig) -> tuple[np.ndarray, tuple[float, float]]:
    """The detector's input from a frame window (x0, y0, w, h) (black beyond the frame); (input, (sx, sy))."""
    x0, y0, w, h = (int(v) for v in window)
    H, W = img.shape[:2]
    patch = np.zeros((h, w) + img.shape[2:], dtype=img.dtype)
    u0, v0, u1, v1 = max(x0, 0), max(y0, 0), min(x0 + w, W), min(y0 + h, H)
    if u1 > u0 and v1 > v0:
        patch[v0 - y0:v1 - y0, u0 - x0:u1 - x0] = img[v0:v1, u0:u1]
    small = cv2.resize(patch, (config.in_w, config.in_h), interpolation=cv2.INTER_AREA)
    return small, (config.in_w / w, config.in_h / h)


def visible_part(box, config: DetectorConfig) -> np.ndarray:
    """The part (x, y, w, h) of an input-pixel box inside the detector's input, as a detector would see it."""
    x1, y1 = np.clip(box[0], 0, config.in_w), np.clip(box[1], 0, config.in_h)
    x2, y2 = np.clip(box[0] + box[2], 0, config.in_w), np.clip(box[1] + box[3], 0, config.in_h)
    return np.array([x1, y1, x2 - x1, y2 - y1])


def zoomed_sample(full: np.ndarray, bbox, config: DetectorConfig, rng: np.random.Generator):
    """A second-pass training input: the window around a box a first pass might have found for ``bbox``.

    Returns (input image (in_h, in_w, 3), the visible part of the true box (x, y, w, h) in input px).
    """
    x, y, w, h = bbox
    # a first-pass box: off by up to 15 % of the size in position, x0.85-1.2 in size
    guess = np.array([0, 0, w * np.exp(rng.uniform(-0.16, 0.18)), h * np.exp(rng.uniform(-0.16, 0.18))])
    shift = rng.uniform(-0.15, 0.15, 2)
    guess[:2] = [x + w / 2 - guess[2] / 2, y + h / 2 - guess[3] / 2]
    win = zoom_window(guess, config, config.zoom * float(np.exp(rng.uniform(-0.15, 0.15))),
                      (full.shape[1], full.shape[0]), center_shift=tuple(shift))
    small, (sx, sy) = window_input(full, win, config)
    return small, visible_part([(x - win[0]) * sx, (y - win[1]) * sy, w * sx, h * sy], config)
