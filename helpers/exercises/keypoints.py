"""Graders for notebook 05 (the keypoint network): the Gaussian target heatmap and the sub-pixel peak."""

from __future__ import annotations

import numpy as np

from ..networks.hourglass import decode_heatmaps, gaussian_heatmaps
from ._common import run_check

__all__ = ["check_gaussian_heatmap", "check_subpixel_peak"]


def check_gaussian_heatmap(fn) -> bool:
    """``fn(xy, size, sigma)`` must return the (size, size) target: exp(-|p - xy|^2 / (2 sigma^2)) at every
    pixel centre p = (column, row), peak 1 at the (sub-pixel) keypoint ``xy`` (2,) given in heatmap pixels."""
    cases = [(np.array([5.0, 7.0]), 16, 1.0), (np.array([10.3, 3.75]), 16, 2.0), (np.array([-1.5, 31.2]), 32, 1.5)]
    return run_check("gaussian_heatmap", fn, lambda xy, n, s: gaussian_heatmaps([xy], [1], n, s)[0], cases,
                     atol=1e-5)


def check_subpixel_peak(fn) -> bool:
    """``fn(heatmap)`` for an (H, W) heatmap must return its peak (x, y) (2,) below the pixel, within 0.05 px
    on Gaussian peaks (hint: a parabola through log(h) at the argmax and its neighbours is exact)."""
    rng = np.random.default_rng(5)
    cases = []
    for _ in range(4):
        xy, sigma = rng.uniform(3, 28, 2), rng.uniform(1.0, 2.5)
        cases.append((gaussian_heatmaps([xy], [1], 32, sigma)[0],))
    return run_check("subpixel_peak", fn, lambda h: decode_heatmaps(h[None])[0, :2], cases, atol=0.05)
