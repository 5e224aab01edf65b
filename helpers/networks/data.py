"""Labelled frames and the two training datasets: square crops with Gaussian targets (hourglass) and downscaled
frames with centre targets (detector).

Data: BOP-like scene folders with ``rgb/``, ``scene_kpts.json`` (keypoints u, v, visible) and
``scene_gt_info.json`` (``bbox_visib``), the labelled videos and the domain-randomized composites alike, mixed in
any proportion (:func:`mix_items`, the paper's real:DR experiment, Section IV). Frames are read once and cached at
the resolution training needs; augmentation is applied on the fly with a generator seeded by (seed, epoch,
index), so a run is reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm.auto import tqdm

from ..core import io
from .detector import (
    DetectorConfig,
    crop_image,
    detector_input,
    detector_targets,
    frame_to_crop,
    image_to_tensor,
    square_crop,
    window_input,
    zoom_window,
)
from .hourglass import HourglassConfig, crop_to_heatmap, gaussian_heatmaps

__all__ = [
    "LabelledFrame",
    "read_labelled_frames",
    "rgb_path",
    "scene_frame_ids",
    "mix_items",
    "color_jitter",
    "CropAugment",
    "KeypointDataset",
    "DetectionDataset",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif")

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


def rgb_path(scene, frame_id: int) -> Path:
    """The image ``scene/rgb/NNNNNN.<ext>`` of a frame (png, jpg, jpeg or tif; png when none exists)."""
    scene = Path(scene)
    for ext in IMAGE_SUFFIXES:
        p = scene / "rgb" / f"{int(frame_id):06d}{ext}"
        if p.is_file():
            return p
    return scene / "rgb" / f"{int(frame_id):06d}.png"


def scene_frame_ids(scene) -> list[int]:
    """Sorted ids of the frames in ``scene/rgb`` (files named NNNNNN.png / .jpg / ...)."""
    rgb = Path(scene) / "rgb"
    if not rgb.is_dir():
        raise FileNotFoundError(f"{rgb} does not exist: {scene} has no images")
    ids = sorted(int(p.stem) for p in rgb.iterdir() if p.stem.isdigit() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not ids:
        raise ValueError(f"{rgb} has no frames named NNNNNN.png")
    return ids


def read_labelled_frames(scenes, n_keypoints: int | None = None, obj_id: int = 1,
                         min_visible: int = 1) -> list[LabelledFrame]:
    """Every labelled instance of ``obj_id`` in the scene folders ``scenes`` (rgb/, scene_kpts.json and
    scene_gt_info.json, instance order shared), in order.

    n_keypoints: the expected keypoint count (default: the first label's). Instances with fewer than
    ``min_visible`` visible keypoints, or an empty visible box, are left out.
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
                rgb = rgb_path(scene, fid)
                if not rgb.is_file():
                    raise FileNotFoundError(f"{rgb} does not exist: {kp_path} labels frame {fid}, its image is missing")
                items.append(LabelledFrame(scene, fid, kp, bbox, rgb, obj_id))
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


def color_jitter(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Brightness, contrast, per-channel gain, Gaussian noise and (sometimes) blur on a uint8 RGB image (H, W, 3)."""
    x = img.astype(np.float32)
    mean = x.mean()
    contrast = 1 + rng.uniform(-0.3, 0.3)
    gain = (1 + rng.uniform(-0.25, 0.25)) * (1 + rng.uniform(-0.1, 0.1, 3))
    x = ((x - mean) * contrast + mean) * gain.astype(np.float32)
    if rng.random() < 0.3:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.5, 1.2))
    x += rng.normal(0, rng.uniform(0, 6), x.shape).astype(np.float32)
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
        for k, i in tqdm(list(first.items()), desc=desc, disable=not progress, leave=False):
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
    (min, max), centre shift up to +-``shift`` of the side."""

    rotation_deg: float = 20.0
    scale: tuple[float, float] = (0.8, 1.25)
    shift: float = 0.08

    def __post_init__(self):
        if not 0 < self.scale[0] <= self.scale[1]:
            raise ValueError(f"CropAugment.scale must be (min, max) with 0 < min <= max; got {self.scale}")
        for name in ("rotation_deg", "shift"):
            if getattr(self, name) < 0:
                raise ValueError(f"CropAugment.{name} must be >= 0; got {getattr(self, name)}")


class KeypointDataset(_CachedDataset):
    """Square crops around each labelled box, with Gaussian target heatmaps, for the hourglass.

    ``__getitem__`` returns {"image": (3, S, S) float in [0, 1], "target": (K, h, h), "A": (2, 3) frame->crop
    affine, "keypoints": (K, 3) frame labels}. With ``augment`` the crop is zoomed, shifted and rotated as
    ``geometry`` (a :class:`CropAugment`) says, and color-jittered, which also trains the network for a
    detector's imprecise boxes.
    """

    CACHE_FACTOR = 2.6  # cached region side / longer box side: room for zoom-out, shift and rotation

    def __init__(self, items, config: HourglassConfig, augment: bool = True, seed: int = 0, progress: bool = False,
                 geometry: CropAugment | None = None):
        self.config = config
        self.geometry = geometry or CropAugment()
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
        return square_crop(
            it.bbox, self.config.in_size, self.config.margin, rotation=np.deg2rad(rng.uniform(-1, 1) * g.rotation_deg),
            scale=float(np.exp(rng.uniform(np.log(g.scale[0]), np.log(g.scale[1])))),
            shift=tuple(rng.uniform(-g.shift, g.shift, 2)),
        )

    def __getitem__(self, index: int) -> dict:
        c = self.config
        it = self.items[index]
        cached, A_cache = self._cache[self._keys[index]]
        A = self.crop_affine(index)
        # crop = A o A_cache^-1 applied to the cached region
        M = np.vstack([A, [0, 0, 1]]) @ np.linalg.inv(np.vstack([A_cache, [0, 0, 1]]))
        img = crop_image(cached, M[:2], c.in_size)
        if self.augment:
            img = color_jitter(img, self._rng(index + 7919 * 1000003))
        uv = frame_to_crop(it.keypoints[:, :2], A)
        # hidden (self-occluded) keypoints inside the crop get a target too, as labelled joints do in human-pose
        # training; what PCK scores is the visible ones
        in_crop = (uv >= -0.5).all(1) & (uv <= c.in_size - 0.5).all(1)
        target = gaussian_heatmaps(crop_to_heatmap(uv, c.stride), in_crop, c.heatmap_size, c.sigma)
        return {
            "image": image_to_tensor(img),
            "target": torch.from_numpy(target),
            "A": torch.from_numpy(A),
            "keypoints": torch.from_numpy(it.keypoints),
        }


class DetectionDataset(_CachedDataset):
    """Downscaled full frames with CenterNet targets for the detector.

    ``__getitem__`` returns {"image": (3, in_h, in_w), "heatmap", "size", "offset", "index", "valid",
    "bbox": (4,) frame box, "scale": (2,) sx, sy}. With ``augment``: on 60 % of the samples a zoom x0.8-1.25
    about the centre and a shift of up to 15 % of the frame, and color jitter on all. With ``config.zoom`` > 0,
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
            small = color_jitter(small, self._rng(index + 7919 * 1000003))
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

