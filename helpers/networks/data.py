"""Labelled frames and the two training datasets: square crops with Gaussian targets (hourglass) and downscaled
frames with centre targets (detector), each frame as it is labelled.

Data: BOP-like scene folders with ``rgb/``, ``scene_kpts.json`` (keypoints u, v, visible) and
``scene_gt_info.json`` (``bbox_visib``), the labelled videos and the composites alike, mixed in any proportion
(:func:`mix_items`, the paper's real:DR experiment, Section IV). Frames are read once and cached at the resolution
training needs. The augmented datasets that the training command line uses are subclasses (:mod:`.augment`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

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
)
from .hourglass import HourglassConfig, crop_to_heatmap, gaussian_heatmaps

__all__ = ["LabelledFrame", "read_labelled_frames", "rgb_path", "scene_frame_ids", "mix_items", "KeypointDataset",
           "DetectionDataset"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif")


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


def read_labelled_frames(scenes, n_keypoints: int | None = None, obj_id: int = 1) -> list[LabelledFrame]:
    """Every labelled instance of ``obj_id`` in the scene folders ``scenes`` (rgb/, scene_kpts.json and
    scene_gt_info.json, instance order shared), in order.

    n_keypoints: the expected keypoint count (default: the first label's). Instances without a visible keypoint,
    or with an empty visible box, are left out.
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
        kpts, info = io.read_scene_kpts(kp_path), io.read_scene_gt_info(info_path)
        for fid, rows in kpts.items():
            for inst, row in enumerate(rows):
                if row["obj_id"] != obj_id:
                    continue
                kp = np.asarray(row["keypoints"], dtype=np.float64)
                if n_keypoints is None:
                    n_keypoints = kp.shape[0]
                if kp.shape[0] != n_keypoints:
                    raise ValueError(f"{kp_path}: frame {fid} has {kp.shape[0]} keypoints; expected {n_keypoints} "
                                     "(the model's / the other scenes' count)")
                if fid not in info or inst >= len(info[fid]):
                    raise ValueError(f"{info_path}: frame {fid} instance {inst} has keypoints but no box")
                bbox = np.asarray(info[fid][inst]["bbox_visib"], dtype=np.float64)
                if bbox[2] <= 0 or bbox[3] <= 0 or not (kp[:, 2] > 0).any():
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
    rng = np.random.default_rng(seed)
    out = []
    for pool, n, name in ((real, n_total - n_dr, "real"), (dr, n_dr, "DR")):
        if n == 0:
            continue
        if not pool:
            raise ValueError(f"dr_fraction {dr_fraction} asks for {n} {name} items but there are none")
        reps = [rng.permutation(len(pool)) for _ in range(int(math.ceil(n / len(pool))))]
        out += [pool[i] for i in np.concatenate(reps)[:n]]
    return out


class _CachedDataset(torch.utils.data.Dataset):
    def __init__(self, items, progress: bool, desc: str):
        if len(items) == 0:
            raise ValueError("the dataset is empty (no labelled frames)")
        self.items = list(items)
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
        """The pass over the data the training loop is in (an augmented dataset draws anew each epoch)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)


class KeypointDataset(_CachedDataset):
    """Square crops around each labelled box, with Gaussian target heatmaps, for the hourglass.

    ``__getitem__`` returns {"image": (3, S, S) float in [0, 1], "target": (K, h, h), "A": (2, 3) frame->crop
    affine, "keypoints": (K, 3) frame labels}: the crop of :func:`~helpers.networks.detector.square_crop` at the
    labelled box.
    """

    #: cached region side / longer box side: room for the augmented crops' zoom-out, shift and rotation
    CACHE_FACTOR = 2.6

    def __init__(self, items, config: HourglassConfig, progress: bool = False):
        self.config = config
        self.cache_px = int(round(config.in_size * self.CACHE_FACTOR / config.margin / 16) * 16)
        super().__init__(items, progress, "caching keypoint crops")
        for it in self.items:
            if it.keypoints.shape[0] != config.n_keypoints:
                raise ValueError(f"{it.scene / 'scene_kpts.json'}: frame {it.frame_id} has {it.keypoints.shape[0]} "
                                 f"keypoints; the model has {config.n_keypoints}")

    def _prepare(self, it: LabelledFrame):
        A = square_crop(it.bbox, self.cache_px, margin=self.CACHE_FACTOR)
        return crop_image(io.read_image(it.rgb_path), A, self.cache_px), A

    def crop(self, index: int, A: np.ndarray) -> np.ndarray:
        """The crop (S, S, 3) uint8 of item ``index`` by the frame->crop affine ``A`` (2, 3), from its cached region."""
        cached, A_cache = self._cache[self._keys[index]]
        # crop = A o A_cache^-1 applied to the cached region
        M = np.vstack([A, [0, 0, 1]]) @ np.linalg.inv(np.vstack([A_cache, [0, 0, 1]]))
        return crop_image(cached, M[:2], self.config.in_size)

    def sample(self, index: int, img: np.ndarray, A: np.ndarray) -> dict:
        """The training sample of item ``index`` (see the class) from its crop ``img`` by the affine ``A``."""
        c = self.config
        it = self.items[index]
        uv = frame_to_crop(it.keypoints[:, :2], A)
        # hidden (self-occluded) keypoints inside the crop get a target too, as labelled joints do in human-pose
        # training; what PCK scores is the visible ones
        in_crop = (uv >= -0.5).all(1) & (uv <= c.in_size - 0.5).all(1)
        target = gaussian_heatmaps(crop_to_heatmap(uv, c.stride), in_crop, c.heatmap_size, c.sigma)
        return {"image": image_to_tensor(img), "target": torch.from_numpy(target), "A": torch.from_numpy(A),
                "keypoints": torch.from_numpy(it.keypoints)}

    def __getitem__(self, index: int) -> dict:
        c = self.config
        A = square_crop(self.items[index].bbox, c.in_size, c.margin)  # frame -> crop
        return self.sample(index, self.crop(index, A), A)


class DetectionDataset(_CachedDataset):
    """Downscaled full frames with CenterNet targets for the detector.

    ``__getitem__`` returns {"image": (3, in_h, in_w), "heatmap", "size", "offset", "index", "valid",
    "bbox": (4,) frame box, "scale": (2,) sx, sy}: the whole frame resized to the detector's input.
    """

    def __init__(self, items, config: DetectorConfig, progress: bool = False):
        self.config = config
        super().__init__(items, progress, "caching detector frames")

    def _prepare(self, it: LabelledFrame):
        img = io.read_image(it.rgb_path)
        small, scale = detector_input(img, self.config)
        # a detector's second pass (config.zoom > 0) needs the full frame (kept only then: ~1 MB a frame)
        return small, scale, (img if self.config.zoom > 0 else None)

    def frame(self, index: int) -> np.ndarray:
        """The full frame of item ``index`` (cached when ``config.zoom`` > 0, else read from disk)."""
        full = self._cache[self._keys[index]][2]
        return full if full is not None else io.read_image(self.items[index].rgb_path)

    def input_and_box(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The cached detector input (in_h, in_w, 3) uint8 of item ``index`` and its box (x, y, w, h) in input px."""
        small, (sx, sy), _ = self._cache[self._keys[index]]
        x, y, w, h = self.items[index].bbox
        return small, np.array([x * sx, y * sy, w * sx, h * sy])  # frame -> detector-input px (pixel edges scale)

    def sample(self, index: int, small: np.ndarray, box) -> dict:
        """The training sample of item ``index`` (see the class) from a detector input ``small`` (in_h, in_w, 3)
        showing the box ``box`` (x, y, w, h, input px)."""
        t = detector_targets(box, self.config)
        if box[2] < 1 or box[3] < 1:
            t["valid"] = False
            t["heatmap"][:] = 0
        sx, sy = self._cache[self._keys[index]][1]
        targets = {k: torch.from_numpy(t[k]) for k in ("heatmap", "size", "offset", "index")}
        return {"image": image_to_tensor(small), **targets, "valid": torch.tensor(t["valid"]),
                "bbox": torch.from_numpy(np.asarray(self.items[index].bbox, dtype=np.float64)),
                "scale": torch.tensor([sx, sy], dtype=torch.float64)}

    def __getitem__(self, index: int) -> dict:
        return self.sample(index, *self.input_and_box(index))
