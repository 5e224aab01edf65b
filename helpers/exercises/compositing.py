"""Graders for notebook 04 (domain randomization)."""

from __future__ import annotations

import numpy as np

from ..compositing import paste_affine, transform_keypoints
from ._common import run_check

__all__ = ["check_paste_keypoints"]


def _reference(uv, angle_deg, scale, center_src, center_dst):
    return transform_keypoints(uv, paste_affine(angle_deg, scale, center_src, center_dst))


def check_paste_keypoints(fn) -> bool:
    """``fn(uv, angle_deg, scale, center_src, center_dst)`` must return the pasted keypoints (N, 2).

    The paste rotates by ``angle_deg`` (counter-clockwise as displayed, OpenCV's ``getRotationMatrix2D``
    convention, v pointing down) and scales by ``scale`` about ``center_src``, then moves ``center_src`` to
    ``center_dst``.
    """
    rng = np.random.default_rng(4)
    cases = [(np.array([[11.0, 20.0], [10.0, 25.0]]), 90.0, 2.0, np.array([10.0, 20.0]), np.array([100.0, 50.0]))]
    for _ in range(4):
        cases.append((rng.uniform(0, 300, (6, 2)), float(rng.uniform(-180, 180)), float(rng.uniform(0.3, 2.0)),
                      rng.uniform(50, 200, 2), rng.uniform(0, 640, 2)))
    return run_check("paste_keypoints", fn, _reference, cases, atol=1e-6)
