"""Datasets, training loop, checkpoints, prediction and evaluation for the detector and the hourglass.

Data: any list of BOP-like scene folders with ``rgb/``, ``scene_kpts.json`` (keypoints u, v, visible) and
``scene_gt_info.json`` (``bbox_visib``): the labelled capture videos and the domain-randomised composites,
mixed in any proportion (:func:`mix_items`, the paper's real:DR experiment, Section IV). Frames are read once
and cached at the resolution training needs (a square region around the object for the hourglass, the
downscaled frame for the detector); augmentation (zoom, shift, in-plane rotation, colour, noise) is applied on
the fly with a generator seeded by (seed, epoch, index), so a run is reproducible.

The loop (:func:`train_model`) is the same on one CPU, one GPU or many processes: started by ``torchrun``
(environment ``WORLD_SIZE`` > 1) it wraps the model in DistributedDataParallel (gloo on CPUs, nccl on GPUs),
gives each rank a slice of every global batch, and lets rank 0 validate, log and save. Checkpoints are
``torch.save`` of a dict of tensors and plain config, read back with ``torch.load(weights_only=True)``.

Command lines: ``python -m helpers train`` and ``python -m helpers predict`` (see ``--help``).
"""

from __future__ import annotations

import argparse
import csv
import io as _stdio
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from ..core import io
from ..core.config import GENERATED, QUICK
from .detector import (
    CenterNet,
    DetectorConfig,
    box_iou,
    crop_image,
    crop_to_frame,
    decode_detection,
    detect,
    detector_input,
    detector_loss,
    detector_targets,
    frame_to_crop,
    image_to_tensor,
    square_crop,
    window_input,
    zoom_window,
)
from .hourglass import (
    HourglassConfig,
    StackedHourglass,
    crop_to_heatmap,
    decode_heatmaps,
    fuse_conv_bn,
    gaussian_heatmaps,
    heatmap_loss,
    heatmap_to_crop,
    soft_argmax_loss,
)

__all__ = [
    "LabelledFrame",
    "TrainConfig",
    "read_labelled_frames",
    "mix_items",
    "KeypointDataset",
    "DetectionDataset",
    "train_model",
    "save_checkpoint",
    "load_checkpoint",
    "load_models",
    "predict_frame",
    "predict_scene",
    "evaluate_scene",
    "pck",
    "read_curves",
    "plot_curves",
    "select_device",
    "main",
    "main_predict",
    "make_toy_scene",
    "train_distributed",
]

CHECKPOINT_FORMAT = 1
KINDS = ("detector", "hourglass")


# --------------------------------------------------------------------------- labelled frames


@dataclass
class LabelledFrame:
    """One labelled object instance: scene folder, frame id, keypoints (K, 3) u, v, visible, box (x, y, w, h)."""

    scene: Path
    frame_id: int
    keypoints: np.ndarray
    bbox: np.ndarray
    rgb_path: Path
    obj_id: int = 1
    source: str = "real"


def _rgb_path(scene: Path, fid: int) -> Path:
    for ext in (".png", ".jpg", ".jpeg", ".tif"):
        p = scene / "rgb" / f"{int(fid):06d}{ext}"
        if p.is_file():
            return p
    return scene / "rgb" / f"{int(fid):06d}.png"


def read_labelled_frames(scenes, n_keypoints: int | None = None, obj_id: int = 1, source: str = "real",
                         min_visible: int = 1) -> list[LabelledFrame]:
    """Every labelled instance of ``obj_id`` in the scene folders ``scenes`` (in order).

    Parameters
    ----------
    scenes : scene folders, each with rgb/, scene_kpts.json and scene_gt_info.json (instance order shared).
    n_keypoints : expected keypoint count; a label file with another count is an error naming it.
    min_visible : frames with fewer visible keypoints, or an empty visible box, are left out.

    Raises FileNotFoundError naming a missing folder, label file or image; ValueError on a keypoint count
    mismatch or when nothing is labelled.
    """
    if isinstance(scenes, str | Path):
        scenes = [scenes]
    items: list[LabelledFrame] = []
    for scene in scenes:
        scene = Path(scene)
        if not scene.is_dir():
            raise FileNotFoundError(f"scene folder {scene} does not exist")
        kp_path, info_path = scene / "scene_kpts.json", scene / "scene_gt_info.json"
        for p in (kp_path, info_path):
            if not p.is_file():
                raise FileNotFoundError(f"{p} does not exist: {scene} is not a labelled scene")
        kpts = io.read_scene_kpts(kp_path)
        info = io.read_scene_gt_info(info_path)
        for fid, rows in kpts.items():
            for inst, row in enumerate(rows):
                if row["obj_id"] != obj_id:
                    continue
                kp = np.asarray(row["keypoints"], dtype=np.float64)
                if n_keypoints is None:
                    n_keypoints = kp.shape[0]
                if kp.shape[0] != n_keypoints:
                    raise ValueError(
                        f"{kp_path}: frame {fid} has {kp.shape[0]} keypoints; expected {n_keypoints} (the model's / "
                        "the other scenes' count)"
                    )
                if fid not in info or inst >= len(info[fid]):
                    raise ValueError(f"{info_path}: frame {fid} instance {inst} has keypoints but no box")
                bbox = np.asarray(info[fid][inst]["bbox_visib"], dtype=np.float64)
                if bbox[2] <= 0 or bbox[3] <= 0 or (kp[:, 2] > 0).sum() < min_visible:
                    continue
                rgb = _rgb_path(scene, fid)
                if not rgb.is_file():
                    raise FileNotFoundError(f"{rgb} does not exist: {kp_path} labels frame {fid}, its image is missing")
                items.append(LabelledFrame(scene, fid, kp, bbox, rgb, obj_id, source))
    if not items:
        raise ValueError(f"no labelled frames of obj_id {obj_id} in {[str(s) for s in scenes]}: the dataset is empty")
    return items


def mix_items(real: list, dr: list, dr_fraction: float | None = None, n_total: int | None = None,
              seed: int = 0) -> list:
    """Combine real and domain-randomised (DR) items.

    ``dr_fraction`` None keeps everything. Otherwise the result has ``n_total`` items (default: all real + all
    DR), ``round(n_total * dr_fraction)`` of them DR, each part drawn without replacement while it lasts (with
    replacement beyond), as in the paper's experiment with a fixed dataset size.
    """
    if dr_fraction is None:
        return list(real) + list(dr)
    if not 0.0 <= dr_fraction <= 1.0:
        raise ValueError(f"dr_fraction must be in [0, 1]; got {dr_fraction}")
    n_total = len(real) + len(dr) if n_total is None else int(n_total)
    n_dr = int(round(n_total * dr_fraction))
    n_real = n_total - n_dr
    rng = np.random.default_rng(seed)
    out = []
    for pool, n, name in ((real, n_real, "real"), (dr, n_dr, "DR")):
        if n == 0:
            continue
        if not pool:
            raise ValueError(f"dr_fraction {dr_fraction} asks for {n} {name} items but there are none")
        reps = [rng.permutation(len(pool)) for _ in range(int(math.ceil(n / len(pool))))]
        out += [pool[i] for i in np.concatenate(reps)[:n]]
    return out


# --------------------------------------------------------------------------- augmentation


def _colour_jitter(img: np.ndarray, rng: np.random.Generator, strength: float = 1.0) -> np.ndarray:
    """Brightness, contrast, per-channel gain, Gaussian noise and (sometimes) blur on a uint8 RGB image."""
    x = img.astype(np.float32)
    mean = x.mean()
    contrast = 1 + strength * rng.uniform(-0.3, 0.3)
    gain = (1 + strength * rng.uniform(-0.25, 0.25)) * (1 + strength * rng.uniform(-0.1, 0.1, 3))
    x = ((x - mean) * contrast + mean) * gain.astype(np.float32)
    if rng.random() < 0.3 * strength:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.5, 1.2))
    x += rng.normal(0, strength * rng.uniform(0, 6), x.shape).astype(np.float32)
    return np.clip(x, 0, 255).astype(np.uint8)




# --------------------------------------------------------------------------- datasets


class _CachedDataset(torch.utils.data.Dataset):
    def __init__(self, items, augment: bool, seed: int, progress: bool, desc: str):
        if len(items) == 0:
            raise ValueError("the dataset is empty (no labelled frames)")
        self.items = list(items)
        self.augment = augment
        self.seed = int(seed)
        self.epoch = 0
        self._cache: dict = {}
        # a frame repeated by the mix is read and cached once
        self._keys = [(str(it.rgb_path), tuple(np.round(it.bbox, 3))) for it in self.items]
        first = {}
        for i, k in enumerate(self._keys):
            first.setdefault(k, i)
        for k, i in _progress(list(first.items()), desc=desc, disable=not progress):
            self._cache[k] = self._prepare(self.items[i])

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)

    def _rng(self, index: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.epoch, int(index)])


@dataclass(frozen=True)
class CropAugment:
    """Random geometry of the training crops: in-plane rotation up to +-``rotation_deg``, zoom in ``scale``
    (min, max), centre shift up to +-``shift`` of the side, shear up to +-``shear`` and a stretch of the two axes
    by exp(+-``aspect``) in opposite senses (area kept)."""

    rotation_deg: float = 20.0
    scale: tuple[float, float] = (0.8, 1.25)
    shift: float = 0.08
    shear: float = 0.0
    aspect: float = 0.0

    def __post_init__(self):
        if not 0 < self.scale[0] <= self.scale[1]:
            raise ValueError(f"CropAugment.scale must be (min, max) with 0 < min <= max; got {self.scale}")
        for name in ("rotation_deg", "shift", "shear", "aspect"):
            if getattr(self, name) < 0:
                raise ValueError(f"CropAugment.{name} must be >= 0; got {getattr(self, name)}")


class KeypointDataset(_CachedDataset):
    """Square crops around each labelled box, with Gaussian target heatmaps, for the hourglass.

    ``__getitem__`` returns {"image": (3, S, S) float in [0, 1], "target": (K, h, h), "weight": (K,),
    "A": (2, 3) frame->crop affine, "keypoints": (K, 3) frame labels}. With ``augment`` the crop is zoomed,
    shifted, rotated (and sheared / stretched) as ``geometry`` (a :class:`CropAugment`; default x0.8-1.25,
    +-8 % of the side, +-20 deg) says, and colour-jittered, which also trains the network for a detector's
    imprecise boxes. ``hidden_targets``: keypoints labelled invisible (self-occluded) but
    inside the crop get a target as well (default); False gives them an empty map.
    """

    CACHE_FACTOR = 2.6  # cached region side / longer box side: room for zoom-out, shift and rotation

    def __init__(self, items, config: HourglassConfig, augment: bool = True, seed: int = 0, progress: bool = False,
                 hidden_targets: bool = True, geometry: CropAugment | None = None):
        self.config = config
        self.geometry = geometry or CropAugment()
        self.hidden_targets = hidden_targets
        self.cache_px = int(round(config.in_size * self.CACHE_FACTOR / config.margin / 16) * 16)
        super().__init__(items, augment, seed, progress, "caching keypoint crops")
        for it in self.items:
            if it.keypoints.shape[0] != config.n_keypoints:
                raise ValueError(
                    f"{it.scene / 'scene_kpts.json'}: frame {it.frame_id} has {it.keypoints.shape[0]} keypoints; "
                    f"the model has {config.n_keypoints}"
                )

    def _prepare(self, it: LabelledFrame):
        img = io.read_image(it.rgb_path)
        A = square_crop(it.bbox, self.cache_px, margin=self.CACHE_FACTOR)
        return crop_image(img, A, self.cache_px), A

    def crop_affine(self, index: int) -> np.ndarray:
        """Frame -> crop affine (2, 3) for item ``index`` this epoch (random when augmenting)."""
        it = self.items[index]
        if not self.augment:
            return square_crop(it.bbox, self.config.in_size, self.config.margin)
        rng = self._rng(index)
        g = self.geometry
        A = square_crop(
            it.bbox, self.config.in_size, self.config.margin, rotation=np.deg2rad(rng.uniform(-1, 1) * g.rotation_deg),
            scale=float(np.exp(rng.uniform(np.log(g.scale[0]), np.log(g.scale[1])))),
            shift=tuple(rng.uniform(-g.shift, g.shift, 2)),
        )
        if g.shear == 0 and g.aspect == 0:
            return A
        # a view from a slightly different direction foreshortens the object: shear and stretch about the centre
        a = float(np.exp(rng.uniform(-g.aspect, g.aspect)))
        S = np.array([[np.sqrt(a), rng.uniform(-g.shear, g.shear)], [0.0, 1.0 / np.sqrt(a)]])
        m = (self.config.in_size - 1) / 2
        return np.column_stack([S @ A[:, :2], S @ (A[:, 2] - m) + m])

    def __getitem__(self, index: int) -> dict:
        c = self.config
        it = self.items[index]
        cached, A_cache = self._cache[self._keys[index]]
        A = self.crop_affine(index)
        # crop = A o A_cache^-1 applied to the cached region
        M = np.vstack([A, [0, 0, 1]]) @ np.linalg.inv(np.vstack([A_cache, [0, 0, 1]]))
        img = crop_image(cached, M[:2], c.in_size)
        if self.augment:
            img = _colour_jitter(img, self._rng(index + 7919 * 1000003))
        uv = frame_to_crop(it.keypoints[:, :2], A)
        # hidden (self-occluded) keypoints get a target too when their position is known, as labelled joints
        # do in human-pose training; what PCK scores is the visible ones
        labelled = np.ones(len(uv), bool) if self.hidden_targets else it.keypoints[:, 2] > 0
        vis = labelled & (uv >= -0.5).all(1) & (uv <= c.in_size - 0.5).all(1)
        xy_hm = crop_to_heatmap(uv, c.stride)
        target = gaussian_heatmaps(xy_hm, vis, c.heatmap_size, c.sigma)
        return {
            "image": image_to_tensor(img),
            "target": torch.from_numpy(target),
            "xy_hm": torch.from_numpy(np.where(vis[:, None], xy_hm, 0.0).astype(np.float32)),
            "in_crop": torch.from_numpy(vis),
            "weight": torch.ones(c.n_keypoints),
            "A": torch.from_numpy(A),
            "keypoints": torch.from_numpy(it.keypoints),
        }


class DetectionDataset(_CachedDataset):
    """Downscaled full frames with CenterNet targets for the detector.

    ``__getitem__`` returns {"image": (3, in_h, in_w), "heatmap", "size", "offset", "index", "valid",
    "bbox": (4,) frame box, "scale": (2,) sx, sy}. With ``augment``: on 60 % of the samples a zoom x0.8-1.25
    about the centre and a shift of up to 15 % of the frame, and colour jitter on all. With ``config.zoom`` > 0,
    half of the training samples are second-pass windows instead (:meth:`_zoomed`), and the full frames are kept.
    """

    def __init__(self, items, config: DetectorConfig, augment: bool = True, seed: int = 0, progress: bool = False):
        self.config = config
        super().__init__(items, augment, seed, progress, "caching detector frames")

    #: with ``config.zoom`` > 0, the fraction of training samples that are second-pass windows
    ZOOM_FRACTION = 0.5

    def _prepare(self, it: LabelledFrame):
        img = io.read_image(it.rgb_path)
        small, scale = detector_input(img, self.config)
        # the second pass needs the full frame (kept only then: ~1 MB a frame)
        return small, scale, (img if self.config.zoom > 0 else None)

    def frame(self, index: int) -> np.ndarray:
        """The full frame of item ``index`` (cached when ``config.zoom`` > 0, else read from disk)."""
        full = self._cache[self._keys[index]][2]
        return full if full is not None else io.read_image(self.items[index].rgb_path)

    def _zoomed(self, index: int, rng: np.random.Generator):
        """A second-pass sample: the window around a box a first pass might have found, as the input."""
        c = self.config
        it = self.items[index]
        full = self._cache[self._keys[index]][2]
        x, y, w, h = it.bbox
        # a first-pass box: off by up to 15 % of the size in position, x0.85-1.2 in size
        guess = np.array([0, 0, w * np.exp(rng.uniform(-0.16, 0.18)), h * np.exp(rng.uniform(-0.16, 0.18))])
        shift = rng.uniform(-0.15, 0.15, 2)
        guess[:2] = [x + w / 2 - guess[2] / 2, y + h / 2 - guess[3] / 2]
        win = zoom_window(guess, c, c.zoom * float(np.exp(rng.uniform(-0.15, 0.15))),
                          (full.shape[1], full.shape[0]), center_shift=tuple(shift))
        small, (sx, sy) = window_input(full, win, c)
        return small, self._visible_part([(x - win[0]) * sx, (y - win[1]) * sy, w * sx, h * sy])

    def _visible_part(self, box) -> np.ndarray:
        """The part (x, y, w, h) of an input-pixel box inside the input, as a detector would see it."""
        c = self.config
        x1, y1 = np.clip(box[0], 0, c.in_w), np.clip(box[1], 0, c.in_h)
        x2, y2 = np.clip(box[0] + box[2], 0, c.in_w), np.clip(box[1] + box[3], 0, c.in_h)
        return np.array([x1, y1, x2 - x1, y2 - y1])

    def __getitem__(self, index: int) -> dict:
        c = self.config
        it = self.items[index]
        small, (sx, sy), _ = self._cache[self._keys[index]]
        x, y, w, h = it.bbox
        box = np.array([x * sx, y * sy, w * sx, h * sy])  # frame -> detector-input px (pixel edges scale)
        if self.augment:
            rng = self._rng(index)
            if c.zoom > 0 and rng.random() < self.ZOOM_FRACTION:
                small, box = self._zoomed(index, rng)
            elif rng.random() < 0.6:
                s = float(np.exp(rng.uniform(np.log(0.8), np.log(1.25))))
                tx, ty = rng.uniform(-0.15, 0.15) * c.in_w, rng.uniform(-0.15, 0.15) * c.in_h
                cx, cy = c.in_w / 2, c.in_h / 2
                # edges: e' = s (e - c) + c + t, in the pixel-edge coordinate (centre + 0.5)
                A = np.array([[s, 0, (1 - s) * cx + tx + 0.5 * (s - 1)], [0, s, (1 - s) * cy + ty + 0.5 * (s - 1)]])
                small = cv2.warpAffine(small, A, (c.in_w, c.in_h), flags=cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_REFLECT_101)
                x0, y0 = s * (box[0] - cx) + cx + tx, s * (box[1] - cy) + cy + ty
                # keep the visible part (a box pushed off the edge shrinks as a detector would see it)
                box = self._visible_part([x0, y0, s * box[2], s * box[3]])
            small = _colour_jitter(small, self._rng(index + 7919 * 1000003))
        t = detector_targets(box, c)
        if box[2] < 1 or box[3] < 1:
            t["valid"] = False
            t["heatmap"][:] = 0
        return {
            "image": image_to_tensor(small),
            "heatmap": torch.from_numpy(t["heatmap"]),
            "size": torch.from_numpy(t["size"]),
            "offset": torch.from_numpy(t["offset"]),
            "index": torch.from_numpy(t["index"]),
            "valid": torch.tensor(t["valid"]),
            "bbox": torch.from_numpy(np.asarray(it.bbox, dtype=np.float64)),
            "scale": torch.tensor([sx, sy], dtype=torch.float64),
        }


def _progress(iterable, desc: str = "", disable: bool = False, total: int | None = None):
    try:
        from tqdm.auto import tqdm
    except ImportError:  # tqdm is a dependency; keep working without it
        return iterable
    return tqdm(iterable, desc=desc, disable=disable, total=total, leave=False)


# --------------------------------------------------------------------------- checkpoints


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, int | float | str | bool) or x is None:
        return x
    return str(x)


def _build(kind: str, config: dict) -> nn.Module:
    if kind == "hourglass":
        return StackedHourglass(HourglassConfig(**config))
    if kind == "detector":
        return CenterNet(DetectorConfig(**config))
    raise ValueError(f"kind must be one of {KINDS}; got {kind!r}")


def save_checkpoint(path, model: nn.Module, kind: str, meta: dict | None = None, overwrite: bool = False) -> Path:
    """Write ``{"format", "kind", "config", "state_dict", "meta"}`` (tensors and plain values) atomically."""
    model = getattr(model, "module", model)  # unwrap DDP
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}; got {kind!r}")
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "kind": kind,
        "config": _plain(model.config.to_dict()),
        # contiguous: a model trained channels-last stores its weights in the usual layout
        "state_dict": {k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()},
        "meta": _plain(meta or {}),
    }
    buf = _stdio.BytesIO()
    torch.save(ckpt, buf)
    return io.atomic_write_bytes(Path(path), buf.getvalue(), overwrite=overwrite)


def load_checkpoint(path, kind: str | None = None, expect: dict | None = None, device=None):
    """Load a checkpoint with ``torch.load(weights_only=True)``: returns (model in eval mode, meta dict).

    kind : "detector" / "hourglass", checked when given. expect : config values the caller needs (e.g.
    {"n_keypoints": 20}); any difference, or weights that do not fit the stored config, is a ValueError naming
    the file and the mismatch.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a pickle with code, or not a torch file at all
        raise ValueError(f"{path} is not a workbook checkpoint readable with weights_only=True: {e}") from e
    if not isinstance(ckpt, dict) or not {"kind", "config", "state_dict"} <= set(ckpt):
        raise ValueError(f"{path} is not a workbook checkpoint (expected keys kind, config, state_dict)")
    if ckpt.get("format", 0) != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: checkpoint format {ckpt.get('format')} (this code reads {CHECKPOINT_FORMAT})")
    if kind is not None and ckpt["kind"] != kind:
        raise ValueError(f"{path} holds a {ckpt['kind']} checkpoint; expected a {kind}")
    config = dict(ckpt["config"])
    # settings added to the code after the checkpoint was written take their defaults (as _build would)
    defaults = {"hourglass": HourglassConfig, "detector": DetectorConfig}.get(ckpt["kind"])
    if defaults is not None:
        config = {**defaults().to_dict(), **config}
    for k, v in (expect or {}).items():
        if config.get(k) != v:
            raise ValueError(f"{path}: checkpoint has {k}={config.get(k)!r}, expected {k}={v!r}")
    try:
        model = _build(ckpt["kind"], config)
    except TypeError as e:
        raise ValueError(f"{path}: checkpoint config {config} does not fit this code's {ckpt['kind']}: {e}") from e
    own = model.state_dict()
    missing = sorted(set(own) - set(ckpt["state_dict"]))
    extra = sorted(set(ckpt["state_dict"]) - set(own))
    if missing or extra:
        raise ValueError(
            f"{path}: weights do not match the {ckpt['kind']} config {config}: missing {missing[:3]}, unexpected "
            f"{extra[:3]}"
        )
    for k, v in ckpt["state_dict"].items():
        if tuple(v.shape) != tuple(own[k].shape):
            raise ValueError(f"{path}: weight {k} has shape {tuple(v.shape)}, the config gives {tuple(own[k].shape)}")
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    if device is not None:
        model.to(device)
    return model, dict(ckpt.get("meta", {}))


def load_models(checkpoint, device=None) -> tuple[nn.Module, nn.Module]:
    """(detector, hourglass) from a checkpoint folder (detector.pt, hourglass.pt) or one of those files."""
    p = Path(checkpoint)
    folder = p if p.is_dir() else p.parent
    if not p.exists():
        raise FileNotFoundError(f"checkpoint {p} does not exist")
    det, _ = load_checkpoint(folder / "detector.pt", kind="detector", device=device)
    hg, _ = load_checkpoint(folder / "hourglass.pt", kind="hourglass", device=device)
    return det, hg


# --------------------------------------------------------------------------- the training loop


@dataclass
class TrainConfig:
    """Plain training settings: steps (optimizer updates), global batch size, peak learning rate (AdamW,
    cosine decay after a short warm-up), weight decay, validation every ``val_every`` steps on at most
    ``max_val`` items, seed, CPU threads, the heatmap loss's foreground weight (hourglass), the weight of the
    soft-argmax coordinate term (hourglass, :func:`helpers.hourglass.soft_argmax_loss`; 0 = heatmaps alone),
    the weight of the box-size term (detector) and whether the network runs channels-last (NHWC; the same
    maths, about 10 % faster on a CPU; the saved weights are the usual layout)."""

    steps: int = 2000
    batch_size: int = 16
    lr: float = 2e-3
    weight_decay: float = 1e-4
    warmup: int = 50
    val_every: int = 100
    seed: int = 0
    threads: int = 2
    max_val: int = 200
    fg_weight: float = 0.0
    size_weight: float = 1.0
    coord_weight: float = 0.0
    channels_last: bool = True


THREADS_POLL_STEPS = 20


def _follow_threads_file(path) -> None:
    """Set torch's CPU threads to the count written in ``path`` (missing or unreadable: unchanged)."""
    try:
        n = int(Path(path).read_text().strip())
    except (OSError, ValueError):
        return
    if n >= 1 and n != torch.get_num_threads():
        torch.set_num_threads(n)


def _write_threads_file(path, n: int) -> None:
    tmp = Path(f"{path}.tmp")
    tmp.write_text(f"{int(n)}\n")
    os.replace(tmp, path)  # a reader never sees a half-written number


def select_device(device=None) -> torch.device:
    """``device`` if given, else CUDA when available, else the CPU."""
    if device is not None:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def _dist_info() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0"))


def _collate(samples: list[dict]) -> dict:
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}


def _step_loss(kind: str, model: nn.Module, batch: dict, device, cfg: TrainConfig | None = None) -> torch.Tensor:
    cfg = cfg or TrainConfig()
    if kind == "hourglass":
        pred = model(batch["image"].to(device))
        loss = heatmap_loss(pred, batch["target"].to(device), batch["weight"].to(device), fg_weight=cfg.fg_weight)
        if cfg.coord_weight:
            loss = loss + cfg.coord_weight * soft_argmax_loss(pred[:, -1], batch["xy_hm"].to(device),
                                                              batch["in_crop"].to(device))
        return loss
    out = model(batch["image"].to(device))
    return detector_loss(out, *(batch[k].to(device) for k in ("heatmap", "size", "offset", "index", "valid")),
                         size_weight=cfg.size_weight)


@torch.no_grad()
def _validate(kind: str, model: nn.Module, ds, device, batch_size: int = 32) -> dict:
    """Mean loss (unweighted heatmap loss for the hourglass) and the task metric: PCK@5px (hourglass, GT boxes)
    or mean IoU / IoU>=0.8 rate (detector)."""
    model.eval()
    losses, metrics = [], []
    for s in range(0, len(ds), batch_size):
        batch = _collate([ds[i] for i in range(s, min(s + batch_size, len(ds)))])
        if kind == "hourglass":
            out = model(batch["image"].to(device))  # one pass for both the loss and the keypoints
            loss = heatmap_loss(out, batch["target"].to(device), batch["weight"].to(device))
            losses.append(float(loss) * len(batch["image"]))
            xyc = decode_heatmaps(out[:, -1], blur_sigma=1.0)
            cfg = ds.config
            for j in range(xyc.shape[0]):
                uv = crop_to_frame(heatmap_to_crop(xyc[j, :, :2], cfg.stride), batch["A"][j].numpy())
                kp = batch["keypoints"][j].numpy()
                vis = kp[:, 2] > 0
                metrics += list(np.linalg.norm(uv[vis] - kp[vis, :2], axis=1))
            continue
        losses.append(float(_step_loss(kind, model, batch, device)) * len(batch["image"]))
        if ds.config.zoom > 0:  # both passes, as predict_frame runs them
            for j in range(len(batch["image"])):
                base, i = (ds.dataset, int(ds.indices[s + j])) if hasattr(ds, "indices") else (ds, s + j)
                d = detect(base.frame(i), model, device)
                metrics.append(box_iou(d["bbox"], batch["bbox"][j].numpy()))
        else:
            out = model(batch["image"].to(device))
            for j in range(out.shape[0]):
                d = decode_detection(out[j:j + 1], ds.config, tuple(batch["scale"][j].tolist()))[0]
                metrics.append(box_iou(d["bbox"], batch["bbox"][j].numpy()))
    model.train()
    m = np.asarray(metrics, dtype=np.float64)
    res = {"val_loss": float(np.sum(losses) / len(ds))}
    if kind == "hourglass":
        res.update(val_pck5=float(np.mean(m <= 5.0)) if m.size else 0.0,
                   val_err_px=float(np.median(m)) if m.size else 0.0)
    else:
        res.update(val_iou=float(np.mean(m)), val_iou80=float(np.mean(m >= 0.8)))
    return res


def _write_csv(path: Path, rows: list[dict]) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = _stdio.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    io.atomic_write_text(path, buf.getvalue(), overwrite=True)


def train_model(kind: str, train_ds, val_ds=None, config: TrainConfig | None = None, out_dir=None,
                model: nn.Module | None = None, device=None, progress: bool = True, overwrite: bool = False,
                rank_state_out: str | None = None, threads_file=None) -> dict:
    """Train the detector or the hourglass; returns {"model", "history" (list of dicts), "best", "checkpoint"}.

    Parameters
    ----------
    kind : "detector" (train_ds a DetectionDataset) or "hourglass" (a KeypointDataset).
    val_ds : validated every ``config.val_every`` steps and at the end (rank 0); the best checkpoint (by
        PCK@5px or by the IoU>=0.8 rate, then mean IoU) is saved as ``out_dir/<kind>.pt``.
    out_dir : where ``<kind>.pt`` and ``<kind>_curves.csv`` go (None: nothing written).
    model : start from these weights (default: a fresh model from the dataset's config).
    rank_state_out : a path with ``{rank}``: every rank writes its final weights there (for tests of DDP).
    threads_file : a text file holding a CPU thread count, re-read every :data:`THREADS_POLL_STEPS` steps;
        ``--jobs 2`` raises it when the other network's process ends and frees its core.

    Under ``torchrun`` (WORLD_SIZE > 1) the process group is set up here (gloo on CPU, nccl on CUDA) and
    every global batch of ``config.batch_size`` is split among the ranks.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}; got {kind!r}")
    cfg = config or TrainConfig()
    rank, world, local_rank = _dist_info()
    distributed = world > 1
    if distributed and not torch.distributed.is_initialized():
        use_cuda = torch.cuda.is_available() and (device is None or str(device).startswith("cuda"))
        torch.distributed.init_process_group("nccl" if use_cuda else "gloo")
    dev = select_device(device)
    if distributed and dev.type == "cuda":
        dev = torch.device("cuda", local_rank)
        torch.cuda.set_device(dev)
    if dev.type == "cpu" and cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    torch.manual_seed(cfg.seed)
    if model is None:
        model = _build(kind, train_ds.config.to_dict())
    model.to(dev).train()
    if cfg.channels_last:
        model.to(memory_format=torch.channels_last)
    net = model
    if distributed:
        net = nn.parallel.DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda" else None)
    out_dir = Path(out_dir) if out_dir is not None else None
    ckpt_path = out_dir / f"{kind}.pt" if out_dir else None
    csv_path = out_dir / f"{kind}_curves.csv" if out_dir else None
    if ckpt_path is not None and rank == 0:
        if ckpt_path.exists() and not overwrite:
            raise FileExistsError(f"{ckpt_path} exists; pass overwrite=True (--overwrite) to replace it")
        out_dir.mkdir(parents=True, exist_ok=True)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)

    warmup = min(cfg.warmup, max(cfg.steps // 10, 1))

    def lr_at(step):
        if step < warmup:
            return cfg.lr * (step + 1) / warmup
        t = (step - warmup) / max(cfg.steps - warmup, 1)
        return cfg.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(t, 1.0))))

    if cfg.batch_size % world:
        raise ValueError(f"batch_size {cfg.batch_size} must be divisible by the {world} processes")
    local_bs = cfg.batch_size // world
    n = len(train_ds)
    order_rng = np.random.default_rng(cfg.seed)
    order, pos, epoch = order_rng.permutation(n), 0, 0
    train_ds.set_epoch(epoch)
    history, best, best_key = [], None, None
    running, t0 = [], time.perf_counter()
    val_sub = None
    if val_ds is not None and len(val_ds) > cfg.max_val:
        val_sub = torch.utils.data.Subset(val_ds, np.linspace(0, len(val_ds) - 1, cfg.max_val).astype(int))
        val_sub.config = val_ds.config
    bar = _progress(range(cfg.steps), desc=f"train {kind}", disable=not progress or rank != 0)
    for step in bar:
        if threads_file is not None and dev.type == "cpu" and step % THREADS_POLL_STEPS == 0:
            _follow_threads_file(threads_file)
        # every rank draws the same global batch and takes its slice, so no sampler state is needed
        idx = []
        while len(idx) < cfg.batch_size:
            if pos >= n:
                epoch += 1
                train_ds.set_epoch(epoch)
                order, pos = order_rng.permutation(n), 0
            take = min(cfg.batch_size - len(idx), n - pos)
            idx += list(order[pos:pos + take])
            pos += take
        batch = _collate([train_ds[int(i)] for i in idx[rank * local_bs:(rank + 1) * local_bs]])
        for g in opt.param_groups:
            g["lr"] = lr_at(step)
        loss = _step_loss(kind, net, batch, dev, cfg)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        running.append(float(loss.detach()))
        last = step == cfg.steps - 1
        if (step + 1) % cfg.val_every == 0 or last:
            row = {"step": step + 1, "epoch": epoch, "lr": lr_at(step), "train_loss": float(np.mean(running)),
                   "time_s": round(time.perf_counter() - t0, 2)}
            running = []
            if rank == 0 and val_ds is not None:
                row.update(_validate(kind, model, val_sub or val_ds, dev))
                key = (row["val_pck5"], -row["val_loss"]) if kind == "hourglass" else (row["val_iou80"], row["val_iou"])
                if best_key is None or key > best_key:
                    best_key, best = key, dict(row)
                    if ckpt_path is not None:
                        save_checkpoint(ckpt_path, model, kind, meta={"best": best, "train": vars(cfg)}, overwrite=True)
            history.append(row)
            if rank == 0 and csv_path is not None:
                _write_csv(csv_path, history)
            if hasattr(bar, "set_postfix"):
                bar.set_postfix({k: round(v, 4) for k, v in row.items() if k.startswith(("train_loss", "val_"))})
    if distributed:
        # BatchNorm running statistics are per process; give every rank rank 0's
        for b in model.buffers():
            torch.distributed.broadcast(b, 0)
        torch.distributed.barrier()
    if rank == 0 and ckpt_path is not None and val_ds is None:
        save_checkpoint(ckpt_path, model, kind, meta={"last": history[-1], "train": vars(cfg)}, overwrite=True)
    if rank_state_out is not None:
        torch.save({k: v.detach().cpu() for k, v in model.state_dict().items()}, str(rank_state_out).format(rank=rank))
    if distributed:
        torch.distributed.destroy_process_group()
    model.eval()
    return {"model": model, "history": history, "best": best, "checkpoint": ckpt_path}


def _ddp_worker(rank: int, world: int, port: int, kwargs: dict) -> None:
    """Entry point of one process in :func:`train_distributed` (torch.multiprocessing spawn)."""
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    kwargs = dict(kwargs)
    ds = kwargs.pop("dataset_factory")()
    train_model(kwargs.pop("kind"), ds, **kwargs)


def train_distributed(world: int, kind: str, dataset_factory, port: int = 29533, **kwargs) -> None:
    """Run :func:`train_model` in ``world`` CPU processes (gloo) on one machine, as ``torchrun`` would.

    ``dataset_factory`` is a picklable callable building the training dataset in each process.
    """
    import torch.multiprocessing as mp

    mp.start_processes(_ddp_worker, args=(world, port, dict(kwargs, kind=kind, dataset_factory=dataset_factory)),
                       nprocs=world, join=True, start_method="spawn")


# --------------------------------------------------------------------------- prediction and evaluation


@torch.no_grad()
def predict_frame(img: np.ndarray, detector: nn.Module, hourglass: nn.Module, device=None,
                  return_heatmaps: bool = False) -> dict:
    """Detector box, then hourglass keypoints, for one RGB frame (H, W, 3) uint8.

    Returns {"bbox": [x, y, w, h] frame px, "score", "keypoints": (K, 3) u, v frame px and confidence,
    "A": (2, 3) frame->crop affine} (+ "heatmaps" (S, K, h, h) with ``return_heatmaps``).
    """
    dev = next(detector.parameters()).device if device is None else torch.device(device)
    hc = hourglass.config
    det = detect(img, detector, dev)
    A = square_crop(det["bbox"], hc.in_size, hc.margin) if min(det["bbox"][2:]) > 0 else None
    if A is None:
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


def _scene_frame_ids(scene: Path) -> list[int]:
    rgb = scene / "rgb"
    if not rgb.is_dir():
        raise FileNotFoundError(f"{rgb} does not exist: {scene} has no images")
    ids = sorted(int(p.stem) for p in rgb.iterdir() if p.stem.isdigit() and p.suffix.lower() in
                 (".png", ".jpg", ".jpeg", ".tif"))
    if not ids:
        raise ValueError(f"{rgb} has no frames named NNNNNN.png")
    return ids


def predict_scene(scene_dir, checkpoint_dir_or_file, device=None, frame_ids=None, progress: bool = False) -> dict:
    """Run detector + hourglass on every frame of a scene folder (its rgb/ images).

    Returns {frame_id: {"bbox": [x, y, w, h], "score": float, "keypoints": (K, 3) u, v, confidence, "obj_id"}}.
    ``checkpoint_dir_or_file``: a folder with detector.pt and hourglass.pt, or one of those files.
    """
    scene = Path(scene_dir)
    ids = _scene_frame_ids(scene) if frame_ids is None else [int(f) for f in frame_ids]
    dev = select_device(device)
    det, hg = load_models(checkpoint_dir_or_file, device=dev)
    det, hg = fuse_conv_bn(det), fuse_conv_bn(hg)
    out = {}
    for fid in _progress(ids, desc=f"predict {scene.name}", disable=not progress):
        p = _rgb_path(scene, fid)
        r = predict_frame(io.read_image(p), det, hg, device=dev)
        r.pop("A")
        out[fid] = r
    return out


def pck(errors, thresholds) -> np.ndarray:
    """Fraction of errors (px) at or below each threshold (px): (T,)."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    t = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    if e.size == 0:
        return np.zeros_like(t)
    return (e[None, :] <= t[:, None]).mean(1)


def evaluate_scene(scene_dir, predictions: dict, obj_id: int = 1) -> dict:
    """Compare predictions (from :func:`predict_scene`) with the scene's labels.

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


# --------------------------------------------------------------------------- curves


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


# --------------------------------------------------------------------------- command line

#: Settings of the shipped checkpoints (``--preset samples``); quick mode shrinks the step counts only (and runs
#: no "continue" phase). Each "continue" phase restarts warm-up + cosine decay from the previous phase's best weights.
SAMPLE_PRESET = {
    "hourglass": {"model": {"features": 64, "depth": 4, "stride": 4, "in_size": 128, "sigma": 2.0, "margin": 1.25},
                  "train": {"steps": 4800, "batch_size": 8, "lr": 3e-3, "val_every": 500, "threads": 1,
                            "max_val": 100, "fg_weight": 10.0},
                  # crop geometry (CropAugment); {} = its defaults. Wider turns (45 or 180 deg) with shear and
                  # stretch scored no better on BG1 + BG2 in the same time (README); nor did stride-2 heatmaps
                  # from the upsampling head (body_stride 4). 4 800 steps: the most that fit the 30 minutes
                  # (one thread beside the detector, both once the detector is done).
                  "augment": {}},
    # the detector learns from the real frames and 600 of the composites: with all 2 000 its boxes on BG2 were
    # worse (IoU >= 0.8 on 91 % of frames instead of 99 %)
    "detector": {"model": {"width": 16, "stride": 4, "in_w": 160, "in_h": 120, "zoom": 1.8}, "n_composites": 600,
                 "train": {"steps": 1200, "batch_size": 16, "lr": 3e-3, "val_every": 200, "threads": 1,
                           "max_val": 100, "size_weight": 5.0},
                 "continue": [{"steps": 2000, "lr": 1.5e-3}, {"steps": 2200, "lr": 1e-3}]},
    "quick_steps": 6,
    "train_scenes": ["train_a", "train_b", "train_c"],
    "val_scenes": ["val_bg1", "val_bg2"],
    # composites (python -m helpers composite): count (the paper's 2 000), background source, cut-outs drawn from
    # (every training frame of the full samples: each composite can show any of their views)
    "composites": {"n": 2000, "n_quick": 24, "backgrounds": "skimage", "max_cutouts": 900},
}


def preset_items(real: list, dr: list, n_composites: int) -> list:
    """All real items and the first ``n_composites`` of the composites (all of them when there are fewer), for a
    network of the preset that learns from fewer composites than the other (``--dr-fraction`` overrides it)."""
    if int(n_composites) < 0:
        raise ValueError(f"n_composites must be >= 0; got {n_composites}")
    return list(real) + list(dr[:int(n_composites)])


def _composite_scenes(args) -> list[Path]:
    return [Path(p) for p in (args.composites or [])]


def _train_both(kinds, train_scenes, comp_scenes, val_scenes, out, args, preset: dict | None) -> int:
    preset = preset or {}
    real = read_labelled_frames(train_scenes, obj_id=args.obj_id, source="real")
    dr = read_labelled_frames(comp_scenes, n_keypoints=real[0].keypoints.shape[0], obj_id=args.obj_id,
                              source="dr") if comp_scenes else []
    items = mix_items(real, dr, args.dr_fraction, args.n_total, seed=args.seed)
    val = read_labelled_frames(val_scenes, n_keypoints=real[0].keypoints.shape[0], obj_id=args.obj_id) \
        if val_scenes else None
    K = real[0].keypoints.shape[0]
    print(f"training on {len(items)} frames ({len(real)} real, {len(dr)} composites available), "
          f"validating on {len(val) if val else 0}")
    for kind in kinds:
        p = preset.get(kind, {})
        kind_items = items
        if "n_composites" in p and args.dr_fraction is None:
            kind_items = preset_items(real, dr, p["n_composites"])
            print(f"{kind}: {len(real)} real frames + {len(kind_items) - len(real)} of the composites")
        tc = dict(p.get("train", {}))
        for k in ("steps", "batch_size", "lr", "val_every", "seed", "threads"):  # command-line overrides
            v = getattr(args, k, None)
            if v is not None:
                tc[k] = v
        if QUICK and preset and args.steps is None:
            tc["steps"] = preset.get("quick_steps", 6)
            tc["val_every"] = tc["steps"]
        tcfg = TrainConfig(**tc)
        mc = dict(p.get("model", {}), obj_id=args.obj_id)
        if kind == "hourglass":
            hc = HourglassConfig(n_keypoints=K, **mc)
            aug = {k: tuple(v) if isinstance(v, list) else v for k, v in p.get("augment", {}).items()}
            tr = KeypointDataset(kind_items, hc, augment=True, seed=tcfg.seed, progress=True,
                                 geometry=CropAugment(**aug))
            va = KeypointDataset(val, hc, augment=False, progress=True) if val else None
        else:
            dc = DetectorConfig(**mc)
            tr = DetectionDataset(kind_items, dc, augment=True, seed=tcfg.seed, progress=True)
            va = DetectionDataset(val, dc, augment=False, progress=True) if val else None
        init = None
        if getattr(args, "init", None) is not None:
            src = args.init / f"{kind}.pt" if args.init.is_dir() else args.init
            init, _ = load_checkpoint(src, kind=kind, expect=tr.config.to_dict())
            init.train()
            print(f"{kind}: starting from the weights of {src}")
        # the preset's later phases restart the schedule from the previous phase's best weights (warm restarts)
        phases = [tcfg]
        if preset and args.steps is None and not QUICK:
            phases += [replace(tcfg, **ph) for ph in p.get("continue", [])]
        history, t_all = [], time.perf_counter()
        for i, ph in enumerate(phases):
            if i:
                init, _ = load_checkpoint(Path(out) / f"{kind}.pt", kind=kind)
                init.train()
            res = train_model(kind, tr, va, ph, out_dir=out, model=init, device=args.device,
                              overwrite=args.overwrite or i > 0, threads_file=getattr(args, "threads_file", None))
            step0 = history[-1]["step"] if history else 0
            t0 = history[-1]["time_s"] if history else 0.0
            history += [dict(r, step=r["step"] + step0, time_s=round(r["time_s"] + t0, 2), phase=i + 1)
                        for r in res["history"]]
            print(f"{kind} phase {i + 1}/{len(phases)}: {ph.steps} steps; best {res['best']}")
        if len(phases) > 1 and out is not None:
            _write_csv(Path(out) / f"{kind}_curves.csv", history)
        print(f"{kind}: {sum(ph.steps for ph in phases)} steps in {time.perf_counter() - t_all:.0f} s -> "
              f"{res['checkpoint']}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m helpers train``: train the detector and/or the hourglass on labelled scene folders."""
    ap = argparse.ArgumentParser(prog="python -m helpers train", description=main.__doc__)
    ap.add_argument("--preset", choices=["samples"], help="samples: the shipped models, on data_samples/generated")
    ap.add_argument("--kind", choices=["detector", "hourglass", "both"], default="both")
    ap.add_argument("--train", nargs="+", type=Path, help="labelled scene folders (real frames)")
    ap.add_argument("--composites", nargs="+", type=Path, help="composite (domain-randomised) scene folders")
    ap.add_argument("--no-composites", action="store_true", help="--preset samples: train on real frames only")
    ap.add_argument("--dr-fraction", type=float, help="fraction of composites in the mix (default: all of both)")
    ap.add_argument("--n-total", type=int, help="dataset size with --dr-fraction")
    ap.add_argument("--val", nargs="+", type=Path, help="validation scene folders")
    ap.add_argument("--out", type=Path, required=True, help="folder for <kind>.pt and <kind>_curves.csv")
    ap.add_argument("--steps", type=int)
    ap.add_argument("--batch-size", type=int)
    ap.add_argument("--lr", type=float)
    ap.add_argument("--val-every", type=int)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--threads", type=int, help="torch CPU threads (default 2)")
    ap.add_argument("--device", help="cpu, cuda, cuda:1 (default: CUDA when available)")
    ap.add_argument("--obj-id", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=None,
                    help="--preset with both kinds: 2 (the default there) trains the two networks at once in two "
                    "processes of one thread each, which uses a shared 2-core CPU better than one process")
    ap.add_argument("--threads-file", type=Path, help="a file with a CPU thread count, followed while training "
                    "(--jobs 2 passes one to each process and raises it when the other process ends)")
    ap.add_argument("--init", type=Path, help="start from these weights (a checkpoint folder or file) of the same "
                    "configuration, e.g. to train a shipped model further")
    ap.add_argument("--overwrite", action="store_true")
    args = ap.parse_args(argv)
    kinds = ["detector", "hourglass"] if args.kind == "both" else [args.kind]
    if args.seed is None:
        args.seed = 0
    if args.preset == "samples":
        missing = [GENERATED / s for s in SAMPLE_PRESET["train_scenes"] + SAMPLE_PRESET["val_scenes"]
                   if not (GENERATED / s).is_dir()]
        if missing:
            raise FileNotFoundError(f"{missing[0]} does not exist: run `python -m helpers samples` first")
        train = args.train or [GENERATED / s for s in SAMPLE_PRESET["train_scenes"]]
        val = args.val or [GENERATED / s for s in SAMPLE_PRESET["val_scenes"]]
        comps = _composite_scenes(args)
        if not comps and not args.no_composites:
            comps = _sample_composites(train)
        if len(kinds) > 1 and (args.jobs or 2) > 1:
            return _train_parallel(kinds, comps, argv if argv is not None else sys.argv[2:])
        return _train_both(kinds, train, comps, val, args.out, args, SAMPLE_PRESET)
    if not args.train:
        raise ValueError("give --train SCENE [SCENE ...] (or --preset samples)")
    return _train_both(kinds, args.train, _composite_scenes(args), args.val or [], args.out, args, None)


def _train_parallel(kinds, comps, argv) -> int:
    """Run ``python -m helpers train ... --kind K --jobs 1`` for each kind at once; fail if any fails."""
    argv = [a for a in argv if a not in ("--jobs",)]
    clean, skip = [], False
    for a in argv:  # drop --jobs N and --kind K, they are set per child
        if skip:
            skip = False
            continue
        if a in ("--jobs", "--kind"):
            skip = True
            continue
        if a.startswith(("--jobs=", "--kind=")):
            continue
        clean.append(a)
    if comps and "--composites" not in clean:
        clean += ["--composites", *map(str, comps)]
    threads = _preset_threads(clean)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="helpers-train-") as tmp:
        files = {k: Path(tmp) / f"{k}.threads" for k in kinds}
        procs = {}
        for k in kinds:
            _write_threads_file(files[k], threads[k])
            procs[k] = subprocess.Popen([sys.executable, "-m", "helpers", "train", *clean, "--kind", k, "--jobs",
                                         "1", "--threads-file", str(files[k])])
        codes, running = {}, set(kinds)
        while running:
            time.sleep(0.5)
            for k in sorted(running):
                if procs[k].poll() is None:
                    continue
                running.discard(k)
                codes[k] = procs[k].returncode
                if codes[k] == 0 and running:  # hand the finished process's threads to one still running
                    heir = sorted(running, key=lambda r: kinds.index(r))[-1]
                    threads[heir] += threads[k]
                    _write_threads_file(files[heir], threads[heir])
                    print(f"{k} done after {time.perf_counter() - t0:.0f} s; {heir} now uses {threads[heir]} threads",
                          flush=True)
    codes = [codes[k] for k in kinds]
    print(f"trained {', '.join(kinds)} in parallel in {time.perf_counter() - t0:.0f} s; exit codes {codes}")
    return max(codes)


def _preset_threads(argv: list[str]) -> dict:
    """Threads each network of the preset starts with: --threads from the command line, else the preset's."""
    given = None
    for i, a in enumerate(argv):
        if a == "--threads" and i + 1 < len(argv):
            given = int(argv[i + 1])
        elif a.startswith("--threads="):
            given = int(a.split("=", 1)[1])
    return {k: given or int(SAMPLE_PRESET[k]["train"].get("threads", 1)) for k in ("detector", "hourglass")}


def _sample_composites(train_scenes) -> list[Path]:
    """Composite scene for the preset: an existing ``GENERATED/composites`` or one made by the composite step.

    The composite step runs as its own command line (``python -m helpers composite``), so this module does not
    import it; when that step is not available the preset trains on the real frames alone and says so.
    """
    c = SAMPLE_PRESET["composites"]
    n = c["n_quick"] if QUICK else c["n"]
    out = GENERATED.parent / f"composites_{GENERATED.name}"  # beside the rendered videos, also git-ignored
    # made from these renders (their manifest), so re-rendered videos get new composites
    done = GENERATED / ".complete"
    made_from = {"n": n, "max_cutouts": c["max_cutouts"], "samples": io.read_json(done) if done.is_file() else None,
                 "scenes": [Path(s).name for s in train_scenes]}
    stamp = out / ".made_from.json"
    if (out / "scene_kpts.json").is_file() and stamp.is_file() and io.read_json(stamp) == made_from:
        return [out]
    cmd = [sys.executable, "-m", "helpers", "composite", *map(str, train_scenes), "--backgrounds", c["backgrounds"],
           "--n", str(n), "--max-cutouts", str(c["max_cutouts"]), "--seed", "0", "--out", str(out), "--overwrite"]
    print("making composites: " + " ".join(cmd[1:]))
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.TimeoutExpired) as e:
        print(f"composites not made ({e}); training on real frames only")
        return []
    if r.returncode != 0 or not (out / "scene_kpts.json").is_file():
        print(f"composites not made (`{' '.join(cmd[1:])}` exited {r.returncode}: {r.stderr.strip()[-300:]}); "
              "training on real frames only")
        return []
    io.write_json(stamp, made_from, overwrite=True)
    return [out]


def main_predict(argv: list[str] | None = None) -> int:
    """``python -m helpers predict SCENE --checkpoint C --out OUT``: boxes and keypoints for every frame.

    Writes the scene_kpts.json format: per frame [{"obj_id", "keypoints": [[u, v, visible]], "confidence": [...],
    "bbox": [x, y, w, h], "score"}], visible = confidence >= --min-confidence.
    """
    ap = argparse.ArgumentParser(prog="python -m helpers predict", description=main_predict.__doc__)
    ap.add_argument("scene", type=Path, help="scene folder with rgb/")
    ap.add_argument("--checkpoint", type=Path, required=True, help="folder with detector.pt and hourglass.pt")
    ap.add_argument("--out", type=Path, required=True, help="output .json file, or a folder for scene_kpts.json")
    ap.add_argument("--min-confidence", type=float, default=0.3)
    ap.add_argument("--device")
    ap.add_argument("--overwrite", action="store_true")
    args = ap.parse_args(argv)
    out = args.out if args.out.suffix == ".json" else args.out / "scene_kpts.json"
    if out.exists() and not args.overwrite:
        raise FileExistsError(f"{out} exists; pass --overwrite to replace it")
    preds = predict_scene(args.scene, args.checkpoint, device=args.device, progress=True)
    rows = {}
    for fid, p in preds.items():
        kp = np.asarray(p["keypoints"])
        rows[fid] = [{
            "obj_id": int(p["obj_id"]),
            "keypoints": np.c_[kp[:, :2], (kp[:, 2] >= args.min_confidence).astype(float)],
            "confidence": [round(float(c), 4) for c in kp[:, 2]],
            "bbox": [round(float(b), 2) for b in p["bbox"]],
            "score": round(float(p["score"]), 4),
        }]
    out.parent.mkdir(parents=True, exist_ok=True)
    io.write_scene_kpts(out, rows, overwrite=args.overwrite)
    print(f"wrote {out} ({len(rows)} frames)")
    return 0



# --------------------------------------------------------------------------- a toy scene for tests and demos


def make_toy_scene(root, n_frames: int = 8, n_keypoints: int = 20, size=(320, 240), seed: int = 0,
                   overwrite: bool = False) -> Path:
    """Write a small BOP-like labelled scene: a four-coloured square on a textured background.

    Each frame places the square with a random 2D rotation, scale and position; its ``n_keypoints`` keypoints
    are fixed points of the square (corners first), so labels are exact. Writes rgb/, scene_kpts.json,
    scene_gt_info.json (bbox_obj = bbox_visib) under ``root`` and returns ``root``. For tests and for trying the
    training loop without rendered data; not a substitute for the twin.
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
        # object coordinates of every pixel -> quadrant colours
        rel = np.stack([xx - c[0], yy - c[1]], -1) @ R / side
        inside = (np.abs(rel) <= 0.5).all(-1)
        colours = np.array([[230, 40, 40], [40, 200, 40], [40, 60, 230], [240, 220, 30]], dtype=np.uint8)
        quad = (rel[..., 0] > 0).astype(int) + 2 * (rel[..., 1] > 0).astype(int)
        img[inside] = colours[quad[inside]]
        uv = obj_pts @ R.T * side + c
        vis = ((uv >= 0) & (uv <= [W - 1, H - 1])).all(1)
        kpts[fid] = [{"obj_id": 1, "keypoints": np.c_[uv, vis.astype(float)]}]
        ys, xs = np.nonzero(inside)
        box = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
        info[fid] = [{"bbox_obj": box, "bbox_visib": box, "px_count_visib": int(inside.sum()), "visib_fract": 1.0}]
        io.write_image(root / "rgb" / f"{fid:06d}.png", img, overwrite=overwrite)
    io.write_scene_kpts(root / "scene_kpts.json", kpts, overwrite=overwrite)
    io.write_scene_gt_info(root / "scene_gt_info.json", info, overwrite=overwrite)
    return root
