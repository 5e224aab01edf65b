"""Beyond the paper: the turn about the object's long axis, from the mesh's colors.

On an elongated, nearly round object (a tool, a bottle) neither the depth image nor a few keypoints a few pixels
off pin the turn about the long axis; its printed pattern does. ``refine_roll_color`` tries turns of the pose
about that axis (``axis_turns``), scores each by how well the mesh's colors match the image's where the camera
sees the model (``color_scores``), and keeps the best one, with a prior against large turns (``roll_prior``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.geometry import as_camera_matrix, as_dist, as_transform, project_points, transform_points

__all__ = ["long_axis", "ColoredSurface", "colored_surface", "ColorResult", "ROLL_SPAN_DEG", "ROLL_STEP_DEG",
           "ROLL_PRIOR_DEG", "ROLL_PRIOR_WEIGHT", "COLOR_DEPTH_TOL_M", "COLOR_MIN_POINTS", "roll_angles_deg",
           "roll_prior", "axis_turns", "color_scores", "refine_roll_color"]

#: Candidate turns: every ROLL_STEP_DEG within +-ROLL_SPAN_DEG of the input pose.
ROLL_SPAN_DEG, ROLL_STEP_DEG = 45.0, 1.5
#: The prior subtracted from a turn's score: ROLL_PRIOR_WEIGHT * (angle / ROLL_PRIOR_DEG)^2.
ROLL_PRIOR_DEG, ROLL_PRIOR_WEIGHT = 10.0, 0.02
#: A model point counts as seen where the measured depth is within COLOR_DEPTH_TOL_M (m) of its own; a turn with
#: fewer than COLOR_MIN_POINTS points seen scores -1.
COLOR_DEPTH_TOL_M, COLOR_MIN_POINTS = 0.008, 50


def long_axis(points) -> np.ndarray:
    """The long axis (3,), unit, of points (M, 3) in the object frame: their principal axis of largest spread (a
    tool's body axis), the turn about which keypoints and depth pin least."""
    P = np.asarray(points, dtype=np.float64)
    return np.linalg.svd(P - P.mean(axis=0), full_matrices=False)[2][0]


@dataclass
class ColoredSurface:
    """Points spread over a colored mesh, for :func:`refine_roll_color`.

    ``points`` (N, 3) metres and ``normals`` (N, 3) unit, object frame; ``colors`` (N, 3) RGB 0-255;
    ``centroid`` (3,); ``axis`` (3,) unit: ``long_axis``, the turn that depth and keypoints leave least
    determined on an elongated, roughly round object.
    """

    points: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    centroid: np.ndarray
    axis: np.ndarray


def colored_surface(mesh, n: int = 3000, seed: int = 0) -> ColoredSurface:
    """Sample ``n`` points of a trimesh mesh with vertex, face or texture colors (:class:`ColoredSurface`).

    Raises ValueError when the mesh carries no colors, or one color only (nothing to align).
    """
    import trimesh

    vis = mesh.visual
    if vis.kind == "texture":
        vis = vis.to_color()
    if vis.kind == "vertex":
        face_rgb = np.asarray(vis.vertex_colors, dtype=np.float64)[:, :3][mesh.faces].mean(axis=1)
    elif vis.kind == "face":
        face_rgb = np.asarray(vis.face_colors, dtype=np.float64)[:, :3]
    else:
        raise ValueError("the mesh has no vertex, face or texture colors: the color refinement needs them")
    pts, face = trimesh.sample.sample_surface(mesh, int(n), seed=int(seed))
    colors = face_rgb[face]
    if np.ptp(colors, axis=0).max() < 1.0:
        raise ValueError("the mesh has one color only: the color refinement has nothing to align")
    pts = np.asarray(pts, dtype=np.float64)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)[face]
    return ColoredSurface(pts, normals, colors, pts.mean(axis=0), long_axis(pts))


@dataclass
class ColorResult:
    """Outcome of :func:`refine_roll_color`: the pose (the input where ``ok`` is False), the turn chosen
    (degrees), the color agreement there and at the input (mean per-channel correlation, -1..1), and the number
    of model points seen at the input pose."""

    T_cam_obj: np.ndarray
    angle_deg: float
    score: float
    score_before: float
    n_points: int
    ok: bool
    reason: str = ""


def roll_angles_deg(span_deg: float = ROLL_SPAN_DEG, step_deg: float = ROLL_STEP_DEG) -> np.ndarray:
    """The candidate turns (A,) in degrees: every ``step_deg`` from ``-span_deg`` to ``+span_deg``, 0 in the middle."""
    if step_deg <= 0 or span_deg < 0:
        raise ValueError(f"step_deg must be > 0 and span_deg >= 0; got {step_deg}, {span_deg}")
    n_side = int(np.floor(span_deg / step_deg + 1e-9))
    return np.arange(-n_side, n_side + 1) * step_deg


def roll_prior(angle_deg) -> np.ndarray:
    """The penalty ``ROLL_PRIOR_WEIGHT * (angle_deg / ROLL_PRIOR_DEG)^2`` subtracted from each turn's score."""
    return ROLL_PRIOR_WEIGHT * (np.asarray(angle_deg, dtype=np.float64) / ROLL_PRIOR_DEG) ** 2


def axis_turns(T_cam_obj, surface: ColoredSurface, angles_rad) -> np.ndarray:
    """Poses (A, 4, 4): ``T_cam_obj`` turned about the surface's axis through its centroid by each angle."""
    T = as_transform(T_cam_obj, "T_cam_obj")
    angles = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    k = surface.axis / np.linalg.norm(surface.axis)
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    R = np.eye(3) + s * Kx + (1 - c) * (Kx @ Kx)  # Rodrigues, (A, 3, 3)
    out = np.repeat(T[None], len(angles), axis=0)
    out[:, :3, :3] = T[:3, :3] @ R
    out[:, :3, 3] = (T[:3, :3] @ (surface.centroid - R @ surface.centroid)[..., None])[..., 0] + T[:3, 3]
    return out


def color_scores(poses, surface: ColoredSurface, image, K, depth_m=None, dist=None):
    """How well each pose's model colors match the image: the mean over R, G, B of the correlation between the
    model's colors and the image's at the model points the camera sees (facing it; where ``depth_m`` (H, W) is
    given, at the measured depth within COLOR_DEPTH_TOL_M).

    ``poses`` (A, 4, 4) T_cam_obj; ``image`` (H, W, 3) RGB. Returns (scores (A,), counts (A,) of points seen); a
    pose with fewer than COLOR_MIN_POINTS seen scores -1.
    """
    K, dist = as_camera_matrix(K), as_dist(dist)
    P = transform_points(np.asarray(poses, dtype=np.float64), surface.points)  # (A, N, 3)
    normals = surface.normals @ np.asarray(poses)[:, :3, :3].transpose(0, 2, 1)
    uv = project_points(P, K, dist, behind="nan")
    H, W = image.shape[:2]
    with np.errstate(invalid="ignore"):
        u, v = np.round(uv[..., 0]), np.round(uv[..., 1])
        seen = ((normals * P).sum(axis=2) < 0) & (P[..., 2] > 1e-3) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    u, v = np.where(seen, u, 0).astype(int), np.where(seen, v, 0).astype(int)
    if depth_m is not None:
        seen &= np.abs(np.asarray(depth_m, dtype=np.float64)[v, u] - P[..., 2]) < COLOR_DEPTH_TOL_M
    w = seen[..., None].astype(np.float64)
    cnt = w.sum(axis=1)  # (A, 1)
    img = np.asarray(image, dtype=np.float64)[v, u]  # (A, N, 3)
    model = np.broadcast_to(surface.colors, img.shape)
    a = (img - (img * w).sum(1, keepdims=True) / np.maximum(cnt, 1)[:, None]) * w
    b = (model - (model * w).sum(1, keepdims=True) / np.maximum(cnt, 1)[:, None]) * w
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (a * b).sum(1) / np.sqrt((a * a).sum(1) * (b * b).sum(1))
    scores = np.nan_to_num(r, nan=0.0).mean(axis=1)
    counts = cnt[:, 0].astype(int)
    scores[counts < COLOR_MIN_POINTS] = -1.0
    return scores, counts


def refine_roll_color(T_cam_obj, surface: ColoredSurface, image, K, depth=None, dist=None,
                      step_deg: float = ROLL_STEP_DEG) -> ColorResult:
    """Turn the pose about the object's long axis to where the model's colors match the image best.

    The candidates ``roll_angles_deg(ROLL_SPAN_DEG, step_deg)`` are scored by :func:`color_scores` (``image`` (H, W, 3)
    RGB uint8, ``depth`` (H, W) metres or None, ``K``, ``dist``); the chosen turn maximises the score minus
    ``roll_prior``, which keeps the input where the colors hardly tell the turns apart. Follow it by ICP (the
    turn is about the sampled centroid, not the depth's best fit).

    It needs a printed, many-colored object whose mesh colors match the camera's: on LM-O's real frames
    (single-colored objects, scanned vertex colors, other objects in front, depth in one frame only) the
    agreement is weak (correlations 0.1-0.3, not peaked at the true pose) and a 20 degree start is not undone.
    """
    T = as_transform(T_cam_obj, "T_cam_obj")
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        return ColorResult(T, 0.0, float("nan"), float("nan"), 0, False,
                           f"the image must be (H, W, 3) RGB; got shape {img.shape}")
    angles = roll_angles_deg(ROLL_SPAN_DEG, step_deg)
    turns = axis_turns(T, surface, np.deg2rad(angles))
    scores, counts = color_scores(turns, surface, img, K, depth, dist)
    i0 = len(angles) // 2
    if counts[i0] < COLOR_MIN_POINTS:
        return ColorResult(T, 0.0, float("nan"), float("nan"), int(counts[i0]), False,
                           f"only {counts[i0]} model points seen at the input pose (need {COLOR_MIN_POINTS})")
    best = int(np.argmax(scores - roll_prior(angles)))
    return ColorResult(turns[best], float(angles[best]), float(scores[best]), float(scores[i0]), int(counts[i0]), True)
