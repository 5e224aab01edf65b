"""The stacked hourglass keypoint network (Section III-A), its Gaussian targets and a sub-pixel heatmap decoder.

The network follows Newell et al. (2016) as in princeton-vl/pytorch_stacked_hourglass: bottleneck residual
blocks, a recursive ``Hourglass(depth, features)`` that pools down ``depth`` times and comes back up with skip
connections, and ``n_stacks`` hourglasses in a row, each one predicting one heatmap per keypoint (intermediate
supervision) and feeding its prediction back into the next stack. The keypoint is the heatmap's peak, refined
below the heatmap's pixel with a second-order Taylor step on the log-heatmap (Zhang et al., "DARK", 2020),
which is exact for a Gaussian peak; the peak's height is the keypoint's confidence.

Coordinates: pixel centres are integers (OpenCV's convention). A heatmap of stride ``s`` over an input crop
has its pixel ``j`` covering crop pixels ``[s*j - 0.5, s*(j+1) - 0.5]``, so crop coordinate ``c`` is heatmap
coordinate ``(c + 0.5) / s - 0.5`` (:func:`crop_to_heatmap`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from .detector import RGB_MEAN, RGB_STD  # both networks normalize their input the same way

__all__ = [
    "HourglassConfig",
    "Residual",
    "Hourglass",
    "StackedHourglass",
    "gaussian_heatmaps",
    "crop_to_heatmap",
    "heatmap_to_crop",
    "decode_heatmaps",
    "heatmap_loss",
    "soft_argmax_loss",
]



@dataclass
class HourglassConfig:
    """Plain settings of a :class:`StackedHourglass`; stored in checkpoints as a dict.

    in_size: square input crop side (px). stride: input px per heatmap px (1, 2 or 4). features: channels inside
    the hourglasses. depth: number of pool/upsample levels of each hourglass. sigma: Gaussian target std in
    heatmap px. margin: crop side / max(box w, h) used around the detector box. body_stride: input px per
    pixel of the hourglasses themselves; 0 = ``stride``, or ``2 * stride`` (4 for heatmaps of stride 2): the
    hourglasses then work at a quarter of the pixels and each stack's head doubles the resolution, upsampling
    its features and joining the stem's first, twice finer, features (finer heatmaps for a third more FLOPs
    instead of four times as many).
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
    body_stride: int = 0

    def __post_init__(self):
        for name in ("n_keypoints", "n_stacks", "features", "depth", "in_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"HourglassConfig.{name} must be >= 1; got {getattr(self, name)}")
        if self.stride not in (1, 2, 4):
            raise ValueError(f"HourglassConfig.stride must be 1, 2 or 4; got {self.stride}")
        if self.features % 2:
            raise ValueError(f"HourglassConfig.features must be even; got {self.features}")
        if self.body_stride not in (0, self.stride) and not (self.body_stride == 4 and self.stride == 2):
            raise ValueError(f"HourglassConfig.body_stride must be 0, stride ({self.stride}) or, for stride 2, 4; "
                             f"got {self.body_stride}")
        body = self.in_size // self.hourglass_stride
        if self.in_size % self.hourglass_stride or body % (2**self.depth):
            raise ValueError(
                f"hourglass side in_size/{self.hourglass_stride} = {self.in_size}/{self.hourglass_stride} must be "
                f"divisible by 2**depth = {2**self.depth}"
            )

    @property
    def heatmap_size(self) -> int:
        return self.in_size // self.stride

    @property
    def hourglass_stride(self) -> int:
        """Input px per pixel of the hourglasses (``body_stride``, or ``stride`` when that is 0)."""
        return self.body_stride or self.stride

    @property
    def upsampling_head(self) -> bool:
        return self.hourglass_stride == 2 * self.stride

    def to_dict(self) -> dict:
        return asdict(self)


def _conv_bn(cin: int, cout: int, k: int, stride: int = 1, relu: bool = True) -> nn.Sequential:
    layers = [nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout)]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class Residual(nn.Module):
    """Bottleneck residual block: 1x1 (cout/2) -> 3x3 (cout/2) -> 1x1 (cout), plus a (projected) skip.

    Input (B, cin, H, W) -> output (B, cout, H, W).
    """

    def __init__(self, cin: int, cout: int):
        super().__init__()
        mid = max(cout // 2, 1)
        self.body = nn.Sequential(_conv_bn(cin, mid, 1), _conv_bn(mid, mid, 3), _conv_bn(mid, cout, 1, relu=False))
        self.skip = nn.Identity() if cin == cout else _conv_bn(cin, cout, 1, relu=False)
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
        c = self.config
        f = c.features
        self.register_buffer("mean", torch.tensor(RGB_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(RGB_STD).view(1, 3, 1, 1), persistent=False)
        # stem: a 7x7/2 convolution, then a second /2 (max-pool) when the heatmaps are a quarter of the input
        # (pooling before the first residual keeps the full-resolution work to one convolution)
        hs = c.hourglass_stride
        stem = [_conv_bn(3, f // 2, 7, stride=2 if hs >= 2 else 1)]
        if hs == 4:
            stem.append(nn.MaxPool2d(2, 2))
        stem += [Residual(f // 2, f), Residual(f, f)]
        self.stem = nn.Sequential(*stem)
        self.hgs = nn.ModuleList([Hourglass(c.depth, f) for _ in range(c.n_stacks)])
        self.features = nn.ModuleList(
            [nn.Sequential(Residual(f, f), _conv_bn(f, f, 1)) for _ in range(c.n_stacks)]
        )
        if c.upsampling_head:
            # (B, f/4) at the heatmaps' resolution from the stem's first convolution, shared by the stacks; each
            # stack's head: its features to f/4, upsampled x2, joined with those, a 3x3 convolution, heatmaps
            q = max(f // 4, 1)
            self.fine = _conv_bn(f // 2, q, 1)
            self.reduce = nn.ModuleList([_conv_bn(f, q, 1) for _ in range(c.n_stacks)])
            self.outs = nn.ModuleList(
                [nn.Sequential(_conv_bn(2 * q, q, 3), nn.Conv2d(q, c.n_keypoints, 1)) for _ in range(c.n_stacks)]
            )
        else:
            self.outs = nn.ModuleList([nn.Conv2d(f, c.n_keypoints, 1) for _ in range(c.n_stacks)])
        self.merge_features = nn.ModuleList([nn.Conv2d(f, f, 1) for _ in range(c.n_stacks - 1)])
        self.merge_preds = nn.ModuleList([nn.Conv2d(c.n_keypoints, f, 1) for _ in range(c.n_stacks - 1)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        c = self.config
        if x.ndim != 4 or x.shape[1] != 3 or x.shape[2] != c.in_size or x.shape[3] != c.in_size:
            raise ValueError(f"input must be (B, 3, {c.in_size}, {c.in_size}); got {tuple(x.shape)}")
        x = (x - self.mean) / self.std
        fine = None
        if c.upsampling_head:
            x = self.stem[0](x)  # (B, f/2, S/2, S/2)
            fine = self.fine(x)
            x = self.stem[1:](x)
        else:
            x = self.stem(x)
        preds = []
        for i in range(c.n_stacks):
            feat = self.features[i](self.hgs[i](x))
            if fine is None:
                pred = self.outs[i](feat)
            else:
                up = nn.functional.interpolate(self.reduce[i](feat), scale_factor=2, mode="bilinear",
                                               align_corners=False)
                pred = self.outs[i](torch.cat([up, fine], 1))
            preds.append(pred)
            if i < c.n_stacks - 1:
                back = pred if fine is None else nn.functional.avg_pool2d(pred, 2)
                x = x + self.merge_features[i](feat) + self.merge_preds[i](back)
        return torch.stack(preds, 1)


# --------------------------------------------------------------------------- targets and decoding


def crop_to_heatmap(uv, stride: int) -> np.ndarray:
    """Crop pixel coordinates (..., 2) -> heatmap pixel coordinates (pixel centres at integers)."""
    return (np.asarray(uv, dtype=np.float64) + 0.5) / stride - 0.5


def heatmap_to_crop(xy, stride: int) -> np.ndarray:
    """Heatmap pixel coordinates (..., 2) -> crop pixel coordinates; inverse of :func:`crop_to_heatmap`."""
    return (np.asarray(xy, dtype=np.float64) + 0.5) * stride - 0.5


def gaussian_heatmaps(xy, visible, size: int | tuple[int, int], sigma: float) -> np.ndarray:
    """Target heatmaps: an unnormalised Gaussian (peak 1) at each visible keypoint.

    Parameters
    ----------
    xy : (K, 2) keypoint positions in heatmap pixels (x right, y down; sub-pixel allowed).
    visible : (K,) bool/0-1; invisible keypoints get an all-zero map.
    size : heatmap side H (= W), or (H, W).
    sigma : Gaussian standard deviation in heatmap pixels.

    Returns
    -------
    (K, H, W) float32, ``exp(-((x - x_k)^2 + (y - y_k)^2) / (2 sigma^2))``; a keypoint outside the map still
    leaves its tail inside.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    vis = np.asarray(visible).reshape(-1).astype(bool)
    if vis.shape[0] != xy.shape[0]:
        raise ValueError(f"visible has {vis.shape[0]} entries for {xy.shape[0]} keypoints")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0; got {sigma}")
    H, W = (size, size) if np.isscalar(size) else size
    xs = np.arange(W, dtype=np.float64)
    ys = np.arange(H, dtype=np.float64)
    gx = np.exp(-((xs[None, :] - xy[:, :1]) ** 2) / (2 * sigma**2))  # (K, W)
    gy = np.exp(-((ys[None, :] - xy[:, 1:]) ** 2) / (2 * sigma**2))  # (K, H)
    hm = gy[:, :, None] * gx[:, None, :]
    hm[~vis | ~np.isfinite(xy).all(1)] = 0.0
    return hm.astype(np.float32)


def decode_heatmaps(heatmaps, refine: bool = True, blur_sigma: float = 0.0) -> np.ndarray:
    """Keypoints from heatmaps: argmax, then a sub-pixel Taylor step on the log-heatmap.

    Parameters
    ----------
    heatmaps : (..., K, H, W) array or tensor.
    refine : False gives the integer argmax only.
    blur_sigma : optional Gaussian smoothing (heatmap px) before the refinement, which makes a network's
        ragged peaks closer to Gaussians (DARK's "modulation"); the confidence is read before smoothing.

    Returns
    -------
    (..., K, 3): x, y in heatmap pixels and the confidence (the heatmap's maximum).

    The step solves ``H d = -g`` with the gradient g and Hessian H of ``log(heatmap)`` at the argmax, by
    central differences; it is exact for a Gaussian peak and limited to half a pixel. At the border or where
    H is not negative definite the integer argmax is kept.
    """
    if isinstance(heatmaps, torch.Tensor):
        heatmaps = heatmaps.detach().float().cpu().numpy()
    hm = np.asarray(heatmaps, dtype=np.float64)
    if hm.ndim < 3:
        raise ValueError(f"heatmaps must be (..., K, H, W); got shape {hm.shape}")
    lead, (H, W) = hm.shape[:-2], hm.shape[-2:]
    flat = hm.reshape(-1, H, W)
    n = flat.shape[0]
    idx = flat.reshape(n, -1).argmax(1)
    y, x = np.divmod(idx, W)
    conf = flat.reshape(n, -1)[np.arange(n), idx]
    out = np.stack([x.astype(np.float64), y.astype(np.float64), conf], -1)
    if refine:
        work = flat
        if blur_sigma > 0:
            import cv2

            work = np.stack([cv2.GaussianBlur(m, (0, 0), blur_sigma) for m in flat]) if n else flat
        inner = (x >= 1) & (x <= W - 2) & (y >= 1) & (y <= H - 2)
        i = np.nonzero(inner)[0]
        if i.size:
            xi, yi = x[i], y[i]
            m = work[i]

            def L(dy, dx):
                return np.log(np.maximum(m[np.arange(i.size), yi + dy, xi + dx], 1e-10))

            c0 = L(0, 0)
            gx = 0.5 * (L(0, 1) - L(0, -1))
            gy = 0.5 * (L(1, 0) - L(-1, 0))
            hxx = L(0, 1) - 2 * c0 + L(0, -1)
            hyy = L(1, 0) - 2 * c0 + L(-1, 0)
            hxy = 0.25 * (L(1, 1) - L(1, -1) - L(-1, 1) + L(-1, -1))
            det = hxx * hyy - hxy**2
            ok = (hxx < 0) & (det > 1e-12)
            safe = np.where(ok, det, 1.0)
            dx = -(hyy * gx - hxy * gy) / safe
            dy = -(hxx * gy - hxy * gx) / safe
            ok &= np.isfinite(dx) & np.isfinite(dy)
            dx = np.clip(np.where(ok, dx, 0.0), -0.5, 0.5)
            dy = np.clip(np.where(ok, dy, 0.0), -0.5, 0.5)
            out[i, 0] += dx
            out[i, 1] += dy
    return out.reshape(*lead, 3)


def heatmap_loss(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None,
                 fg_weight: float = 0.0) -> torch.Tensor:
    """Mean squared error summed over the stacks (intermediate supervision).

    pred (B, S, K, H, W) from :class:`StackedHourglass`; target (B, K, H, W); weight (B, K) optional
    per-keypoint weights (e.g. 0 for keypoints to ignore). ``fg_weight`` > 0 weighs each pixel by
    ``1 + fg_weight * target``: a heatmap is mostly background, and without it the network first learns to
    predict zeros everywhere and finds the peaks late. The per-pixel optimum is still the target.
    """
    if pred.ndim != 5 or pred.shape[:1] + pred.shape[2:] != target.shape:
        raise ValueError(f"pred (B, S, K, H, W) {tuple(pred.shape)} does not match target {tuple(target.shape)}")
    sq = (pred - target[:, None]) ** 2
    if fg_weight:
        sq = sq * (1.0 + fg_weight * target[:, None])
    err = sq.mean((-1, -2))  # (B, S, K)
    if weight is not None:
        err = err * weight[:, None, :]
    # scaled so that the loss is O(1): a heatmap is mostly zeros
    return err.mean(0).sum(0).mean() * 1000.0


def soft_argmax_loss(heatmaps: torch.Tensor, xy: torch.Tensor, mask: torch.Tensor, beta: float = 20.0) -> torch.Tensor:
    """Mean L1 distance (heatmap px) between the soft-argmax of each heatmap and its keypoint.

    heatmaps (B, K, H, W); xy (B, K, 2) heatmap coordinates (x right, y down); mask (B, K) bool, the keypoints
    to count. The soft-argmax is the mean pixel position under ``softmax(beta * heatmap)`` (integral regression,
    Sun et al. 2018): differentiable in the position itself, so it trains where the peak sits, which the
    per-pixel heatmap loss only does indirectly.
    """
    B, K, H, W = heatmaps.shape
    p = torch.softmax(beta * heatmaps.reshape(B, K, -1), dim=-1).reshape(B, K, H, W)
    xs = torch.arange(W, dtype=p.dtype, device=p.device)
    ys = torch.arange(H, dtype=p.dtype, device=p.device)
    ex = (p.sum(2) * xs).sum(-1)
    ey = (p.sum(3) * ys).sum(-1)
    d = (ex - xy[..., 0]).abs() + (ey - xy[..., 1]).abs()
    m = mask.to(p.dtype)
    return (d * m).sum() / m.sum().clamp(min=1.0)
