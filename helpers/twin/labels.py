"""The twin's exact labels of a rendered frame: whether the board can be detected, the keypoints with their
visibility, and BOP's gt_info (bounding boxes, pixel counts, visible fraction)."""

from __future__ import annotations

import cv2
import numpy as np

from ..core.geometry import invert_T, transform_points
from .lens import lens_projection, pixel_directions
from .render import Frame
from .scene import TwinScene

__all__ = ["board_visible", "frame_labels"]


def board_visible(sc: TwinScene, T_cam_marker, casters=None, margin_px: float = 6.0) -> bool:
    """True when every square corner of the board (outer ones included) is in the image, ``margin_px`` from its
    border, and no object or stray hides it: the frames where the board must be detected."""
    cols, rows = sc.marker.inner_corners
    s = sc.marker.square
    g = np.mgrid[-1 : cols + 1, -1 : rows + 1].T.reshape(-1, 2) * s
    P = np.concatenate([g, np.zeros((len(g), 1))], 1)
    P_cam = transform_points(T_cam_marker, P)
    uv, ok = lens_projection(P_cam, sc.camera)
    cam = sc.camera
    inside = ok & (uv[:, 0] >= margin_px) & (uv[:, 0] <= cam.width - 1 - margin_px)
    inside &= (uv[:, 1] >= margin_px) & (uv[:, 1] <= cam.height - 1 - margin_px)
    if not inside.all():
        return False
    if casters is None:
        return True
    o = invert_T(T_cam_marker)[:3, 3]
    v = P - o
    dist = np.linalg.norm(v, axis=1)
    t = casters.first_hit(o, v / dist[:, None])
    return bool(np.all(t > dist - 1e-4))


def frame_labels(sc: TwinScene, frame: Frame) -> dict:
    """Exact labels of a rendered frame: keypoints (K, 3) u, v, visible; BOP gt_info; the board flag.

    A keypoint is visible when it projects into the image, faces the camera, the ray from the camera reaches
    it before anything else, and its pixel shows it (the pixel's ray meets the keypoint's surface).
    """
    out = {"board_visible": board_visible(sc, frame.T_cam_marker, frame.info.get("casters"))}
    if sc.obj is None:
        return out
    cam = sc.camera
    T_cam_obj = frame.T_cam_obj
    kp_cam = transform_points(T_cam_obj, sc.obj.keypoints)
    uv, ok = lens_projection(kp_cam, cam)
    in_img = ok & (uv[:, 0] > -0.5) & (uv[:, 0] < cam.width - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < cam.height - 0.5)
    T_marker_cam = invert_T(frame.T_cam_marker)
    o = T_marker_cam[:3, 3]
    kp_m = transform_points(sc.T_marker_obj, sc.obj.keypoints)
    v = kp_m - o
    dist = np.linalg.norm(v, axis=1)
    dirs = v / dist[:, None]
    t = frame.info["casters"].first_hit(o, dirs)
    unocc = np.abs(t - dist) < 1e-3
    n_m = sc.obj.keypoint_normals @ sc.T_marker_obj[:3, :3].T
    facing = np.einsum("ij,ij->i", n_m, dirs) < -0.15
    vis = in_img & unocc & facing
    # ... and seen at its pixel: the nearest pixel's ray meets the keypoint's own surface (its tangent plane,
    # within 0.5 mm), not an edge in front of it that the exact ray to the keypoint just clears
    d_pix = pixel_directions(cam)
    n_c = sc.obj.keypoint_normals @ T_cam_obj[:3, :3].T
    for k in np.flatnonzero(vis):
        c, r = int(round(uv[k, 0])), int(round(uv[k, 1]))
        c, r = min(max(c, 0), cam.width - 1), min(max(r, 0), cam.height - 1)
        ray = d_pix[r * cam.width + c].astype(np.float64)
        den = float(n_c[k] @ ray)
        z_plane = (n_c[k] @ kp_cam[k]) / den * ray[2] if abs(den) > 1e-9 else np.inf
        if not (frame.mask_visib[r, c] and abs(frame.depth[r, c] - z_plane) < 5e-4):
            vis[k] = False
    out["keypoints"] = np.concatenate([uv, vis[:, None].astype(np.float64)], 1)
    # BOP gt_info
    if sc._obj_vertices is None:
        sc._obj_vertices = np.unique(np.asarray(sc.obj.mesh.vertices), axis=0)
    V_cam = transform_points(T_cam_obj, sc._obj_vertices)
    uv_v, _ = lens_projection(V_cam[V_cam[:, 2] > 1e-3], cam)  # (0, 2) when every vertex is behind the camera
    if len(uv_v):
        x_lo, y_lo = np.floor(uv_v.min(0))
        x_hi, y_hi = np.ceil(uv_v.max(0))
        bbox_obj = [int(x_lo), int(y_lo), int(x_hi - x_lo), int(y_hi - y_lo)]
    else:
        bbox_obj = [-1, -1, -1, -1]
    mv8 = frame.mask_visib.view(np.uint8)
    n_vis = int(cv2.countNonZero(mv8))
    bbox_visib = [int(x) for x in cv2.boundingRect(mv8)] if n_vis else [-1, -1, -1, -1]
    n_all = int(cv2.countNonZero(frame.mask.view(np.uint8)))
    n_valid = int(cv2.countNonZero((frame.mask & (frame.depth > 0)).view(np.uint8)))
    out["gt_info"] = {
        "bbox_obj": bbox_obj, "bbox_visib": bbox_visib, "px_count_all": n_all, "px_count_valid": n_valid,
        "px_count_visib": n_vis, "visib_fract": float(n_vis / n_all) if n_all else 0.0,
    }
    return out

