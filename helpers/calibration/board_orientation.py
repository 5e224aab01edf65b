"""The checkerboard's 180-degree ambiguity, settled by the board's colors and by the video's continuity.

A 9x6 checkerboard looks the same after a 180-degree turn except for the color of its squares, and OpenCV's two
detectors return reversed lists on OpenCV's own samples: a reversed list turns the marker frame by 180 degrees
about the board normal, a consistent but wrong pose that would corrupt every later label. Two guards:
:func:`canonical_corner_order` (the square just inside corner 0 is black, the order of OpenCV's classic detector
and of its published extrinsics) and :func:`resolve_orientations` (each frame's rotation against its neighbours'
over a video, which also orients a board whose colors cannot tell, cols + rows even, e.g. 7x5).
"""

from __future__ import annotations

import numpy as np

from ..core.geometry import make_T, rotation_error_deg
from .board import parse_pattern, to_gray

__all__ = ["board_orientation", "canonical_corner_order", "orient_corners", "flip_transform", "resolve_orientations"]


def board_orientation(image, corners, pattern) -> float:
    """Signed contrast (in [-1, 1]) telling which of the two 180-degree orders ``corners`` (N, 2) is in:
    ``(mean_odd - mean_even) / (mean_odd + mean_even)`` over the inner squares by (col + row) parity; > 0: the
    square inside corner 0 is dark (the canonical order). With cols + rows even both orders give the same sign.
    """
    cols, rows = parse_pattern(pattern)
    g = to_gray(image).astype(np.float32)
    c = np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2)
    centres = 0.25 * (c[:-1, :-1] + c[1:, :-1] + c[:-1, 1:] + c[1:, 1:])  # (rows-1, cols-1, 2)
    spacing = np.median(np.linalg.norm(np.diff(c, axis=1), axis=2))
    r = max(1, int(0.15 * spacing))  # a patch well inside each square
    h, w = g.shape
    means = {0: [], 1: []}
    for j in range(rows - 1):
        for i in range(cols - 1):
            u, v = np.round(centres[j, i]).astype(int)
            if r <= u < w - r and r <= v < h - r:
                means[(i + j) % 2].append(float(g[v - r : v + r + 1, u - r : u + r + 1].mean()))
    if not means[0] or not means[1]:
        return 0.0
    even, odd = np.mean(means[0]), np.mean(means[1])
    return float((odd - even) / (odd + even + 1e-6))


def canonical_corner_order(image, corners, pattern, first_square: str = "black", min_contrast: float = 0.05):
    """Put checkerboard corners (N, 2) in the canonical order; returns (corners, flipped, decided).

    ``first_square``: the color of the square just inside corner 0 ("black" for OpenCV's pattern). Reversing a
    row-major list is the 180-degree turn. ``decided`` is False where the colors cannot tell (cols + rows even, or
    a contrast below ``min_contrast``); the corners are then returned unchanged.
    """
    if first_square not in ("black", "white"):
        raise ValueError(f"first_square must be 'black' or 'white'; got {first_square!r}")
    cols, rows = parse_pattern(pattern)
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    if (cols + rows) % 2 == 0:  # a symmetric board: both orders show the same colors
        return c, False, False
    s = board_orientation(image, c, pattern)
    if abs(s) < min_contrast:
        return c, False, False
    if (s > 0) == (first_square == "black"):
        return c, False, True
    return c[::-1].copy(), True, True


def orient_corners(image, corners, marker, ids=None):
    """A frame's corners (N, 2) in the canonical order: (corners, flipped, orientation) for
    ``estimate_frame_pose_checked``; ``orientation`` is "ids" (a ChArUco board, ``ids`` given: never ambiguous),
    "color" (the squares' colors settled it, ``marker.extra["first_square"]``, default "black") or "as detected"
    (left to :func:`resolve_orientations`).
    """
    if ids is not None:
        return corners, False, "ids"
    first = marker.extra.get("first_square", "black")
    c, flipped, decided = canonical_corner_order(image, corners, marker.inner_corners, first)
    return c, flipped, "color" if decided else "as detected"


def flip_transform(pattern, square: float) -> np.ndarray:
    """``T_F`` (4, 4): the board's 180-degree turn mapping corner (c, r) to (cols-1-c, rows-1-r). A pose estimated
    from a reversed corner list is ``T_cam_marker @ T_F``; ``T_F`` is its own inverse."""
    cols, rows = parse_pattern(pattern)
    return make_T(np.diag([-1.0, -1.0, 1.0]), [(cols - 1) * square, (rows - 1) * square, 0.0])


def _angle_deg(T_a, T_b) -> float:
    return rotation_error_deg(T_a[:3, :3], T_b[:3, :3])


def resolve_orientations(poses: list, marker) -> list:
    """Temporal guard against the 180-degree flip over a video (``MarkerPose`` list in capture order).

    A color-settled checkerboard pose is rejected when its nearest color-settled neighbours are all closer to its
    flip than to it. A pose left "as detected" takes whichever of it and its flip is closer to the nearest settled
    neighbours (else the previous frame) and becomes "partial". ChArUco poses are never ambiguous. Updates the
    list in place and returns it.
    """
    if marker.type == "charuco":
        return poses
    F = flip_transform(marker.inner_corners, marker.square)
    n_all = marker.inner_corners[0] * marker.inner_corners[1]

    def settled_neighbours(i):  # the poses of the nearest color-settled frames before and after frame i
        out = []
        for step in (-1, 1):
            j = i + step
            while 0 <= j < len(poses) and not (poses[j].has_pose and poses[j].orientation == "color"):
                j += step
            if 0 <= j < len(poses):
                out.append(poses[j].T_cam_marker)
        return out

    # 1. Color-settled frames that contradict both settled neighbours.
    for i, p in enumerate(poses):
        if not (p.has_pose and p.orientation == "color"):
            continue
        nb = settled_neighbours(i)
        if nb and all(_angle_deg(q, p.T_cam_marker @ F) < _angle_deg(q, p.T_cam_marker) for q in nb):
            p.status = "rejected"
            p.reason = "orientation contradicts the neighbouring frames (a 180-degree corner-order flip?)"
            p.T_cam_marker = None
    # 2. Undecided frames follow their settled neighbours; with none, chain from the previous frame.
    prev = None
    for i, p in enumerate(poses):
        if not (p.has_pose and p.orientation == "as detected"):
            if p.has_pose:
                prev = p.T_cam_marker
            continue
        nb = settled_neighbours(i) or ([prev] if prev is not None else [])
        if nb:
            keep = sum(_angle_deg(q, p.T_cam_marker) for q in nb)
            turn = sum(_angle_deg(q, p.T_cam_marker @ F) for q in nb)
            if turn < keep:
                p.T_cam_marker = p.T_cam_marker @ F
                p.corners = p.corners[::-1].copy()
                p.flipped = not p.flipped
            p.orientation = "neighbours"
            why = "orientation from the neighbouring frames (board colors undecided)"
        else:
            why = "orientation as detected: neither the board colors nor a neighbouring frame decide it"
        p.status = "partial"
        p.reason = why if p.n_corners == n_all else f"{p.reason}; {why}"
        prev = p.T_cam_marker
    return poses
