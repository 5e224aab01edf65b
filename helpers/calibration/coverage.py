"""Corner coverage of a calibration: are the image borders, where lens distortion is strongest, measured?

Where no view put a corner, the distortion polynomial is extrapolated, not fitted. Beyond the paper:
:func:`helpers.calibration.calibrate_checked` warns (:func:`calibration_warnings`) of too few views or a bare border.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MIN_GOOD_VIEWS", "MIN_BORDER_FRACTION", "coverage_map", "coverage_report", "calibration_warnings"]

#: A calibration warns below MIN_GOOD_VIEWS views, or with corners in under MIN_BORDER_FRACTION of the border cells.
MIN_GOOD_VIEWS, MIN_BORDER_FRACTION = 10, 0.5


def coverage_map(corner_sets, image_size, cells=(8, 6)) -> np.ndarray:
    """Corner counts per image cell, (cells_y, cells_x) int, over ``image_size`` (w, h) of ``corner_sets``, a list of
    (N_i, 2) pixel arrays."""
    w, h = (int(x) for x in image_size)
    cx, cy = (int(x) for x in cells)
    counts = np.zeros((cy, cx), dtype=int)
    for c in corner_sets:
        uv = np.asarray(c, dtype=np.float64).reshape(-1, 2)
        ix = np.clip((uv[:, 0] / w * cx).astype(int), 0, cx - 1)
        iy = np.clip((uv[:, 1] / h * cy).astype(int), 0, cy - 1)
        np.add.at(counts, (iy, ix), 1)
    return counts


def coverage_report(counts) -> dict:
    """``fraction`` of all cells and ``border_fraction`` of the outer ring of cells holding >= 1 corner."""
    counts = np.asarray(counts)
    border = np.ones_like(counts, dtype=bool)
    border[1:-1, 1:-1] = False
    return {"fraction": float((counts > 0).mean()), "border_fraction": float((counts[border] > 0).mean())}


def calibration_warnings(corner_sets, image_size) -> list[str]:
    """Warnings on the views a calibration used (list of (N_i, 2) px): fewer than MIN_GOOD_VIEWS, or corners in
    under MIN_BORDER_FRACTION of the image's border cells."""
    warnings = []
    if len(corner_sets) < MIN_GOOD_VIEWS:
        warnings.append(f"only {len(corner_sets)} views; 10-20 well spread views give a steadier calibration")
    cov = coverage_report(coverage_map(corner_sets, image_size))
    if cov["border_fraction"] < MIN_BORDER_FRACTION:
        warnings.append(f"corners cover only {100 * cov['border_fraction']:.0f} % of the image border cells: "
                        f"distortion near the edges is extrapolated")
    return warnings
