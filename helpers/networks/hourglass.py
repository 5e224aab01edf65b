"""The stacked hourglass keypoint network (Section III-A), its Gaussian targets and the heatmap decoder.

The network follows Newell et al. (2016) as in princeton-vl/pytorch_stacked_hourglass: bottleneck residual
blocks, a recursive ``Hourglass(depth, features)`` that pools down ``depth`` times and comes back up with skip
connections, and ``n_stacks`` hourglasses in a row, each one predicting one heatmap per keypoint (intermediate
supervision) and feeding it back into the next stack. The keypoint is the peak (integer heatmap px), its height the
confidence.

Coordinates: pixel centres are integers (OpenCV's convention). Heatmap pixel ``j`` of stride ``s`` covers crop
pixels ``[s*j - 0.5, s*(j+1) - 0.5]``: crop coordinate ``c`` is heatmap coordinate ``(c + 0.5) / s - 0.5``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from .detector import RGB_MEAN, RGB_STD, conv_bn  # both networks normalize their input the same way

__all__ = ["HourglassConfig", "Residual", "Hourglass", "StackedHourglass", "gaussian_heatmaps", "crop_to_heatmap",
           "heatmap_to_crop", "heatmap_array", "decode_heatmaps", "heatmap_loss"]


@dataclass
class HourglassConfig:
    """Plain settings of a :class:`StackedHourglass`; stored in checkpoints as a dict.

    in_size: square input crop side (px). stride: input px per heatmap px (1, 2 or 4). features: channels inside
    the hourglasses. depth: pool/upsample levels of each hourglass. sigma: Gaussian target std in heatmap px.
    margin: crop side / max(box w, h) around the detector box.
    """

    n_keypoints: int = 20
    n_stacks: int = 2
    features: int = 64
    depth: int = 4
    in_size: int = 128
    stride: int = 4
    sigma: float = 2.0
    margin: float = 1.25
    obj_id: int = 1

    def __post_init__(self):
        for name in ("n_keypoints", "n_stacks", "features", "depth", "in_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"HourglassConfig.{name} must be >= 1; got {getattr(self, name)}")
        if self.stride not in (1, 2, 4):
            raise ValueError(f"HourglassConfig.stride must be 1, 2 or 4; got {self.stride}")
        if self.features % 2:
            raise ValueError(f"HourglassConfig.features must be even; got {self.features}")
        if self.in_size % self.stride or self.heatmap_size % (2**self.depth):
            raise ValueError(f"hourglass side in_size/{self.stride} = {self.in_size}/{self.stride} must be "
                             f"divisible by 2**depth = {2**self.depth}")

    @property
    def heatmap_size(self) -> int:
        return self.in_size // self.stride

    def to_dict(self) -> dict:
        return asdict(self)


class Residual(nn.Module):
    """Bottleneck residual block (B, cin, H, W) -> (B, cout, H, W): 1x1 (cout/2) -> 3x3 -> 1x1, plus a skip."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        mid = max(cout // 2, 1)
        self.body = nn.Sequential(conv_bn(cin, mid, 1), conv_bn(mid, mid, 3), conv_bn(mid, cout, 1, relu=False))
        self.skip = nn.Identity() if cin == cout else conv_bn(cin, cout, 1, relu=False)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.relu(self.body(x) + self.skip(x))


class Hourglass(nn.Module):
    """Recursive hourglass of ``depth`` levels: (B, f, H, W) -> (B, f, H, W); H, W divisible by 2**depth."""

    def __init__(self, depth: int, features: int):
        super().__init__()
        self.up1 = Residual(features, features)
        self.pool = nn.MaxPool2d(2, 2)
        self.low1 = Residual(features, features)
        self.low2 = Hourglass(depth - 1, features) if depth > 1 else Residual(features, features)
        self.low3 = Residual(features, features)
        self.up2 = nn.Upsample(scale_factor=2, mode="nearest")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.up1(x) + self.up2(self.low3(self.low2(self.low1(self.pool(x)))))


class StackedHourglass(nn.Module):
    """``n_stacks`` hourglasses with intermediate supervision.

    forward(x): x (B, 3, S, S) RGB in [0, 1], S = config.in_size -> heatmaps (B, n_stacks, K, S/stride,
    S/stride), one set per stack; the last stack's is the prediction.
    """

    def __init__(self, config: HourglassConfig | None = None, **kwargs):
        super().__init__()
        self.config = config if config is not None else HourglassConfig(**kwargs)
        c, f = self.config, self.config.features
        self.register_buffer("mean", torch.tensor(RGB_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(RGB_STD).view(1, 3, 1, 1), persistent=False)
        # stem: a 7x7/2 convolution, then a second /2 (max-pool) when the heatmaps are a quarter of the input
        # (pooling before the first residual keeps the full-resolution work to one convolution)
        stem = [conv_bn(3, f // 2, 7, stride=2 if c.stride >= 2 else 1)]
        if c.stride == 4:
            stem.append(nn.MaxPool2d(2, 2))
        self.stem = nn.Sequential(*stem, Residual(f // 2, f), Residual(f, f))
        self.hgs = nn.ModuleList([Hourglass(c.depth, f) for _ in range(c.n_stacks)])
        self.features = nn.ModuleList([nn.Sequential(Residual(f, f), conv_bn(f, f, 1)) for _ in range(c.n_stacks)])
        self.outs = nn.ModuleList([nn.Conv2d(f, c.n_keypoints, 1) for _ in range(c.n_stacks)])
        self.merge_features = nn.ModuleList([nn.Conv2d(f, f, 1) for _ in range(c.n_stacks - 1)])
        self.merge_preds = nn.ModuleList([nn.Conv2d(c.n_keypoints, f, 1) for _ in range(c.n_stacks - 1)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        c = self.config
        if x.ndim != 4 or x.shape[1] != 3 or x.shape[2] != c.in_size or x.shape[3] != c.in_size:
            raise ValueError(f"input must be (B, 3, {c.in_size}, {c.in_size}); got {tuple(x.shape)}")
        x = self.stem((x - self.mean) / self.std)
        preds = []
        for i in range(c.n_stacks):
            feat = self.features[i](self.hgs[i](x))
            preds.append(self.outs[i](feat))
            if i < c.n_stacks - 1:
                x = x + self.merge_features[i](feat) + self.merge_preds[i](preds[-1])
        return torch.stack(preds, 1)


def crop_to_heatmap(uv, stride: int) -> np.ndarray:
    """Crop pixel coordinates (..., 2) -> heatmap pixel coordinates (pixel centres at integers)."""
    return (np.asarray(uv, dtype=np.float64) + 0.5) / stride - 0.5


def heatmap_to_crop(xy, stride: int) -> np.ndarray:
    """Heatmap pixel coordinates (..., 2) -> crop pixel coordinates; inverse of :func:`crop_to_heatmap`."""
    return (np.asarray(xy, dtype=np.float64) + 0.5) * stride - 0.5


def gaussian_heatmaps(xy, visible, size: int, sigma: float) -> np.ndarray:
    """Target heatmaps (K, size, size) float32: ``exp(-((x - x_k)^2 + (y - y_k)^2) / (2 sigma^2))`` (peak 1).

    xy (K, 2) keypoints in heatmap px (x right, y down, sub-pixel); visible (K,) bool/0-1, an invisible keypoint
    gets an all-zero map; sigma in heatmap px. A keypoint outside the map still leaves its tail inside.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    vis = np.asarray(visible).reshape(-1).astype(bool)
    if vis.shape[0] != xy.shape[0]:
        raise ValueError(f"visible has {vis.shape[0]} entries for {xy.shape[0]} keypoints")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0; got {sigma}")
    px = np.arange(size, dtype=np.float64)
    gx = np.exp(-((px[None, :] - xy[:, :1]) ** 2) / (2 * sigma**2))  # (K, W)
    gy = np.exp(-((px[None, :] - xy[:, 1:]) ** 2) / (2 * sigma**2))  # (K, H)
    hm = gy[:, :, None] * gx[:, None, :]
    hm[~vis | ~np.isfinite(xy).all(1)] = 0.0
    return hm.astype(np.float32)


def heatmap_array(heatmaps) -> np.ndarray:
    """Heatmaps (..., K, H, W), an array or a tensor, as a float64 array."""
    if isinstance(heatmaps, torch.Tensor):
        heatmaps = heatmaps.detach().float().cpu().numpy()
    return np.asarray(heatmaps, dtype=np.float64)


def decode_heatmaps(heatmaps) -> np.ndarray:
    """Keypoints (..., K, 3) from heatmaps (..., K, H, W) (array or tensor): x, y in heatmap px and the confidence.

    x, y are the integer argmax of each map and the confidence its maximum.
    """
    hm = heatmap_array(heatmaps)
    if hm.ndim < 3:
        raise ValueError(f"heatmaps must be (..., K, H, W); got shape {hm.shape}")
    lead, (H, W) = hm.shape[:-2], hm.shape[-2:]
    flat = hm.reshape(-1, H * W)
    y, x = np.divmod(flat.argmax(1), W)
    return np.stack([x, y, flat.max(1)], -1).astype(np.float64).reshape(*lead, 3)


def heatmap_loss(pred: torch.Tensor, target: torch.Tensor, fg_weight: float = 0.0) -> torch.Tensor:
    """Mean squared error summed over the stacks (intermediate supervision), x 1000 so that it is O(1).

    pred (B, S, K, H, W) from :class:`StackedHourglass`; target (B, K, H, W). ``fg_weight`` > 0 weighs each pixel
    by ``1 + fg_weight * target``: a heatmap is mostly background, and without it the network first learns to
    predict zeros everywhere and finds the peaks late. The per-pixel optimum is still the target.
    """
    if pred.ndim != 5 or pred.shape[:1] + pred.shape[2:] != target.shape:
        raise ValueError(f"pred (B, S, K, H, W) {tuple(pred.shape)} does not match target {tuple(target.shape)}")
    sq = (pred - target[:, None]) ** 2
    if fg_weight:
        sq = sq * (1.0 + fg_weight * target[:, None])
    return sq.mean((-1, -2)).mean(0).sum(0).mean() * 1000.0
