"""A small single-object detector (the paper's "YOLO" stage, Section III-A) and the square crop it feeds.

CenterNet-style (Zhou et al., "Objects as Points", 2019), sized for a CPU: the frame resized to ``in_w x in_h``
gives, at 1/``stride`` of that size, a centre heatmap, the box size (log w, log h in input px) and the sub-cell
offset of the centre; the highest peak is the detection and its value the score. Trained from scratch on the
keypoint labels' boxes (``bbox_visib``). :func:`square_crop` gives the affine map of the hourglass's square crop.
Pixel centres are integers (OpenCV's convention); a BOP box ``(x, y, w, h)`` covers pixel centres x .. x + w - 1.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["DetectorConfig", "CenterNet", "box_center_side", "square_crop", "crop_image", "crop_to_frame",
           "frame_to_crop", "detector_input", "image_to_tensor", "run_detector", "detect", "detector_targets",
           "detector_loss", "decode_detection"]

RGB_MEAN = (0.485, 0.456, 0.406)
RGB_STD = (0.229, 0.224, 0.225)


@dataclass
class DetectorConfig:
    """Plain settings of a :class:`CenterNet`; stored in checkpoints as a dict.

    in_w, in_h: the input size the frame is resized to (px). stride: input px per output cell. width: channels of
    the first layer. zoom: 0 = one pass over the whole frame; >= 1 = a second pass over the window ``zoom`` x the
    first box (beyond the paper, :func:`~helpers.networks.zoom.detect_zoomed`).
    """

    in_w: int = 160
    in_h: int = 120
    stride: int = 4
    width: int = 16
    obj_id: int = 1
    zoom: float = 1.8

    def __post_init__(self):
        if self.stride not in (2, 4):
            raise ValueError(f"DetectorConfig.stride must be 2 or 4; got {self.stride}")
        for name in ("in_w", "in_h"):
            if int(getattr(self, name)) % 8 or int(getattr(self, name)) < 32:
                raise ValueError(f"DetectorConfig.{name} must be a multiple of 8, >= 32; got {getattr(self, name)}")
        if self.width < 4:
            raise ValueError(f"DetectorConfig.width must be >= 4; got {self.width}")
        if not (self.zoom == 0 or self.zoom >= 1.0):
            raise ValueError(f"DetectorConfig.zoom must be 0 (one pass) or >= 1; got {self.zoom}")

    @property
    def out_w(self) -> int:
        return self.in_w // self.stride

    @property
    def out_h(self) -> int:
        return self.in_h // self.stride

    def to_dict(self) -> dict:
        return asdict(self)


def conv_bn(cin: int, cout: int, k: int, stride: int = 1, relu: bool = True) -> nn.Sequential:
    """Conv k x k (same padding, no bias) + BatchNorm (+ ReLU): the block of both networks."""
    layers = [nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout)]
    return nn.Sequential(*layers, *([nn.ReLU(inplace=True)] if relu else []))


class CenterNet(nn.Module):
    """forward(x): x (B, 3, in_h, in_w) RGB in [0, 1] -> (B, 5, in_h/stride, in_w/stride).

    Channels: 0 centre logit, 1-2 log(w), log(h) of the box in input px, 3-4 centre offset within the cell
    (in cells, 0..1).
    """

    def __init__(self, config: DetectorConfig | None = None, **kwargs):
        super().__init__()
        self.config = config if config is not None else DetectorConfig(**kwargs)
        c, w = self.config, self.config.width
        self.register_buffer("mean", torch.tensor(RGB_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(RGB_STD).view(1, 3, 1, 1), persistent=False)
        self.s2 = nn.Sequential(conv_bn(3, w, 3, 2))  # 1/2
        self.s4 = nn.Sequential(conv_bn(w, 2 * w, 3, 2), conv_bn(2 * w, 2 * w, 3))  # 1/4
        self.s8 = nn.Sequential(conv_bn(2 * w, 4 * w, 3, 2), conv_bn(4 * w, 4 * w, 3))  # 1/8
        self.s16 = nn.Sequential(conv_bn(4 * w, 4 * w, 3, 2), conv_bn(4 * w, 4 * w, 3),
                                 conv_bn(4 * w, 4 * w, 3))  # 1/16
        self.lat8 = nn.Conv2d(4 * w, 4 * w, 1)
        self.up8 = conv_bn(4 * w, 2 * w, 3)
        self.lat4 = nn.Conv2d(2 * w, 2 * w, 1)
        self.up4 = conv_bn(2 * w, 2 * w, 3)
        if c.stride == 2:
            self.lat2 = nn.Conv2d(w, 2 * w, 1)
            self.up2 = conv_bn(2 * w, 2 * w, 3)
        self.head = nn.Sequential(conv_bn(2 * w, 2 * w, 3), nn.Conv2d(2 * w, 5, 1))
        nn.init.constant_(self.head[-1].bias, 0.0)
        with torch.no_grad():
            self.head[-1].bias[0] = -2.19  # prior 0.1 on the centre heatmap (focal-loss practice)
            self.head[-1].bias[1:3] = float(np.log(max(c.in_w, c.in_h) / 4))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        c = self.config
        if x.ndim != 4 or x.shape[1] != 3 or x.shape[2] != c.in_h or x.shape[3] != c.in_w:
            raise ValueError(f"input must be (B, 3, {c.in_h}, {c.in_w}); got {tuple(x.shape)}")
        x2 = self.s2((x - self.mean) / self.std)
        x4 = self.s4(x2)
        x8 = self.s8(x4)
        x16 = self.s16(x8)
        y = self.up8(self.lat8(x8) + F.interpolate(x16, size=x8.shape[-2:], mode="nearest"))
        y = self.up4(self.lat4(x4) + F.interpolate(y, size=x4.shape[-2:], mode="nearest"))
        if c.stride == 2:
            y = self.up2(self.lat2(x2) + F.interpolate(y, size=x2.shape[-2:], mode="nearest"))
        return self.head(y)


def box_center_side(bbox, margin: float = 1.25) -> tuple[float, float, float]:
    """Centre (u, v) and square side (px) of the crop around a BOP box (x, y, w, h)."""
    x, y, w, h = (float(b) for b in np.asarray(bbox, dtype=np.float64).reshape(4))
    if not (w > 0 and h > 0):
        raise ValueError(f"bbox must have w, h > 0; got {list(np.asarray(bbox).reshape(4))}")
    return x + (w - 1) / 2, y + (h - 1) / 2, margin * max(w, h)


def square_crop(bbox, out_size: int, margin: float = 1.25, rotation: float = 0.0, scale: float = 1.0,
                shift=(0.0, 0.0)) -> np.ndarray:
    """Affine map (2, 3) from frame px to the px of a square ``out_size`` crop around a BOP box (x, y, w, h).

    The crop's side is ``margin`` x the longer box side and its centre pixel ``(out_size - 1) / 2`` sees the box
    centre. Augmentation: ``rotation`` (radians, in-plane), ``scale`` (> 1 zooms in), ``shift`` (du, dv) of the
    centre as fractions of the side.
    """
    cu, cv, side = box_center_side(bbox, margin)
    cu += shift[0] * side
    cv += shift[1] * side
    s = out_size / side * scale
    c, sn = np.cos(rotation) * s, np.sin(rotation) * s
    m = (out_size - 1) / 2
    # p_crop = s R (p - c) + m
    return np.array([[c, -sn, m - c * cu + sn * cv], [sn, c, m - sn * cu - c * cv]], dtype=np.float64)


def crop_image(img: np.ndarray, A: np.ndarray, out_size: int) -> np.ndarray:
    """Warp ``img`` (H, W, 3) by the affine ``A`` (2, 3) into an ``out_size`` square (bilinear, black border)."""
    return cv2.warpAffine(img, np.asarray(A, dtype=np.float64), (int(out_size), int(out_size)), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))


def frame_to_crop(uv, A) -> np.ndarray:
    """Frame pixels (N, 2) -> crop pixels (N, 2) by the affine ``A`` (2, 3) of :func:`square_crop`."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    A = np.asarray(A, dtype=np.float64)
    return uv @ A[:, :2].T + A[:, 2]


def crop_to_frame(uv, A) -> np.ndarray:
    """Crop pixels (N, 2) -> frame pixels (N, 2): the inverse of :func:`frame_to_crop`."""
    M = np.linalg.inv(np.vstack([np.asarray(A, dtype=np.float64), [0.0, 0.0, 1.0]]))
    return frame_to_crop(uv, M[:2])


def image_to_tensor(img: np.ndarray) -> torch.Tensor:
    """An RGB image (H, W, 3) uint8 as the networks' input tensor (3, H, W), float in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1))).float().div_(255.0)


def detector_input(img: np.ndarray, config: DetectorConfig) -> tuple[np.ndarray, tuple[float, float]]:
    """Resize a frame (H, W, 3) to the detector's input; returns it and (sx, sy) = input px per frame px."""
    H, W = img.shape[:2]
    small = cv2.resize(img, (config.in_w, config.in_h), interpolation=cv2.INTER_AREA)
    return small, (config.in_w / W, config.in_h / H)


@torch.no_grad()
def run_detector(small: np.ndarray, scale, detector: nn.Module, device=None) -> dict:
    """The detection in a detector input (in_h, in_w, 3) uint8: {"bbox": [x, y, w, h] px of the image it was made
    from, "score"}; ``scale`` = (sx, sy) input px per image px."""
    dev = next(detector.parameters()).device if device is None else torch.device(device)
    return decode_detection(detector(image_to_tensor(small)[None].to(dev)), detector.config, scale)[0]


def detect(img: np.ndarray, detector: nn.Module, device=None) -> dict:
    """The detection in a frame (H, W, 3) uint8, one pass over the whole frame: {"bbox": [x, y, w, h] frame px,
    "score"}."""
    small, scale = detector_input(img, detector.config)
    return run_detector(small, scale, detector, device)


def detector_targets(bbox_in, config: DetectorConfig) -> dict[str, np.ndarray]:
    """Targets for one box (x, y, w, h) in detector-input px: {"heatmap": (out_h, out_w) float32 Gaussian, 1 at
    the centre cell, "size": (2,) log w, log h, "offset": (2,) sub-cell offset, "index": (2,) cell (col, row),
    "valid": bool}."""
    c = config
    x, y, w, h = (float(b) for b in np.asarray(bbox_in, dtype=np.float64).reshape(4))
    cu, cv = x + (w - 1) / 2, y + (h - 1) / 2
    # output cell j covers input pixels [s j - 0.5, s (j + 1) - 0.5]
    gx, gy = (cu + 0.5) / c.stride - 0.5, (cv + 0.5) / c.stride - 0.5
    ix, iy = int(np.floor(gx + 0.5)), int(np.floor(gy + 0.5))
    valid = 0 <= ix < c.out_w and 0 <= iy < c.out_h and w > 0 and h > 0
    ix, iy = int(np.clip(ix, 0, c.out_w - 1)), int(np.clip(iy, 0, c.out_h - 1))
    sigma = max(0.8, min(w, h) / c.stride / 6)
    xs, ys = np.arange(c.out_w), np.arange(c.out_h)
    hm = np.exp(-((xs[None] - ix) ** 2 + (ys[:, None] - iy) ** 2) / (2 * sigma**2)).astype(np.float32)
    if not valid:
        hm[:] = 0
    return {"heatmap": hm, "size": np.log(np.maximum([w, h], 1.0)).astype(np.float32),
            "offset": np.array([gx - ix + 0.5, gy - iy + 0.5], dtype=np.float32),
            "index": np.array([ix, iy], dtype=np.int64), "valid": bool(valid)}


def detector_loss(out: torch.Tensor, heatmap: torch.Tensor, size: torch.Tensor, offset: torch.Tensor,
                  index: torch.Tensor, valid: torch.Tensor, size_weight: float = 1.0) -> torch.Tensor:
    """CenterNet loss: penalty-reduced focal loss on the centre heatmap + L1 on log-size and offset at the centre.

    out (B, 5, h, w); heatmap (B, h, w); size, offset (B, 2); index (B, 2) (col, row); valid (B,) bool.
    """
    p = torch.sigmoid(out[:, 0]).clamp(1e-4, 1 - 1e-4)
    pos = heatmap >= 0.999
    pos_loss = -(torch.log(p) * (1 - p) ** 2)[pos].sum()
    neg_loss = -(torch.log(1 - p) * p**2 * (1 - heatmap) ** 4)[~pos].sum()
    focal = (pos_loss + neg_loss) / max(int(pos.sum()), 1)
    b = torch.arange(out.shape[0], device=out.device)
    at = out[b, :, index[:, 1], index[:, 0]]  # (B, 5)
    v = valid.float()
    n_valid = v.sum().clamp(min=1.0)
    l_size = ((at[:, 1:3] - size).abs().sum(1) * v).sum() / n_valid
    l_off = ((torch.sigmoid(at[:, 3:5]) - offset).abs().sum(1) * v).sum() / n_valid
    return focal + size_weight * l_size + l_off


def decode_detection(out: torch.Tensor | np.ndarray, config: DetectorConfig, scale=(1.0, 1.0)) -> list[dict]:
    """Top-1 box per image from the network's output (B, 5, h, w): [{"bbox": [x, y, w, h] frame px, "score": peak
    probability}]; ``scale`` = (sx, sy) input px per frame px (:func:`detector_input`)."""
    out = torch.as_tensor(out).detach().float().cpu()
    if out.ndim != 4 or out.shape[1] != 5:
        raise ValueError(f"detector output must be (B, 5, h, w); got {tuple(out.shape)}")
    B, _, h, w = out.shape
    score, idx = torch.sigmoid(out[:, 0]).reshape(B, -1).max(1)
    res = []
    sx, sy = scale
    for i in range(B):
        iy, ix = divmod(int(idx[i]), w)
        cell = out[i, :, iy, ix]
        off = torch.sigmoid(cell[3:5]).numpy()
        gx, gy = ix - 0.5 + off[0], iy - 0.5 + off[1]
        cu, cv = (gx + 0.5) * config.stride - 0.5, (gy + 0.5) * config.stride - 0.5
        bw, bh = np.exp(cell[1:3].numpy().astype(np.float64))
        # detector-input px -> frame px (pixel centres: u_in + 0.5 = sx (u + 0.5))
        cu_f, cv_f = (cu + 0.5) / sx - 0.5, (cv + 0.5) / sy - 0.5
        bw_f, bh_f = bw / sx, bh / sy
        bbox = [cu_f - (bw_f - 1) / 2, cv_f - (bh_f - 1) / 2, bw_f, bh_f]
        res.append({"bbox": [float(b) for b in bbox], "score": float(score[i])})
    return res
