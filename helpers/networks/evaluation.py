"""Scores of the two networks, beyond the paper's method: the validation that picks the best checkpoint during
training (loss; PCK@5px on the true boxes, box IoU), its history as training curves (``<kind>_curves.csv``,
written during training, read back and plotted), and the errors of predicted keypoints and boxes on a labelled
scene (notebook 05)."""

from __future__ import annotations

import csv
import io as stdio
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import default_collate

from ..core import io
from .checkpoint import KEYPOINT_KINDS
from .data import read_labelled_frames
from .detector import crop_to_frame, detector_loss
from .hourglass import heatmap_loss, heatmap_to_crop
from .subpixel import decode_heatmaps_subpixel
from .zoom import detect_zoomed

__all__ = ["box_iou", "pck", "evaluate_scene", "validate", "write_curves", "read_curves", "plot_curves"]


def box_iou(a, b) -> float:
    """Intersection over union of two boxes (x, y, w, h) (pixel-edge convention: [x, x + w) x [y, y + h))."""
    ax, ay, aw, ah = (float(t) for t in np.asarray(a, dtype=np.float64).reshape(4))
    bx, by, bw, bh = (float(t) for t in np.asarray(b, dtype=np.float64).reshape(4))
    inter = max(0.0, min(ax + aw, bx + bw) - max(ax, bx)) * max(0.0, min(ay + ah, by + bh) - max(ay, by))
    union = aw * ah + bw * bh - inter
    return inter / union if union > 0 else 0.0


def pck(errors, thresholds) -> np.ndarray:
    """Fraction of errors (px) at or below each threshold (px): (T,)."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    t = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    if e.size == 0:
        return np.zeros_like(t)
    return (e[None, :] <= t[:, None]).mean(1)


def evaluate_scene(scene_dir, predictions: dict, obj_id: int = 1) -> dict:
    """Compare predictions (from :func:`~helpers.networks.inference.predict_scene_refined` or
    :func:`~helpers.networks.predict.predict_scene`) with the scene's labels.

    Returns {"errors": (M,) px of visible keypoints, "iou": (F,) per frame vs bbox_visib, "frame_ids": (F,),
    "pck5": fraction of errors <= 5 px, "iou80": fraction of frames with IoU >= 0.8, "per_frame_err": (F,)
    median error per frame}.
    """
    items = read_labelled_frames([scene_dir], obj_id=obj_id)
    errors, ious, fids, per_frame = [], [], [], []
    for it in items:
        if it.frame_id not in predictions:
            continue
        p = predictions[it.frame_id]
        vis = it.keypoints[:, 2] > 0
        e = np.linalg.norm(np.asarray(p["keypoints"])[vis, :2] - it.keypoints[vis, :2], axis=1)
        errors += list(e)
        ious.append(box_iou(p["bbox"], it.bbox))
        fids.append(it.frame_id)
        per_frame.append(float(np.median(e)) if e.size else 0.0)
    if not fids:
        raise ValueError(f"no predicted frame of {scene_dir} has labels")
    errors, ious = np.asarray(errors), np.asarray(ious)
    return {"errors": errors, "iou": ious, "frame_ids": np.asarray(fids), "per_frame_err": np.asarray(per_frame),
            "pck5": float(np.mean(errors <= 5.0)), "iou80": float(np.mean(ious >= 0.8))}


@torch.no_grad()
def validate(kind: str, model: nn.Module, ds, device, max_items: int = 100, batch_size: int = 32) -> dict:
    """Scores of ``model`` on a dataset: {"val_loss", "val_pck5", "val_err_px"} for the hourglass (keypoints
    decoded to sub-pixel on the true boxes), {"val_loss", "val_iou", "val_iou80"} for the detector (boxes found as
    :func:`~helpers.networks.zoom.detect_zoomed` finds them, both passes).

    On ``max_items`` items evenly spread over a larger dataset. The loss is unweighted: heatmap loss with
    fg_weight 0, detector loss with size_weight 1. The model is left in training mode.
    """
    model.eval()
    n = len(ds)
    index = np.linspace(0, n - 1, max_items).astype(int) if n > max_items else np.arange(n)
    losses, metrics = [], []
    for s in range(0, len(index), batch_size):
        part = index[s:s + batch_size]
        batch = default_collate([ds[int(i)] for i in part])
        out = model(batch["image"].to(device))  # one pass for both the loss and the keypoints or boxes
        if kind in KEYPOINT_KINDS:  # a keypoint network
            losses.append(float(heatmap_loss(out, batch["target"].to(device))) * len(batch["image"]))
            xyc = decode_heatmaps_subpixel(out[:, -1], blur_sigma=1.0)
            for j in range(xyc.shape[0]):
                uv = crop_to_frame(heatmap_to_crop(xyc[j, :, :2], ds.config.stride), batch["A"][j].numpy())
                kp = batch["keypoints"][j].numpy()
                vis = kp[:, 2] > 0
                metrics += list(np.linalg.norm(uv[vis] - kp[vis, :2], axis=1))
            continue
        loss = detector_loss(out, *(batch[k].to(device) for k in ("heatmap", "size", "offset", "index", "valid")))
        losses.append(float(loss) * len(batch["image"]))
        for j, i in enumerate(part):
            metrics.append(box_iou(detect_zoomed(ds.frame(int(i)), model, device)["bbox"], batch["bbox"][j].numpy()))
    model.train()
    m = np.asarray(metrics, dtype=np.float64)
    res = {"val_loss": float(np.sum(losses) / len(index))}
    if kind in KEYPOINT_KINDS:  # a keypoint network
        res.update(val_pck5=float(np.mean(m <= 5.0)) if m.size else 0.0,
                   val_err_px=float(np.median(m)) if m.size else 0.0)
    else:
        res.update(val_iou=float(np.mean(m)), val_iou80=float(np.mean(m >= 0.8)))
    return res


def write_curves(path, rows: list[dict]) -> None:
    """Write history rows (dicts of numbers) as a ``<kind>_curves.csv`` (the union of their keys as columns)."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = stdio.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    io.atomic_write_text(Path(path), buf.getvalue(), overwrite=True)


def read_curves(path) -> list[dict]:
    """Rows of a ``<kind>_curves.csv`` as dicts of floats."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(f)]


def plot_curves(rows: list[dict], ax=None, metric: str | None = None):
    """Training and validation loss against the step (log scale) and, on a twin axis, the validation metric."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    steps = [r["step"] for r in rows]
    ax.plot(steps, [r["train_loss"] for r in rows], label="train loss")
    if any("val_loss" in r for r in rows):
        ax.plot(steps, [r.get("val_loss", np.nan) for r in rows], label="val loss")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    metric = metric or next((m for m in ("val_pck5", "val_iou80") if any(m in r for r in rows)), None)
    if metric:
        ax2 = ax.twinx()
        ax2.plot(steps, [r.get(metric, np.nan) for r in rows], "k--", label=metric)
        ax2.set_ylim(0, 1.02)
        ax2.set_ylabel(metric)
        ax2.legend(loc="center right")
    ax.legend(loc="upper right")
    return ax
