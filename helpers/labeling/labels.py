"""Few clicks -> ``T_marker_obj`` -> labels for every frame of a video, and a report on how good they are.

The paper's semi-automated labelling (Section III-C, Fig. 4):

1. keypoints clicked in a few frames are triangulated in the marker frame (Eq. 3, :mod:`helpers.triangulation`);
2. Horn's method fits the model keypoints to them: ``T_marker_obj`` (:func:`helpers.procrustes.horn`);
3. every frame with a camera pose gets ``T_cam_obj = T_cam_marker @ T_marker_obj``, all 2D keypoints (with a
   visibility flag), the bounding box of the projected model vertices, and masks.

Outputs (:func:`write_labels`, the ``label`` step) form a BOP scene:
``scene_camera.json`` (the camera poses used), ``scene_gt.json``, ``scene_gt_info.json``, ``scene_kpts.json``,
``mask/`` (exact full silhouette of the model, rendered by ray casting at pixel centres, BOP's meaning),
``mask_visib/`` (the visible part of it: pixels where the scene's depth is in front of the model are removed;
without a depth image it equals ``mask/``), ``mask_hull/`` (the paper's mask: the convex hull of the projected
model vertices), ``label_report.json``, ``coco_keypoints.json``, and ``rgb/`` ``depth/`` linked to the source.

Visibility of a keypoint: inside the image, not hidden by the object itself (a ray from the camera centre to the
keypoint hits the mesh more than ``eps`` before it), on a surface that faces the camera, and, where a depth image
exists, not hidden by the scene (the measured depth is more than ``depth_tol`` in front of it).

Beyond the paper, ``label_scene(refine=True)`` (the default) refines Horn's ``T_marker_obj`` on the clicks'
reprojection error (the maximum-likelihood pose given the camera poses); ``refine=False`` is the paper's method.

The report (:func:`label_report`) measures the labels rather than trusting them: click residuals, each
keypoint's triangulation covariance, a Monte-Carlo label uncertainty per frame (click noise and marker-pose
error), a leave-one-frame-out test of the clicked frames, an image-based check that the object is still where
the labels put it (photo-consistency of the model's surface with its appearance in the clicked frames, and
free-space violations where depth exists), and the next frame worth annotating.

Imports from helpers: ``geometry``, ``io``, ``config`` (for the sample click files only), and the two steps this
module chains, ``triangulation`` (Eq. 3) and ``procrustes`` (Horn); copy those two along with it.
"""

from __future__ import annotations

import argparse
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core import io
from ..core.geometry import (
    R_from_rvec,
    as_camera_matrix,
    as_dist,
    invert_T,
    make_T,
    project_points,
    rotation_error_deg,
    transform_points,
    undistort_pixels,
)
from ..core.procrustes import horn
from .triangulation import MIN_RAY_ANGLE_DEG, ClickTriangulation, triangulate_clicks

__all__ = [
    "LabelSet",
    "project_batch",
    "propagate",
    "transform_batch",
    "bbox_batch",
    "MeshCaster",
    "keypoint_visibility",
    "render_object",
    "hull_mask",
    "fit_T_marker_obj",
    "refine_T_marker_obj",
    "label_scene",
    "monte_carlo_uncertainty",
    "linear_pose_covariance",
    "ml_pose_covariance",
    "next_frame_to_annotate",
    "appearance_scores",
    "label_report",
    "coco_keypoints",
    "write_labels",
    "simulate_clicks",
    "choose_click_frames",
    "write_sample_clicks",
    "make_sample_click_files",
    "scene_with_object_as_marker",
    "labels_box_corners",
    "label_errors",
    "ClickSession",
    "main",
]

#: A keypoint is self-occluded when the mesh is hit more than this (m) before it along the camera ray.
SELF_OCCLUSION_EPS = 0.003
#: A keypoint is visible only where its surface faces the camera at least this much (cosine; ~81 deg from normal).
FACING_MIN = 0.15
#: A keypoint / pixel is hidden by the scene when the measured depth is this much (m) in front of it.
DEPTH_TOL = 0.015
#: Files the label step writes (refused without overwrite when any exists).
#: The appearance test confirms a frame when the label's score peaks (robust z) within this many px of the label.
CONFIRM_PEAK_Z = 1.8
CONFIRM_SHIFT_PX = 7.0
LABEL_FILES = ("scene_camera.json", "scene_gt.json", "scene_gt_info.json", "scene_kpts.json", "label_report.json",
               "coco_keypoints.json")


# --------------------------------------------------------------------------- projection, batched over frames


def _dist12(dist) -> np.ndarray:
    d = as_dist(dist)
    out = np.zeros(12)
    if d is None:
        return out
    if d.size > 12:
        raise ValueError(f"distortion with {d.size} coefficients (tilted sensor) is not supported here; use <= 12")
    out[: d.size] = d
    return out


def project_batch(P_cam: np.ndarray, K: np.ndarray, dist: np.ndarray | None = None) -> np.ndarray:
    """Project camera-frame points of many frames at once with OpenCV's distortion model (up to 12 terms).

    Parameters
    ----------
    P_cam : (F, N, 3) points, metres, z > 0 (points with z <= 0 give NaN).
    K : (3, 3) or (F, 3, 3) camera matrices.
    dist : None, (n,) or (F, 12) distortion coefficients (k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4).

    Returns
    -------
    uv : (F, N, 2) pixels; equals :func:`helpers.geometry.project_points` frame by frame.
    """
    P = np.asarray(P_cam, dtype=np.float64)
    if P.ndim != 3 or P.shape[2] != 3:
        raise ValueError(f"P_cam must have shape (F, N, 3); got {P.shape}")
    F = P.shape[0]
    K = np.asarray(K, dtype=np.float64)
    K = np.broadcast_to(K, (F, 3, 3)) if K.shape == (3, 3) else K
    if K.shape != (F, 3, 3):
        raise ValueError(f"K must be (3, 3) or ({F}, 3, 3); got {K.shape}")
    z = P[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = P[..., 0] / z
        y = P[..., 1] / z
    bad = ~(z > 0)
    if bad.any():
        x[bad] = np.nan
        y[bad] = np.nan
    if dist is not None:
        D = np.asarray(dist, dtype=np.float64)
        D = np.broadcast_to(_dist12(D), (F, 12)) if D.ndim == 1 else D
        if D.shape != (F, 12):
            raise ValueError(f"dist must be (n,) or ({F}, 12); got {D.shape}")
        if np.any(D):
            k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = (D[:, i : i + 1] for i in range(12))
            r2 = x * x + y * y
            r4 = r2 * r2
            radial = (1 + k1 * r2 + k2 * r4 + k3 * r4 * r2) / (1 + k4 * r2 + k5 * r4 + k6 * r4 * r2)
            xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
            yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
            x, y = xd, yd
    u = K[:, 0, 0, None] * x + K[:, 0, 1, None] * y + K[:, 0, 2, None]
    v = K[:, 1, 1, None] * y + K[:, 1, 2, None]
    return np.stack([u, v], axis=-1)


def propagate(T_marker_obj, T_cam_marker: np.ndarray, points_obj, K, dist=None):
    """Project object-frame points into many frames: ``T_cam_obj = T_cam_marker @ T_marker_obj``.

    Parameters
    ----------
    T_marker_obj : (4, 4) object pose in the marker frame.
    T_cam_marker : (F, 4, 4) camera poses.
    points_obj : (N, 3) model points (keypoints or vertices), metres.
    K, dist : as :func:`project_batch`.

    Returns
    -------
    uv : (F, N, 2) pixels, P_cam : (F, N, 3) camera-frame points, T_cam_obj : (F, 4, 4).
    """
    T_cam_obj = np.asarray(T_cam_marker, dtype=np.float64) @ np.asarray(T_marker_obj, dtype=np.float64)
    P_cam = transform_batch(T_cam_obj, points_obj)
    return project_batch(P_cam, K, dist), P_cam, T_cam_obj


def transform_batch(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N, 3) mapped by F transforms (F, 4, 4): (F, N, 3) (a view of a (F, 3, N) array; matmul, fast)."""
    T = np.asarray(T, dtype=np.float64)
    X = np.matmul(T[:, :3, :3], np.asarray(points, dtype=np.float64).T) + T[:, :3, 3:4]
    return X.transpose(0, 2, 1)


def bbox_batch(T_cam_obj: np.ndarray, vertices: np.ndarray, K, dist=None) -> np.ndarray:
    """(F, 4) x, y, w, h of the projected ``vertices`` (N, 3) in F frames (the paper's box; not clipped).

    Pass the mesh's convex-hull vertices: the extremes of a projected convex set are attained at its vertices
    (exactly for a pinhole; to well under a pixel with a lens's distortion across one hull edge).
    """
    uv = project_batch(transform_batch(T_cam_obj, vertices), K, dist)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames (behind the camera) give NaN boxes
        lo, hi = np.nanmin(uv, axis=1), np.nanmax(uv, axis=1)
    out = np.concatenate([lo, hi - lo], axis=1)
    out[~np.isfinite(out).all(axis=1)] = -1.0
    return out


# --------------------------------------------------------------------------- ray casting the mesh


class MeshCaster:
    """Ray casting against a mesh in its own (object) frame; embree when available (trimesh's ``ray`` module).

    ``first_hit(origins, directions)`` returns the distance (m) to the first hit along each unit ray (inf where
    none). Rays are cast in the object frame, so one acceleration structure serves every frame.
    """

    def __init__(self, mesh):
        import trimesh

        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"mesh must be a trimesh.Trimesh; got {type(mesh).__name__}")
        self.mesh = mesh
        try:
            from trimesh.ray.ray_pyembree import RayMeshIntersector

            self._ray = RayMeshIntersector(mesh)
        except Exception:  # embree absent: trimesh's pure-Python intersector (slow but correct)
            from trimesh.ray.ray_triangle import RayMeshIntersector

            self._ray = RayMeshIntersector(mesh)
        self.hull_vertices = np.asarray(mesh.convex_hull.vertices, dtype=np.float64)
        self._normals: dict = {}

    def surface_normals(self, points: np.ndarray) -> np.ndarray:
        """Outward unit normals (N, M, 3) around each point's nearest surface point, object frame (cached).

        Inside a face: the vertex normals interpolated there (M = 1, smooth on scanned meshes). On an edge or
        a vertex (a box's corner): the normals of every face meeting there, so the point counts as facing the
        camera when any of them does. Rows are padded by repeating the first normal.
        """
        import trimesh

        P = np.ascontiguousarray(points, dtype=np.float64)
        key = P.tobytes()
        if key in self._normals:
            return self._normals[key]
        m = self.mesh
        closest, _, tri = m.nearest.on_surface(P)
        faces = m.faces[tri]
        bary = trimesh.triangles.points_to_barycentric(m.vertices[faces], closest)
        rows = []
        for i in range(len(P)):
            on = np.flatnonzero(bary[i] > 1e-3)
            if on.size == 3:  # inside the face
                n = bary[i] @ m.vertex_normals[faces[i]]
                rows.append(n[None] / max(np.linalg.norm(n), 1e-12))
                continue
            # On an edge (2 vertices) or a vertex (1): every face that holds all of them.
            verts = faces[i][on]
            cand = set(m.vertex_faces[verts[0]][m.vertex_faces[verts[0]] >= 0].tolist())
            for v in verts[1:]:
                cand &= set(m.vertex_faces[v][m.vertex_faces[v] >= 0].tolist())
            rows.append(m.face_normals[sorted(cand | {int(tri[i])})])
        width = max(len(r) for r in rows)
        out = np.stack([np.concatenate([r, np.repeat(r[:1], width - len(r), axis=0)]) for r in rows])
        self._normals[key] = out
        return out

    def first_hit(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Distance (N,) from each origin to the first surface hit along its unit direction; inf for none."""
        o = np.ascontiguousarray(origins, dtype=np.float64)
        d = np.ascontiguousarray(directions, dtype=np.float64)
        out = np.full(o.shape[0], np.inf)
        if o.shape[0] == 0:
            return out
        tri, ray, loc = self._ray.intersects_id(o, d, multiple_hits=False, return_locations=True)
        if len(ray):
            t = np.einsum("ni,ni->n", loc - o[ray], d[ray])
            np.minimum.at(out, ray, t)
        return out


def keypoint_visibility(caster: MeshCaster | None, T_cam_obj: np.ndarray, points_obj, uv: np.ndarray,
                        image_size: tuple[int, int], depths: Mapping[int, np.ndarray] | None = None,
                        eps: float = SELF_OCCLUSION_EPS, depth_tol: float = DEPTH_TOL,
                        facing_min: float | None = FACING_MIN) -> np.ndarray:
    """Visibility (F, N) bool of N keypoints in F frames.

    A keypoint is visible when its pixel ``uv`` lies in the image, no mesh surface lies more than ``eps`` in
    front of it along the ray from the camera centre (self-occlusion, all frames' rays cast in one call), its
    surface faces the camera (cosine between the nearest face's normal and the direction to the camera at
    least ``facing_min``: a keypoint seen edge-on cannot be clicked; None skips this test), and,
    for frames ``f`` with ``depths[f]`` (H, W) metres (index into the F frames, 0 = no depth), the measured
    depth is not more than ``depth_tol`` in front of it.
    """
    T = np.asarray(T_cam_obj, dtype=np.float64)
    F = T.shape[0]
    Pm = np.asarray(points_obj, dtype=np.float64)
    N = Pm.shape[0]
    w, h = image_size
    u, v = uv[..., 0], uv[..., 1]
    vis = np.isfinite(u) & (u >= -0.5) & (u <= w - 0.5) & (v >= -0.5) & (v <= h - 0.5)
    if caster is not None and F:
        # Camera centre in the object frame: -R^T t.
        R = T[:, :3, :3]
        c_obj = -np.einsum("fji,fj->fi", R, T[:, :3, 3])
        ray = Pm[None] - c_obj[:, None]
        dist_kp = np.linalg.norm(ray, axis=2)
        d = ray / dist_kp[..., None]
        hit = caster.first_hit(np.repeat(c_obj, N, axis=0), d.reshape(-1, 3)).reshape(F, N)
        vis &= ~(hit < dist_kp - eps)
        if facing_min is not None:
            n = caster.surface_normals(Pm)  # (N, M, 3): the most camera-facing of them counts
            vis &= np.einsum("nmj,fnj->fnm", n, -d).max(axis=2) >= facing_min
    if depths:
        P_cam = np.einsum("fij,nj->fni", T[:, :3, :3], Pm) + T[:, None, :3, 3]
        for f, D in depths.items():
            if D is None:
                continue
            ui = np.clip(np.round(u[f]).astype(int), 0, D.shape[1] - 1)
            vi = np.clip(np.round(v[f]).astype(int), 0, D.shape[0] - 1)
            z_meas = D[vi, ui]
            vis[f] &= ~((z_meas > 0) & (z_meas < P_cam[f, :, 2] - depth_tol))
    return vis


_RAY_CACHE: dict = {}


def _pixel_directions(K: np.ndarray, dist, image_size: tuple[int, int]) -> np.ndarray:
    """Unit camera-frame ray directions (H, W, 3) through every pixel centre of the image as captured."""
    key = (tuple(np.round(K.reshape(-1), 9)), tuple(np.round(_dist12(dist), 12)), tuple(image_size))
    if key not in _RAY_CACHE:
        w, h = image_size
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
        xy = undistort_pixels(uv, K, dist)
        d = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        if len(_RAY_CACHE) > 4:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = d.reshape(h, w, 3)
    return _RAY_CACHE[key]


def _clip_box(uv: np.ndarray, image_size, pad: int = 2):
    w, h = image_size
    ok = np.isfinite(uv).all(axis=1)
    if not ok.any():
        return None
    x0, y0 = np.floor(uv[ok].min(axis=0)).astype(int) - pad
    x1, y1 = np.ceil(uv[ok].max(axis=0)).astype(int) + pad
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
    if x1 < x0 or y1 < y0:
        return None
    return x0, y0, x1, y1


def render_object(caster: MeshCaster, T_cam_obj, K, dist, image_size: tuple[int, int], uv_hull=None) -> np.ndarray:
    """Depth (H, W) in metres of the model seen from the camera (0 where the model is not), by ray casting.

    One ray per pixel centre of the image as captured (lens distortion included), restricted to the box of the
    projected convex-hull vertices ``uv_hull`` (M, 2) when given. ``depth > 0`` is the exact full silhouette.
    """
    K = as_camera_matrix(K)
    w, h = image_size
    out = np.zeros((h, w), dtype=np.float32)
    T = np.asarray(T_cam_obj, dtype=np.float64)
    if uv_hull is None:
        uv_hull = project_batch(transform_points(T, caster.hull_vertices)[None], K, dist)[0]
    box = _clip_box(uv_hull, image_size)
    if box is None:
        return out
    x0, y0, x1, y1 = box
    d_cam = _pixel_directions(K, dist, image_size)[y0 : y1 + 1, x0 : x1 + 1].reshape(-1, 3)
    R, t = T[:3, :3], T[:3, 3]
    c_obj = -R.T @ t
    hit = caster.first_hit(np.repeat(c_obj[None], d_cam.shape[0], axis=0), d_cam @ R)
    z = np.where(np.isfinite(hit), hit * d_cam[:, 2], 0.0)
    out[y0 : y1 + 1, x0 : x1 + 1] = z.reshape(y1 - y0 + 1, x1 - x0 + 1)
    return out


def hull_mask(uv: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """The paper's object mask: the filled convex hull (H, W) bool of projected model vertices ``uv`` (N, 2)."""
    w, h = image_size
    m = np.zeros((h, w), dtype=np.uint8)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    uv = uv[np.isfinite(uv).all(axis=1)]
    if uv.shape[0] >= 3:
        hull = cv2.convexHull(np.round(uv).astype(np.int32).reshape(-1, 1, 2))
        cv2.fillPoly(m, [hull.reshape(-1, 2)], 1)
    return m.astype(bool)


def _bbox_xywh(uv: np.ndarray, image_size=None) -> list[float]:
    """(x, y, w, h) of points (N, 2), clipped to the image when ``image_size`` is given (BOP: bbox_obj unclipped)."""
    uv = uv[np.isfinite(uv).all(axis=1)]
    if uv.shape[0] == 0:
        return [-1, -1, -1, -1]
    x0, y0 = uv.min(axis=0)
    x1, y1 = uv.max(axis=0)
    if image_size is not None:
        w, h = image_size
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
        if x1 < x0 or y1 < y0:
            return [-1, -1, -1, -1]
    return [float(x0), float(y0), float(x1 - x0), float(y1 - y0)]


def _mask_bbox(m: np.ndarray) -> list[int]:
    ys, xs = np.nonzero(m)
    if xs.size == 0:
        return [-1, -1, -1, -1]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]


# --------------------------------------------------------------------------- clicks -> T_marker_obj


def _cameras_of(scene) -> dict[int, io.Camera]:
    return scene.cameras if hasattr(scene, "cameras") else dict(scene)


def fit_T_marker_obj(clicks, cameras: Mapping[int, io.Camera], model_keypoints, sigma_px: float = 2.0,
                     image_size: tuple[int, int] | None = None, min_angle_deg: float = MIN_RAY_ANGLE_DEG):
    """Triangulate the clicks and fit the model keypoints to them with Horn's method.

    Parameters
    ----------
    clicks : ``io.Clicks`` (or a mapping frame id -> {keypoint index: (u, v)}).
    cameras : frame id -> Camera with ``T_cam_marker``.
    model_keypoints : (N, 3) keypoints in the object frame, metres.

    Returns
    -------
    T_marker_obj : (4, 4); tri : ClickTriangulation (keypoints with < 2 views or parallel rays in ``skipped``).

    Raises ValueError naming the frame / keypoint for clicks on frames without a pose, keypoint indices outside
    the model, clicks outside the image, or fewer than 3 (or collinear) triangulated keypoints.
    """
    frames = clicks.frames if hasattr(clicks, "frames") else clicks
    P_model = np.asarray(model_keypoints, dtype=np.float64)
    n_kp = P_model.shape[0]
    for fid, kps in frames.items():
        if int(fid) not in cameras:
            raise ValueError(f"clicks on frame {fid}, which is not in the scene's scene_camera.json")
        for k in kps:
            if not 0 <= int(k) < n_kp:
                raise ValueError(f"frame {fid}: keypoint index {k} is outside the model's {n_kp} keypoints "
                                 f"(0..{n_kp - 1})")
    T_by = {f: c.T_cam_marker for f, c in cameras.items()}
    Ks = {f: c.K for f, c in cameras.items()}
    dists = {f: c.dist for f, c in cameras.items()}
    tri = triangulate_clicks(frames, T_by, Ks, dists, sigma_px=sigma_px, min_angle_deg=min_angle_deg,
                             image_size=image_size, strict=False)
    idx, Q, _ = tri.stacked()
    if idx.size < 3:
        why = "; ".join(tri.skipped.values()) or "too few keypoints clicked"
        raise ValueError(f"only {idx.size} keypoints could be triangulated ({idx.tolist()}); Horn's method needs "
                         f"at least 3 non-collinear ones. {why}")
    try:
        T = horn(P_model[idx], Q)
    except ValueError as e:
        raise ValueError(f"triangulated keypoints {idx.tolist()}: {e}") from None
    return T, tri


def refine_T_marker_obj(T_marker_obj, clicks, cameras: Mapping[int, io.Camera], model_keypoints,
                        max_iter: int = 50) -> np.ndarray:
    """Maximum-likelihood ``T_marker_obj`` under Gaussian click noise: minimise the clicks' reprojection error.

    Starts from Horn's fit and adjusts the 6 pose parameters so the model keypoints, projected with each
    clicked frame's ``T_cam_marker``, K and distortion, land on the clicks (Levenberg-Marquardt, scipy).
    Beyond the paper's triangulate-then-Horn: it uses the rigidity of the model while fitting, so the depth
    uncertainty of each triangulated point no longer enters; the notebook compares both.
    """
    from scipy.optimize import least_squares

    frames = clicks.frames if hasattr(clicks, "frames") else clicks
    P = np.asarray(model_keypoints, dtype=np.float64)
    T0 = np.asarray(T_marker_obj, dtype=np.float64)
    T_co, Ks, Ds, Pk, uv = [], [], [], [], []
    for f, kps in sorted(frames.items()):
        cam = cameras[int(f)]
        for k, c in sorted(kps.items()):
            T_co.append(cam.T_cam_marker @ T0)
            Ks.append(cam.K)
            Ds.append(_dist12(cam.dist))
            Pk.append(P[int(k)])
            uv.append(c)
    T_co, Ks, Ds, Pk, uv = (np.array(a) for a in (T_co, Ks, Ds, Pk, uv))

    def residuals(x):
        # Perturbation in the object frame, about the model origin: X_obj' = R(x[:3]) X_obj + x[3:].
        Xo = Pk @ R_from_rvec(x[:3]).T + x[3:]
        Xc = np.einsum("cij,cj->ci", T_co[:, :3, :3], Xo) + T_co[:, :3, 3]
        return (project_batch(Xc[:, None], Ks, Ds)[:, 0] - uv).ravel()

    sol = least_squares(residuals, np.zeros(6), method="lm", max_nfev=max_iter * 7,
                        x_scale=[1, 1, 1, 0.01, 0.01, 0.01])
    return T0 @ make_T(R_from_rvec(sol.x[:3]), sol.x[3:])


# --------------------------------------------------------------------------- the label set


@dataclass
class LabelSet:
    """Labels of one object in every frame with a camera pose.

    ``frame_ids`` (F,), ``T_cam_obj`` (F, 4, 4), ``keypoints`` (F, N, 2) px, ``visible`` (F, N) bool,
    ``bbox_obj`` (F, 4) x, y, w, h of the projected model vertices (unclipped, BOP), ``T_marker_obj`` (4, 4),
    ``triangulation``, ``no_pose`` (frames of the scene without a camera pose, not labelled),
    ``T_marker_obj_horn`` (Horn's fit; equals ``T_marker_obj`` unless ``refined``).
    """

    obj_id: int
    T_marker_obj: np.ndarray
    frame_ids: np.ndarray
    T_cam_marker: np.ndarray
    T_cam_obj: np.ndarray
    keypoints: np.ndarray
    visible: np.ndarray
    bbox_obj: np.ndarray
    image_size: tuple[int, int]
    triangulation: ClickTriangulation
    clicks: io.Clicks
    model_keypoints: np.ndarray
    no_pose: list[int] = field(default_factory=list)
    report: dict = field(default_factory=dict)
    T_marker_obj_horn: np.ndarray | None = None
    refined: bool = False

    def index(self, fid: int) -> int:
        hit = np.flatnonzero(self.frame_ids == int(fid))
        if hit.size == 0:
            raise ValueError(f"frame {fid} is not labelled (no camera pose or not in the scene)")
        return int(hit[0])


def _image_size(scene, image_size):
    if image_size is not None:
        return int(image_size[0]), int(image_size[1])
    for fid in scene.frame_ids:
        p = scene.rgb_path(fid)
        if p.is_file():
            img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            if img is not None:
                return int(img.shape[1]), int(img.shape[0])
    raise ValueError(f"{scene.root}: no readable rgb/ image to take the image size from; pass image_size")


def _as_clicks(clicks) -> io.Clicks:
    if isinstance(clicks, io.Clicks):
        return clicks
    if isinstance(clicks, (str, Path)):
        return io.read_clicks(clicks)
    return io.Clicks(obj_id=1, frames={int(f): {int(k): np.asarray(uv, float) for k, uv in kps.items()}
                                       for f, kps in dict(clicks).items()})


def label_scene(scene, clicks, keypoints: io.Keypoints, mesh=None, *, sigma_px: float = 2.0,
                occlusion: bool = True, image_size: tuple[int, int] | None = None,
                min_angle_deg: float = MIN_RAY_ANGLE_DEG, caster: MeshCaster | None = None,
                refine: bool = True) -> LabelSet:
    """Labels for every frame of ``scene`` (a ``io.BopScene`` or its folder) from a few clicks.

    Parameters
    ----------
    scene : BopScene or path; its scene_camera.json must carry cam_R_w2c / cam_t_w2c (``T_cam_marker``).
    clicks : ``io.Clicks``, a click-file path, or frame id -> {keypoint index: (u, v)}.
    keypoints : the object's model keypoints (``io.read_keypoints``).
    mesh : trimesh.Trimesh in metres (``io.read_mesh``) or None; gives the bounding box (projected vertices)
        and self-occlusion. Without it the box is that of the projected keypoints.
    sigma_px : the assumed click noise (px), used for the covariances.
    occlusion : test keypoints for self-occlusion (mesh) and scene occlusion (depth, where present).
    refine : after Horn (the paper), refine the pose on the clicks' reprojection error
        (:func:`refine_T_marker_obj`); False gives the paper's method alone.

    Returns
    -------
    LabelSet (its ``report`` is filled by :func:`label_report`).
    """
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    clicks = _as_clicks(clicks)
    size = _image_size(scene, image_size)
    P_model = np.asarray(keypoints.points, dtype=np.float64)
    T_horn, tri = fit_T_marker_obj(clicks, scene.cameras, P_model, sigma_px, size, min_angle_deg)
    T_marker_obj = refine_T_marker_obj(T_horn, clicks, scene.cameras, P_model) if refine else T_horn
    fids = np.array([f for f in scene.frame_ids if scene.cameras[f].T_cam_marker is not None], dtype=int)
    no_pose = [int(f) for f in scene.frame_ids if scene.cameras[f].T_cam_marker is None]
    if fids.size == 0:
        raise ValueError(f"{scene.root}/scene_camera.json has no frame with a camera pose (cam_R_w2c/cam_t_w2c)")
    T_cm = np.stack([scene.cameras[f].T_cam_marker for f in fids])
    Ks = np.stack([scene.cameras[f].K for f in fids])
    D = np.stack([_dist12(scene.cameras[f].dist) for f in fids])
    uv, _, T_co = propagate(T_marker_obj, T_cm, P_model, Ks, D)
    if mesh is not None and caster is None:
        caster = MeshCaster(mesh)
    bbox = bbox_batch(T_co, caster.hull_vertices if caster is not None else P_model, Ks, D)
    depths = None
    if occlusion:
        depths = {i: scene.depth(int(f)) for i, f in enumerate(fids) if scene.has_depth(int(f))}
    vis = keypoint_visibility(caster if occlusion else None, T_co, P_model, uv, size, depths)
    return LabelSet(obj_id=int(keypoints.obj_id), T_marker_obj=T_marker_obj, frame_ids=fids, T_cam_marker=T_cm,
                    T_cam_obj=T_co, keypoints=uv, visible=vis, bbox_obj=bbox, image_size=size, triangulation=tri,
                    clicks=clicks, model_keypoints=P_model, no_pose=no_pose, T_marker_obj_horn=T_horn,
                    refined=bool(refine))


# --------------------------------------------------------------------------- sample clicks, real-data scenes


def _gt_pose(scene, fid: int, obj_id: int):
    if scene.gt is None:
        raise ValueError(f"{scene.root} has no scene_gt.json to simulate clicks from")
    for inst in scene.gt.get(int(fid), []):
        if inst.obj_id == obj_id:
            return inst.T_cam_obj
    return None


def simulate_clicks(scene, keypoints: io.Keypoints, frames: Sequence[int], kp_indices: Sequence[int],
                    noise_px: float = 2.0, seed: int = 0, obj_id: int | None = None) -> io.Clicks:
    """Clicks a careful annotator would make, from ground truth: the GT projection of each keypoint plus noise.

    Parameters
    ----------
    scene : BopScene (or folder) with scene_gt.json (the true ``T_cam_obj``) and scene_camera.json (K, dist).
    keypoints : model keypoints; ``obj_id`` defaults to ``keypoints.obj_id``.
    frames, kp_indices : which frames and keypoints to click.
    noise_px : standard deviation (px) of isotropic Gaussian click noise.
    seed : seed of the noise.

    Returns
    -------
    io.Clicks with ``frames[f][k] = uv`` (as captured, i.e. with the lens distortion of the images).
    """
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    obj_id = int(keypoints.obj_id if obj_id is None else obj_id)
    rng = np.random.default_rng(seed)
    P = np.asarray(keypoints.points)[list(kp_indices)]
    out: dict[int, dict[int, np.ndarray]] = {}
    for fid in frames:
        T = _gt_pose(scene, fid, obj_id)
        if T is None:
            raise ValueError(f"frame {fid} has no ground truth of obj_id {obj_id}")
        cam = scene.cameras[int(fid)]
        uv = project_points(transform_points(T, P), cam.K, cam.dist) + rng.normal(0.0, noise_px, (len(P), 2))
        out[int(fid)] = {int(k): uv[i] for i, k in enumerate(kp_indices)}
    return io.Clicks(obj_id=obj_id, frames=out)


def _choose_by_uncertainty(vis, P, n, n_kp, sigma_px, max_combos, T_cam_obj, Ks, start=None):
    """The frames and keypoints (indices) with the smallest predicted label error, or None.

    The score is the mean over the candidate frames of the first-order pixel spread of all model keypoints,
    for the maximum-likelihood pose (:func:`ml_pose_covariance`) from ``sigma_px`` clicks on the chosen
    keypoints in the chosen frames (object frame = marker frame, ground-truth ``T_cam_obj``). Exhaustive when
    there are at most ``max_combos`` frame combinations (keypoint subsets too, up to 30 per combination);
    else local search (single-frame swaps) from ``start``, keypoints by farthest-point sampling.
    """
    import itertools

    m = len(T_cam_obj)
    G = _pose_jacobians(T_cam_obj, Ks, np.eye(4), P)  # (m, K, 2, 6)
    info_fk = np.einsum("fkai,fkaj->fkij", G, G)  # (m, K, 6, 6), per px^2
    eval_sel = np.linspace(0, m - 1, min(m, 60)).round().astype(int)
    G_eval = G[eval_sel]

    def predicted(info):
        cov6 = sigma_px**2 * np.linalg.pinv(info)
        var = np.einsum("fnad,de,fnae->fn", G_eval, cov6, G_eval)
        return float(np.mean(np.sqrt(np.mean(np.maximum(var, 0), axis=1))))

    def score(c, all_subsets=True):
        common = np.flatnonzero(np.logical_and.reduce(vis[c]))
        if common.size < n_kp:
            return np.inf, None
        per_kp = info_fk[c].sum(axis=0)  # (K, 6, 6)
        if all_subsets and math.comb(common.size, n_kp) <= 30:
            subsets = [list(s) for s in itertools.combinations(common.tolist(), n_kp)]
        else:
            subsets = [_farthest(P, common, n_kp)]
        return min(((predicted(per_kp[ks].sum(axis=0)), ks) for ks in subsets), key=lambda t: t[0])

    if math.comb(m, n) <= max_combos:
        best, best_err = None, np.inf
        for combo in itertools.combinations(range(m), n):
            e, ks = score(list(combo))
            if e < best_err:
                best, best_err = (list(combo), ks), e
        return best
    if start is None:
        return None
    # Too many combinations: improve a start set by swapping one frame at a time while the error drops.
    c = list(start)
    err = score(c, all_subsets=False)[0]
    for _ in range(3):
        improved = False
        for j in range(n):
            for alt in range(m):
                if alt in c:
                    continue
                trial = c[:j] + [alt] + c[j + 1:]
                e = score(trial, all_subsets=False)[0]
                if e < err:
                    c, err, improved = trial, e, True
        if not improved:
            break
    e, ks = score(c)
    return (c, ks) if ks is not None else None


def _farthest(P: np.ndarray, idx: np.ndarray, n: int) -> list[int]:
    """``n`` of the keypoints ``idx`` spread out in 3D (farthest-point sampling from the most outlying)."""
    pts = P[idx]
    pick = [int(np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))]
    while len(pick) < n:
        dmin = np.linalg.norm(pts[:, None] - pts[pick][None], axis=2).min(axis=1)
        pick.append(int(np.argmax(dmin)))
    return [int(idx[i]) for i in pick]


def _spread_frames(ang: np.ndarray, vis: np.ndarray, n: int, n_kp: int):
    """Greedy farthest-point choice of n frames by view angle sharing >= n_kp visible keypoints (or None)."""
    m = len(ang)
    best, best_score = None, -1.0
    for start in range(m):
        chosen = [start]
        common = vis[start].copy()
        while len(chosen) < n:
            ok = (vis & common).sum(axis=1) >= n_kp
            ok[chosen] = False
            if not ok.any():
                break
            nxt = int(np.argmax(np.where(ok, ang[:, chosen].min(axis=1), -1.0)))
            chosen.append(nxt)
            common &= vis[nxt]
        if len(chosen) == n:
            sc = ang[np.ix_(chosen, chosen)][np.triu_indices(n, 1)].min()
            if sc > best_score:
                best, best_score = chosen, sc
    return best


def choose_click_frames(scene, keypoints: io.Keypoints, mesh=None, n_frames: int = 5, n_keypoints: int = 6,
                        candidates: Sequence[int] | None = None, obj_id: int | None = None,
                        min_visib_fract: float = 0.3, image_size: tuple[int, int] | None = None,
                        sigma_px: float = 2.0, max_combos: int = 20000) -> tuple[list[int], list[int]]:
    """Pick the frames and keypoints to click: distinct viewpoints, keypoints visible in all (paper, IV-A).

    With at most ``max_combos`` frame combinations, every combination (and every keypoint subset of up to 30)
    is scored by the label error it predicts — the first-order pixel error of all model keypoints over the
    candidate frames, for the pose fitted to ``sigma_px``-noisy clicks (ground-truth poses; the refined,
    maximum-likelihood fit of :func:`label_scene`) — and the best is kept: widely spread views and keypoints
    that pin the rotation. With more combinations, a greedy farthest-point choice of viewing directions is
    improved by single-frame swaps under the same score.
    Chosen keypoints are visible in every chosen frame: in the image, not self-occluded, and not occluded
    per the scene's scene_kpts.json where it exists. Frames with ``visib_fract`` < ``min_visib_fract``
    (scene_gt_info.json) are not candidates.

    Returns (frame ids, keypoint indices), both sorted.
    """
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    obj_id = int(keypoints.obj_id if obj_id is None else obj_id)
    size = _image_size(scene, image_size)
    caster = MeshCaster(mesh) if mesh is not None else None
    P = np.asarray(keypoints.points)
    cand, centres, vis_sets, T_co, Ks = [], [], [], [], []
    for fid in (scene.frame_ids if candidates is None else candidates):
        T = _gt_pose(scene, fid, obj_id)
        if T is None or scene.cameras[int(fid)].T_cam_marker is None:
            continue
        inst = [i.obj_id for i in scene.gt[int(fid)]].index(obj_id)
        if scene.gt_info is not None and scene.gt_info.get(int(fid)):
            vf = scene.gt_info[int(fid)][inst].get("visib_fract")
            if vf is not None and vf < min_visib_fract:
                continue
        cam = scene.cameras[int(fid)]
        uv = project_points(transform_points(T, P), cam.K, cam.dist)
        vis = keypoint_visibility(caster, T[None], P, uv[None], size)[0]
        if scene.kpts is not None and scene.kpts.get(int(fid)):
            rows = [r for r in scene.kpts[int(fid)] if r["obj_id"] == obj_id]
            if rows and rows[0]["keypoints"].shape[0] == len(P):
                vis &= rows[0]["keypoints"][:, 2] > 0
        cand.append(int(fid))
        centres.append(invert_T(T)[:3, 3])
        vis_sets.append(vis)
        T_co.append(T)
        Ks.append(cam.K)
    if len(cand) < n_frames:
        raise ValueError(f"only {len(cand)} candidate frames show obj_id {obj_id}; {n_frames} requested")
    centres, vis_sets = np.array(centres), np.array(vis_sets)
    views = centres / np.linalg.norm(centres, axis=1, keepdims=True)
    ang = np.degrees(np.arccos(np.clip(views @ views.T, -1, 1)))
    start = _spread_frames(ang, vis_sets, n_frames, n_keypoints) if math.comb(len(cand), n_frames) > max_combos \
        else None
    pick = _choose_by_uncertainty(vis_sets, P, n_frames, n_keypoints, sigma_px, max_combos, np.array(T_co),
                                  np.array(Ks), start)
    if pick is None:
        raise ValueError(f"no {n_frames} of the {len(cand)} candidate frames share {n_keypoints} visible keypoints; "
                         "ask for fewer frames or keypoints")
    return sorted(cand[i] for i in pick[0]), sorted(pick[1])


def write_sample_clicks(scene, keypoints: io.Keypoints, mesh, out, n_frames: int = 5, n_keypoints: int = 6,
                        noise_px: float = 2.0, seed: int = 0, overwrite: bool = False) -> Path:
    """Write a simulated click file for a sample video (how data_samples/clicks/*.json were made).

    Frames and keypoints come from :func:`choose_click_frames` over the frames of ``scene`` (use the quick
    render: its frame ids exist in the full render too), the clicks from :func:`simulate_clicks` (ground-truth
    projection + ``noise_px`` Gaussian noise, ``seed``). The file is a normal click file with a ``note``
    saying that it was simulated and how.
    """
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    frames, ks = choose_click_frames(scene, keypoints, mesh, n_frames=n_frames, n_keypoints=n_keypoints)
    clicks = simulate_clicks(scene, keypoints, frames, ks, noise_px=noise_px, seed=seed)
    manifest = scene.root.parent / ".complete"
    renderer = io.read_json(manifest).get("renderer") if manifest.is_file() else None
    data = {
        "note": (f"simulated clicks, not a human's: ground-truth projection of keypoints {ks} in frames {frames} of "
                 f"the rendered twin scene '{scene.root.name}' plus {noise_px:g} px Gaussian noise (seed {seed}); made "
                 "by helpers.labeling.write_sample_clicks"),
        "made_from": {"scene": scene.root.name, "renderer": renderer, "noise_px": noise_px, "seed": seed},
        "obj_id": int(clicks.obj_id),
        "frames": {str(f): {str(k): [round(float(x), 3) for x in uv] for k, uv in kps.items()}
                   for f, kps in clicks.frames.items()},
    }
    return io.write_json(out, data, overwrite=overwrite)


SAMPLE_CLICK_SCENES = ("train_a", "train_b", "train_c")


def make_sample_click_files(generated=None, out=None, overwrite: bool = True) -> list[Path]:
    """(Re)make data_samples/clicks/<scene>.json for the sample training videos (seeds 0, 1, 2).

    Run it on the quick render (``WORKBOOK_QUICK=1``): its frame ids exist in the full render too. The files
    record the renderer version they were made from; re-run this after the samples' renderer changes.
    """
    from ..core import config

    generated = Path(generated) if generated is not None else config.GENERATED
    out = Path(out) if out is not None else config.DATA_SAMPLES / "clicks"
    kp = io.read_keypoints(config.DATA_SAMPLES / "models" / "obj_000001_keypoints.json")
    mesh = io.read_mesh(config.DATA_SAMPLES / "models" / "obj_000001.ply")
    return [write_sample_clicks(generated / name, kp, mesh, out / f"{name}.json", seed=i, overwrite=overwrite)
            for i, name in enumerate(SAMPLE_CLICK_SCENES)]


def scene_with_object_as_marker(src, marker_obj_id: int, out, keep_obj_ids: Sequence[int] | None = None,
                                overwrite: bool = False) -> io.BopScene:
    """A scene whose "marker" is one object's ground-truth pose: real frames with known camera motion.

    Writes ``out/scene_camera.json`` with ``T_cam_marker = T_cam_obj`` of ``marker_obj_id`` (frames without
    that object get no pose), ``out/scene_gt.json`` / ``scene_gt_info.json`` with the objects ``keep_obj_ids``
    (all others by default) and links ``rgb/`` ``depth/``. Used for LM-O, where the camera moves around a
    static table and every object has ground truth.
    """
    src_scene = io.BopScene(src)
    if src_scene.gt is None:
        raise ValueError(f"{src}: scene_gt.json is needed to take a marker from an object")
    out = Path(out)
    cams, gt, info = {}, {}, {}
    for fid in src_scene.frame_ids:
        cam = src_scene.cameras[fid]
        T = _gt_pose(src_scene, fid, marker_obj_id)
        cams[fid] = io.Camera(K=cam.K, depth_scale=cam.depth_scale, T_cam_marker=T, dist=cam.dist,
                                   extra=dict(cam.extra))
        insts = src_scene.gt.get(fid, [])
        keep = [i for i, g in enumerate(insts) if g.obj_id != marker_obj_id
                and (keep_obj_ids is None or g.obj_id in keep_obj_ids)]
        gt[fid] = [insts[i] for i in keep]
        if src_scene.gt_info is not None and fid in src_scene.gt_info:
            info[fid] = [src_scene.gt_info[fid][i] for i in keep]
    io.write_scene_camera(out / "scene_camera.json", cams, overwrite=overwrite)
    io.write_scene_gt(out / "scene_gt.json", gt, overwrite=overwrite)
    if info:
        io.write_scene_gt_info(out / "scene_gt_info.json", info, overwrite=overwrite)
    io.link_scene_images(src_scene.root, out)
    return io.BopScene(out)


def label_errors(labels: LabelSet, truth_scene, obj_id: int | None = None) -> dict:
    """Compare labels with ground truth: per-frame keypoint pixel errors and the pose error.

    ``truth_scene`` holds the true ``T_cam_obj`` (scene_gt.json) with the cameras of the labels. Returns
    ``{"frame_ids" (F,), "px" (F, N) errors of every keypoint, "t_mm" (F,), "rot_deg" (F,)}`` over the labelled
    frames that have ground truth.
    """
    if not isinstance(truth_scene, io.BopScene):
        truth_scene = io.BopScene(truth_scene)
    obj_id = labels.obj_id if obj_id is None else int(obj_id)
    fids, px, t_mm, rot = [], [], [], []
    for i, fid in enumerate(labels.frame_ids):
        T = _gt_pose(truth_scene, int(fid), obj_id)
        if T is None:
            continue
        cam = truth_scene.cameras[int(fid)]
        uv = project_points(transform_points(T, labels.model_keypoints), cam.K, cam.dist)
        fids.append(int(fid))
        px.append(np.linalg.norm(labels.keypoints[i] - uv, axis=1))
        t_mm.append(1000 * np.linalg.norm(labels.T_cam_obj[i, :3, 3] - T[:3, 3]))
        rot.append(rotation_error_deg(T[:3, :3], labels.T_cam_obj[i, :3, :3]))
    return {"frame_ids": np.array(fids, dtype=int), "px": np.array(px).reshape(len(fids), -1),
            "t_mm": np.array(t_mm), "rot_deg": np.array(rot)}


# --------------------------------------------------------------------------- label uncertainty


def _small_rotations(rng: np.random.Generator, n: int, sigma_rad: float) -> np.ndarray:
    """(n, 3, 3) rotations with Gaussian rotation vectors of ``sigma_rad`` per axis."""
    return np.stack([R_from_rvec(r) for r in rng.normal(0.0, sigma_rad, (n, 3))]) if n else np.zeros((0, 3, 3))


def _perturb_poses(T: np.ndarray, rng: np.random.Generator, sigma_rad: float, sigma_m: float) -> np.ndarray:
    """``T'`` = dT @ T with dT a random rotation (sigma_rad per axis) and translation (sigma_m per axis)."""
    n = T.shape[0]
    dT = np.tile(np.eye(4), (n, 1, 1))
    dT[:, :3, :3] = _small_rotations(rng, n, sigma_rad)
    dT[:, :3, 3] = rng.normal(0.0, sigma_m, (n, 3))
    return dT @ T


def monte_carlo_uncertainty(labels: LabelSet, cameras: Mapping[int, io.Camera], sigma_px: float = 2.0,
                            marker_sigma_deg: float = 0.1, marker_sigma_mm: float = 1.0, n_samples: int = 100,
                            seed: int = 0, min_angle_deg: float = MIN_RAY_ANGLE_DEG) -> dict:
    """Predicted label uncertainty per frame by Monte Carlo over click noise and marker-pose error.

    Each sample re-draws every click (Gaussian, ``sigma_px`` per axis) and every frame's ``T_cam_marker``
    (rotation ``marker_sigma_deg`` per axis, translation ``marker_sigma_mm`` per axis, in the camera frame),
    re-triangulates, re-fits Horn and re-projects all model keypoints into every frame with that frame's drawn
    marker pose (and re-refines when the labels were refined). The spread of the projections around the labels
    is the predicted error.

    Returns
    -------
    dict with ``sigma_px`` (F,) the RMS 2D deviation over samples and keypoints per frame, ``kp_sigma_px``
    (F, N), ``T_marker_obj`` (S, 4, 4) the sampled poses, ``pose_sigma_mm`` / ``pose_sigma_deg`` (the RMS
    translation and rotation spread of ``T_marker_obj``) and ``n_samples`` (samples that gave a pose).
    """
    rng = np.random.default_rng(seed)
    idx = labels.triangulation.indices()
    fids = labels.frame_ids
    F, N = labels.keypoints.shape[:2]
    Ks = np.stack([cameras[int(f)].K for f in fids])
    D = np.stack([_dist12(cameras[int(f)].dist) for f in fids])
    sig_r, sig_t = np.radians(marker_sigma_deg), marker_sigma_mm / 1000.0
    dev2 = np.zeros((F, N))
    Ts = []
    pos = {int(f): i for i, f in enumerate(fids)}
    for _ in range(n_samples):
        T_cm = _perturb_poses(labels.T_cam_marker, rng, sig_r, sig_t)
        frames = {}
        for f, kps in labels.clicks.frames.items():
            frames[f] = {k: uv + rng.normal(0.0, sigma_px, 2) for k, uv in kps.items() if k in set(idx.tolist())}
        T_by = {f: T_cm[pos[f]] for f in frames}
        tri = triangulate_clicks(frames, T_by, {f: cameras[f].K for f in frames}, {f: cameras[f].dist for f in frames},
                                 min_angle_deg=min_angle_deg, strict=False)
        j, Q, _ = tri.stacked()
        if j.size < 3:
            continue
        try:
            T = horn(labels.model_keypoints[j], Q)
        except ValueError:
            continue
        if labels.refined:
            cams_s = {f: io.Camera(K=cameras[f].K, T_cam_marker=T_by[f], dist=cameras[f].dist) for f in frames}
            T = refine_T_marker_obj(T, frames, cams_s, labels.model_keypoints)
        Ts.append(T)
        uv, _, _ = propagate(T, T_cm, labels.model_keypoints, Ks, D)
        dev2 += np.nan_to_num(np.sum((uv - labels.keypoints) ** 2, axis=2), nan=0.0)
    S = max(len(Ts), 1)
    kp_sigma = np.sqrt(dev2 / S)
    Ts = np.array(Ts).reshape(-1, 4, 4)
    dt = 1000 * np.linalg.norm(Ts[:, :3, 3] - labels.T_marker_obj[:3, 3], axis=1) if len(Ts) else np.zeros(0)
    dr = np.array([rotation_error_deg(labels.T_marker_obj[:3, :3], T[:3, :3]) for T in Ts])
    return {"sigma_px": np.sqrt(np.mean(kp_sigma**2, axis=1)), "kp_sigma_px": kp_sigma, "T_marker_obj": Ts,
            "pose_sigma_mm": float(np.sqrt(np.mean(dt**2))) if dt.size else float("nan"),
            "pose_sigma_deg": float(np.sqrt(np.mean(dr**2))) if dr.size else float("nan"), "n_samples": len(Ts)}


def _skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    z = np.zeros(a.shape[:-1])
    return np.stack([np.stack([z, -a[..., 2], a[..., 1]], -1), np.stack([a[..., 2], z, -a[..., 0]], -1),
                     np.stack([-a[..., 1], a[..., 0], z], -1)], -2)


def linear_pose_covariance(T_marker_obj: np.ndarray, points_obj: np.ndarray, point_covs: np.ndarray) -> np.ndarray:
    """First-order covariance (6, 6) of Horn's ``T_marker_obj`` from the covariances of the fitted points.

    The perturbation is ``[omega, tau]`` applied on the left (marker frame): ``R' = exp([omega]x) R``,
    ``t' = t + tau``. For the unweighted least-squares fit, ``cov = H^-1 (sum_k J_k^T S_k J_k) H^-1`` with
    ``J_k = [-[R p_k]x, I]``, ``H = sum_k J_k^T J_k`` and ``S_k`` the (3, 3) covariance of target point k.
    """
    Rp = np.asarray(points_obj) @ np.asarray(T_marker_obj)[:3, :3].T
    J = np.concatenate([-_skew(Rp), np.broadcast_to(np.eye(3), Rp.shape[:1] + (3, 3))], axis=2)  # (M, 3, 6)
    H_inv = np.linalg.pinv(np.einsum("mki,mkj->ij", J, J))
    B = np.einsum("mki,mkl,mlj->ij", J, point_covs, J)
    return H_inv @ B @ H_inv


def _pose_jacobians(T_cam_marker: np.ndarray, K: np.ndarray, T_marker_obj, points_obj) -> np.ndarray:
    """Pixel Jacobians (F, N, 2, 6) of N model points in F frames w.r.t. the pose ``[omega, tau]``.

    The perturbation is that of :func:`linear_pose_covariance` (left, marker axes, about the object origin);
    pinhole projection (first order: lens distortion changes it little).
    """
    Xm = np.asarray(points_obj) @ T_marker_obj[:3, :3].T + T_marker_obj[:3, 3]
    Rp = Xm - T_marker_obj[:3, 3]
    J = np.concatenate([-_skew(Rp), np.broadcast_to(np.eye(3), Rp.shape[:1] + (3, 3))], axis=2)  # (N, 3, 6)
    R = T_cam_marker[:, :3, :3]
    Xc = np.einsum("fij,nj->fni", R, Xm) + T_cam_marker[:, None, :3, 3]
    Kf = np.broadcast_to(K, (R.shape[0], 3, 3)) if np.ndim(K) == 2 else K
    fx, fy = Kf[:, 0, 0, None], Kf[:, 1, 1, None]
    x, y, z = Xc[..., 0], Xc[..., 1], Xc[..., 2]
    Jp = np.zeros(Xc.shape[:2] + (2, 3))
    Jp[..., 0, 0] = fx / z
    Jp[..., 0, 2] = -fx * x / z**2
    Jp[..., 1, 1] = fy / z
    Jp[..., 1, 2] = -fy * y / z**2
    return np.einsum("fnab,fbc,ncd->fnad", Jp, R, J)


def _pixel_sigma_linear(T_cam_marker: np.ndarray, K: np.ndarray, T_marker_obj, points_obj, cov6) -> np.ndarray:
    """Per-frame RMS 2D std (F,) of the projected keypoints from a pose covariance (pinhole, first order)."""
    G = _pose_jacobians(T_cam_marker, K, T_marker_obj, points_obj)
    var = np.einsum("fnad,de,fnae->fn", G, cov6, G)
    return np.sqrt(np.mean(np.maximum(var, 0.0), axis=1))


def _click_information(labels: LabelSet, cameras, frames: Mapping) -> np.ndarray:
    """Fisher information (6, 6) of the clicks ``frames`` (frame -> keypoints) about the pose, per px^2."""
    info = np.zeros((6, 6))
    for f, ks in frames.items():
        cam = cameras[int(f)]
        ks = sorted(ks)
        G = _pose_jacobians(cam.T_cam_marker[None], cam.K, labels.T_marker_obj, labels.model_keypoints[ks])[0]
        info += np.einsum("nai,naj->ij", G, G)
    return info


def ml_pose_covariance(labels: LabelSet, cameras: Mapping[int, io.Camera], sigma_px: float = 2.0,
                       frames: Mapping | None = None) -> np.ndarray:
    """First-order covariance (6, 6) of the refined (maximum-likelihood) pose: ``sigma^2 (G^T G)^-1``.

    ``G`` stacks the pixel Jacobians (:func:`linear_pose_covariance`'s perturbation) of every click.
    """
    info = _click_information(labels, cameras, labels.clicks.frames if frames is None else frames)
    return sigma_px**2 * np.linalg.pinv(info)


def next_frame_to_annotate(labels: LabelSet, cameras: Mapping[int, io.Camera], sigma_px: float = 2.0,
                           exclude: Sequence[int] = (), top: int = 5, max_eval_frames: int = 120) -> list[dict]:
    """Rank frames by how much clicking them would reduce the predicted label uncertainty (first order).

    For refined labels (maximum likelihood), clicking frame c adds the Fisher information of every keypoint
    visible there (:func:`ml_pose_covariance`). For Horn's labels (``refined=False``), clicking frame c adds,
    for every triangulated keypoint visible in c, one more ray to its triangulation; the point covariances
    shrink (:func:`helpers.triangulation.triangulation_covariance`), the Horn pose covariance with them
    (:func:`linear_pose_covariance`). Either way the score is the mean predicted pixel uncertainty over the
    video (click noise only). Returns the current value ``{"frame": None, "sigma_px_after": now}`` and then
    the ``top`` frames as ``{"frame", "sigma_px_after", "reduction_px"}``, best first.
    """
    idx, Q, covs = labels.triangulation.stacked()
    fids = labels.frame_ids
    centres = np.stack([invert_T(T)[:3, 3] for T in labels.T_cam_marker])  # camera centres, marker frame
    eval_sel = np.linspace(0, len(fids) - 1, min(len(fids), max_eval_frames)).round().astype(int)
    Ks = np.stack([cameras[int(f)].K for f in fids])
    focal = 0.5 * (Ks[:, 0, 0] + Ks[:, 1, 1])
    clicked = set(labels.clicks.frames) | {int(f) for f in exclude}
    if labels.refined:
        # Maximum-likelihood pose: clicking frame c adds the information of its visible keypoints.
        info0 = _click_information(labels, cameras, labels.clicks.frames)
        G_all = _pose_jacobians(labels.T_cam_marker, Ks, labels.T_marker_obj, labels.model_keypoints)
        G_eval = G_all[eval_sel]

        def sigma_of(info):
            cov6 = sigma_px**2 * np.linalg.pinv(info)
            var = np.einsum("fnad,de,fnae->fn", G_eval, cov6, G_eval)
            return float(np.mean(np.sqrt(np.mean(np.maximum(var, 0), axis=1))))

        now = sigma_of(info0)
        out = []
        for i, f in enumerate(fids):
            if int(f) in clicked or labels.visible[i].sum() < 3:
                continue
            Gi = G_all[i, labels.visible[i]]
            after = sigma_of(info0 + np.einsum("nai,naj->ij", Gi, Gi))
            out.append({"frame": int(f), "sigma_px_after": after, "reduction_px": now - after})
        out.sort(key=lambda d: -d["reduction_px"])
        return [{"frame": None, "sigma_px_after": now, "reduction_px": 0.0}] + out[:top]

    def mean_sigma(point_covs):
        cov6 = linear_pose_covariance(labels.T_marker_obj, labels.model_keypoints[idx], point_covs)
        return float(np.mean(_pixel_sigma_linear(labels.T_cam_marker[eval_sel], Ks[eval_sel], labels.T_marker_obj,
                                                 labels.model_keypoints, cov6)))

    # A and B of the sandwich per keypoint, from its clicked frames.
    A, B = [], []
    for k, q in zip(idx, Q, strict=True):
        tk = labels.triangulation.points[int(k)]
        a, b = np.zeros((3, 3)), np.zeros((3, 3))
        for f in tk.frames:
            i = labels.index(f)
            d = q - centres[i]
            r = np.linalg.norm(d)
            P = np.eye(3) - np.outer(d, d) / r**2
            a += P
            b += (sigma_px * r / focal[i]) ** 2 * P
        A.append(a)
        B.append(b)
    A, B = np.array(A), np.array(B)
    now = mean_sigma(covs)
    kp_vis = labels.visible[:, idx]
    out = []
    for i, f in enumerate(fids):
        if int(f) in clicked or not kp_vis[i].any():
            continue
        A2, B2 = A.copy(), B.copy()
        d = Q - centres[i]
        r = np.linalg.norm(d, axis=1)
        P = np.eye(3)[None] - d[:, :, None] * d[:, None, :] / r[:, None, None] ** 2
        m = kp_vis[i]
        A2[m] += P[m]
        B2[m] += (sigma_px * r[m] / focal[i])[:, None, None] ** 2 * P[m]
        Ai = np.linalg.inv(A2)
        after = mean_sigma(Ai @ B2 @ Ai)
        out.append({"frame": int(f), "sigma_px_after": after, "reduction_px": now - after})
    out.sort(key=lambda d: -d["reduction_px"])
    return [{"frame": None, "sigma_px_after": now, "reduction_px": 0.0}] + out[:top]


# --------------------------------------------------------------------------- is the object still there?


def appearance_scores(scene, labels: LabelSet, mesh, reference_frames: Sequence[int] | None = None,
                      n_samples: int = 1500, max_shift_px: int = 24, step_px: int = 3, seed: int = 0,
                      color_tol: float = 25.0) -> dict:
    """Image evidence, per labelled frame, that the object is where its label puts it.

    The model's surface is sampled (``n_samples`` points); each point's colour is read in the reference
    frames (the clicked ones, where the clicks vouch for the pose) where it is visible, and the median kept.
    In every frame the visible points are projected with the label's pose and their colours compared with the
    reference (after a per-frame gain); the score is the fraction that match within ``color_tol``. The same
    score is computed with the projections shifted by every offset up to ``max_shift_px``: if the object is
    there, the unshifted score is a peak; if it moved, it is not. Returns per frame ``score`` (match fraction
    at the label), ``peak_z`` (the label's score above the median over shifts, in robust standard deviations),
    ``best_shift_px`` (|offset| of the best score) and ``n_points`` (points compared; few means not
    verifiable), plus ``confirmed`` (bool): peak_z >= CONFIRM_PEAK_Z and best shift <= CONFIRM_SHIFT_PX, with
    >= 50 points.
    Where a depth image exists, ``free_space`` is the fraction of model pixels where the measured depth is
    behind the model (the camera sees through the labelled object: it is not there).
    """
    import trimesh

    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    caster = MeshCaster(mesh)
    pts, face = trimesh.sample.sample_surface(mesh, n_samples, seed=seed)
    nrm = mesh.face_normals[face]
    F, M = len(labels.frame_ids), len(pts)
    refs = list(labels.clicks.frames) if reference_frames is None else list(reference_frames)
    sh = np.arange(-max_shift_px, max_shift_px + 1, step_px, dtype=np.float32)
    S = np.stack(np.meshgrid(sh, sh), -1).reshape(-1, 2)
    k0 = int(np.flatnonzero((S == 0).all(axis=1))[0])

    def sample(i):
        fid = int(labels.frame_ids[i])
        T = labels.T_cam_obj[i]
        cam = scene.cameras[fid]
        Pc = pts @ T[:3, :3].T + T[:3, 3]
        view = -Pc / np.linalg.norm(Pc, axis=1, keepdims=True)
        facing = np.einsum("ij,ij->i", nrm @ T[:3, :3].T, view) > 0.3
        uv = project_batch(Pc[None], cam.K, cam.dist)[0]
        vis = keypoint_visibility(caster, T[None], pts, uv[None], labels.image_size, eps=0.002, facing_min=None)[0]
        vis &= facing
        if not scene.rgb_path(fid).is_file():
            return uv, vis & False, None
        img = cv2.GaussianBlur(scene.rgb(fid).astype(np.float32), (0, 0), 1.5)
        return uv, vis, img

    def read(img, uv):
        u = np.ascontiguousarray(uv[..., 0], dtype=np.float32)
        v = np.ascontiguousarray(uv[..., 1], dtype=np.float32)
        return cv2.remap(img, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(-1e4,) * 3)

    ref_cols = np.full((len(refs), M, 3), np.nan)
    for j, f in enumerate(refs):
        if int(f) not in set(labels.frame_ids.tolist()):
            continue
        uv, vis, img = sample(labels.index(f))
        if img is not None and vis.any():
            ref_cols[j, vis] = read(img, uv[vis][None])[0]
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # points seen in no reference frame stay NaN
        ref = np.nanmedian(ref_cols, axis=0) if len(refs) else np.full((M, 3), np.nan)
    out = {k: np.full(F, np.nan) for k in ("score", "peak_z", "best_shift_px", "free_space")}
    out["n_points"] = np.zeros(F, dtype=int)
    out["confirmed"] = np.zeros(F, dtype=bool)
    for i in range(F):
        uv, vis, img = sample(i)
        ok = vis & np.isfinite(ref[:, 0])
        out["n_points"][i] = int(ok.sum())
        fid = int(labels.frame_ids[i])
        if scene.has_depth(fid):
            cam = scene.cameras[fid]
            rd = render_object(caster, labels.T_cam_obj[i], cam.K, cam.dist, labels.image_size)
            meas = scene.depth(fid)
            m = (rd > 0) & (meas > 0)
            if m.sum() >= 20:
                out["free_space"][i] = float(np.mean(meas[m] > rd[m] + DEPTH_TOL))
        if img is None or ok.sum() < 20:
            continue
        b = ref[ok]
        c = read(img, uv[ok][None] + S[:, None])  # (nS, n, 3)
        valid = c[..., 0] > -1e3
        g = np.median(c[k0][valid[k0]].sum(1)) / max(float(np.median(b.sum(1))), 1.0) if valid[k0].any() else 1.0
        match = (np.linalg.norm(c - g * b[None], axis=2) < color_tol) & valid
        score = match.sum(1) / np.maximum(valid.sum(1), 1)
        med = np.median(score)
        mad = 1.4826 * np.median(np.abs(score - med)) + 1e-3
        best = int(np.argmax(score))
        out["score"][i] = score[k0]
        out["peak_z"][i] = (score[k0] - med) / mad
        out["best_shift_px"][i] = float(np.linalg.norm(S[best]))
        out["confirmed"][i] = bool(ok.sum() >= 50 and out["peak_z"][i] >= CONFIRM_PEAK_Z
                                   and out["best_shift_px"][i] <= CONFIRM_SHIFT_PX)
    return out


def _in_place_interval(gain: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """Frames (F,) bool "moved": outside the stretch [a, b] (time order) holding the ``fixed`` indices that
    maximises the summed per-frame log-likelihood ratio ``gain`` (in place vs moved) inside it."""
    F = len(gain)
    moved = np.zeros(F, dtype=bool)
    if F == 0:
        return moved
    i0, i1 = (int(fixed.min()), int(fixed.max())) if fixed.size else (int(np.argmax(gain)),) * 2
    # Best start a <= i0: the largest suffix sum of gain[a:i0]; best end b >= i1: the largest prefix of gain[i1+1:].
    left = np.concatenate([[0.0], np.cumsum(gain[:i0][::-1])])
    right = np.concatenate([[0.0], np.cumsum(gain[i1 + 1:])])
    a = i0 - int(np.argmax(left))
    b = i1 + int(np.argmax(right))
    moved[:a] = True
    moved[b + 1:] = True
    return moved


def _moved_frames(labels: LabelSet, app: dict, p_confirm_in: float = 0.6, p_confirm_moved: float = 0.1,
                  free_space_max: float = 0.2) -> np.ndarray:
    """Frames (F,) bool where the object has moved relative to the marker, from the per-frame evidence.

    The model: the object sat still for one stretch of the video — the one holding the clicked frames, which
    vouch for the pose — and was elsewhere before and after it (put down late, rearranged; coming back to the
    very same pose is not expected). The stretch is the one that best explains the per-frame evidence (frames
    in time order, i.e. by frame id): depth where present (free-space violation > ``free_space_max`` says
    moved, almost none says in place), else the appearance test (confirmed with probability ``p_confirm_in``
    when in place — occlusion makes it fail — and ``p_confirm_moved`` when not); frames with too few visible
    points carry no evidence. A repetitive texture can confirm a wrong pose now and then; a single stretch does
    not let a few such frames bring the object back.
    """
    F = len(labels.frame_ids)
    ll = np.zeros((F, 2))
    for i in range(F):
        fs = app["free_space"][i]
        if np.isfinite(fs):
            ll[i] = np.log([0.95, 0.05]) if fs <= free_space_max else np.log([0.05, 0.95])
        elif app["n_points"][i] >= 50:
            c = app["confirmed"][i]
            ll[i] = np.log([p_confirm_in, p_confirm_moved]) if c else np.log([1 - p_confirm_in, 1 - p_confirm_moved])
    order = np.argsort(labels.frame_ids, kind="stable")
    fixed = np.flatnonzero(np.isin(labels.frame_ids[order], list(labels.clicks.frames)))
    moved = np.zeros(F, dtype=bool)
    moved[order] = _in_place_interval(ll[order, 0] - ll[order, 1], fixed)
    return moved


# --------------------------------------------------------------------------- the report


def _read_marker_status(scene) -> dict[int, dict]:
    """Per-frame marker status: ``marker_status.json`` of the marker-poses step, else scene_camera's extra key.

    Accepted: ``{"frames": {"<fid>": {"status": "found" | "partial" | "rejected", "reprojection_rms_px": ...}}}``
    (what :mod:`helpers.markers` writes), a plain ``{"<fid>": {...}}``, or ``"marker_status"`` per frame in
    scene_camera.json. Absent: no frame is known to be unreliable.
    """
    p = Path(scene.root) / "marker_status.json"
    out: dict[int, dict] = {}
    if p.is_file():
        data = io.read_json(p)
        data = data.get("frames", data) if isinstance(data, dict) else {}
        for k, v in data.items():
            try:
                out[int(k)] = v if isinstance(v, dict) else {"status": str(v)}
            except (TypeError, ValueError):
                continue
    for f, cam in scene.cameras.items():
        if f not in out and "marker_status" in cam.extra:
            out[f] = {"status": str(cam.extra["marker_status"])}
    return out


#: Marker statuses that count as reliable (helpers.markers: "found"; "partial" boards are flagged).
RELIABLE_MARKER_STATUS = ("found", "ok", "good", "detected")


def _marker_unreliable(entry: dict, max_reproj_px: float) -> str | None:
    st = entry.get("status")
    if isinstance(st, str) and st.lower() not in RELIABLE_MARKER_STATUS:
        reason = entry.get("reason")
        return f"marker status {st!r}" + (f" ({reason})" if reason else "")
    for key in ("reprojection_rms_px", "rms_px", "reprojection_px"):
        v = entry.get(key)
        if isinstance(v, (int, float)) and v > max_reproj_px:
            return f"marker reprojection {v:.2f} px > {max_reproj_px:g} px"
    return None


def _leave_one_out(labels: LabelSet, cameras, sigma_px: float, min_angle_deg: float) -> dict[int, dict]:
    """Refit without each clicked frame and test that frame's clicks against the prediction (chi-square)."""
    from scipy.stats import chi2

    out = {}
    frames = labels.clicks.frames
    for f in frames:
        rest = {g: kps for g, kps in frames.items() if g != f}
        try:
            T, tri = fit_T_marker_obj(rest, cameras, labels.model_keypoints, sigma_px, None, min_angle_deg)
            if labels.refined:
                T = refine_T_marker_obj(T, rest, cameras, labels.model_keypoints)
        except ValueError as e:
            out[int(f)] = {"testable": False, "why": str(e)}
            continue
        cam = cameras[f]
        ks = sorted(frames[f])
        pred = project_points(transform_points(cam.T_cam_marker @ T, labels.model_keypoints[ks]), cam.K, cam.dist)
        clicked = np.stack([frames[f][k] for k in ks])
        r = np.linalg.norm(pred - clicked, axis=1)
        # Prediction spread from the other frames (first order), added to this frame's click noise.
        if labels.refined:
            sub = LabelSet(**{**labels.__dict__, "T_marker_obj": T, "clicks": io.Clicks(labels.obj_id, rest)})
            cov6 = ml_pose_covariance(sub, cameras, sigma_px)
        else:
            idx, _, covs = tri.stacked()
            cov6 = linear_pose_covariance(T, labels.model_keypoints[idx], covs)
        sp = _pixel_sigma_linear(cam.T_cam_marker[None], cam.K, T, labels.model_keypoints[ks], cov6)[0]
        var = sigma_px**2 + sp**2 / 2.0  # sp is a 2D RMS; per axis it is sp^2 / 2
        stat = float(np.sum(r**2) / var)
        dof = 2 * len(ks)
        p = float(chi2.sf(stat, dof))
        out[int(f)] = {"testable": True, "rms_px": float(np.sqrt(np.mean(r**2))), "max_px": float(r.max()),
                       "expected_rms_px": float(np.sqrt(2 * var)), "chi2": stat, "dof": dof, "p_value": p,
                       "inconsistent": p < 1e-3}
    return out


def label_report(labels: LabelSet, scene, mesh=None, *, sigma_px: float = 2.0, marker_sigma_deg: float = 0.1,
                 marker_sigma_mm: float = 1.0, n_mc: int = 100, seed: int = 0, check_appearance: bool = True,
                 max_marker_reproj_px: float = 1.0, min_angle_deg: float = MIN_RAY_ANGLE_DEG) -> dict:
    """The label-quality report (``label_report.json``); also stored in ``labels.report``.

    Sections: ``clicks`` (residual of every click against its triangulated point and against the final
    label), ``keypoints`` (per triangulated keypoint: views, widest ray angle, ray distances, 1-sigma axes of
    its covariance, Horn residual), ``horn`` (RMS and a chi-square consistency test of the fit),
    ``uncertainty`` (Monte Carlo, :func:`monte_carlo_uncertainty`), ``leave_one_out`` (each clicked frame
    tested against the others), ``frames`` (per frame: predicted sigma, appearance evidence, flags),
    ``flagged`` (frame lists: ``no_camera_pose``, ``marker_unreliable``, ``object_moved``,
    ``clicked_frame_inconsistent``), and ``next_frame`` (the frame worth annotating next, with a ranking).
    """
    from scipy.stats import chi2

    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    cams = scene.cameras
    tri = labels.triangulation
    idx, Q, covs = tri.stacked()
    T = labels.T_marker_obj
    # Clicks: residual against the triangulated point and against the label (after Horn).
    click_rows = []
    for f, kps in labels.clicks.frames.items():
        i = labels.index(f)
        for k, uv in kps.items():
            row = {"frame": int(f), "keypoint": int(k), "label_px": float(np.linalg.norm(labels.keypoints[i, k] - uv))}
            if int(k) in tri.points:
                tk = tri.points[int(k)]
                row["triangulation_px"] = float(tk.reprojection_px[tk.frames.index(int(f))])
            click_rows.append(row)
    lab_px = np.array([r["label_px"] for r in click_rows])
    resid = transform_points(T, labels.model_keypoints[idx]) - Q
    kp_rows = {}
    chi = 0.0
    for j, k in enumerate(idx):
        tk = tri.points[int(k)]
        ev = np.sqrt(np.maximum(np.linalg.eigvalsh(tk.covariance), 0))
        chi += float(resid[j] @ np.linalg.solve(tk.covariance, resid[j]))
        kp_rows[str(int(k))] = {"n_views": len(tk.frames), "frames": tk.frames,
                                "widest_ray_angle_deg": tk.widest_angle_deg,
                                "ray_distance_mm": (1000 * tk.ray_distances).round(3).tolist(),
                                "sigma_axes_mm": (1000 * ev).round(3).tolist(),
                                "horn_residual_mm": float(1000 * np.linalg.norm(resid[j]))}
    dof = max(3 * len(idx) - 6, 1)
    horn_rep = {"rms_mm": float(1000 * np.sqrt(np.mean(np.sum(resid**2, axis=1)))), "chi2": chi, "dof": dof,
                "p_value": float(chi2.sf(chi, dof)), "consistent": bool(chi2.sf(chi, dof) >= 1e-3),
                "note": "chi-square of the Horn residuals against the triangulation covariances (click noise only)"}
    mc = monte_carlo_uncertainty(labels, cams, sigma_px, marker_sigma_deg, marker_sigma_mm, n_mc, seed, min_angle_deg)
    loo = _leave_one_out(labels, cams, sigma_px, min_angle_deg)
    status = _read_marker_status(scene)
    F = len(labels.frame_ids)
    if check_appearance and mesh is not None:
        app = appearance_scores(scene, labels, mesh, seed=seed)
        moved = _moved_frames(labels, app)
    else:
        app = None
        moved = np.zeros(F, dtype=bool)
    frames, unreliable = {}, []
    for i, f in enumerate(labels.frame_ids):
        f = int(f)
        flags = []
        why = _marker_unreliable(status[f], max_marker_reproj_px) if f in status else None
        if why:
            flags.append("marker_unreliable")
            unreliable.append(f)
        if loo.get(f, {}).get("inconsistent"):
            flags.append("clicked_frame_inconsistent")
        if moved[i]:
            flags.append("object_moved")
        rec = {"predicted_sigma_px": round(float(mc["sigma_px"][i]), 4), "n_visible": int(labels.visible[i].sum()),
               "flags": flags}
        if why:
            rec["marker"] = why
        if app is not None:
            for key in ("score", "peak_z", "best_shift_px", "free_space"):
                v = float(app[key][i])
                rec[key] = None if not np.isfinite(v) else round(v, 4)
            rec["appearance_points"] = int(app["n_points"][i])
            rec["appearance_confirmed"] = bool(app["confirmed"][i])
        frames[str(f)] = rec
    flagged_out = set(unreliable) | {int(f) for f in labels.frame_ids[moved]}
    ranking = next_frame_to_annotate(labels, cams, sigma_px, exclude=sorted(flagged_out))
    sig = mc["sigma_px"]
    report = {
        "obj_id": labels.obj_id,
        "T_marker_obj": {"R": T[:3, :3].reshape(-1).tolist(), "t_mm": (1000 * T[:3, 3]).tolist()},
        "settings": {"sigma_px": sigma_px, "marker_sigma_deg": marker_sigma_deg, "marker_sigma_mm": marker_sigma_mm,
                     "n_mc": n_mc, "seed": seed, "min_ray_angle_deg": min_angle_deg,
                     "self_occlusion_eps_mm": 1000 * SELF_OCCLUSION_EPS, "depth_tol_mm": 1000 * DEPTH_TOL},
        "n_frames_labelled": F,
        "clicks": {"n_frames": len(labels.clicks.frames), "n_clicks": labels.clicks.n_clicks(),
                   "label_px_median": float(np.median(lab_px)), "label_px_max": float(lab_px.max()),
                   "rows": click_rows},
        "keypoints": kp_rows,
        "skipped_keypoints": {str(k): v for k, v in tri.skipped.items()},
        "horn": horn_rep,
        "uncertainty": {"method": "monte carlo over click noise and marker-pose error", "n_samples": mc["n_samples"],
                        "T_marker_obj_sigma_mm": mc["pose_sigma_mm"], "T_marker_obj_sigma_deg": mc["pose_sigma_deg"],
                        "sigma_px_median": float(np.median(sig)), "sigma_px_p95": float(np.percentile(sig, 95))},
        "leave_one_out": {str(k): v for k, v in loo.items()},
        "frames": frames,
        "flagged": {"no_camera_pose": labels.no_pose, "marker_unreliable": unreliable,
                    "object_moved": [int(f) for f in labels.frame_ids[moved]],
                    "clicked_frame_inconsistent": [f for f, v in loo.items() if v.get("inconsistent")]},
        "next_frame": {"frame": ranking[1]["frame"] if len(ranking) > 1 else None,
                       "sigma_px_now": ranking[0]["sigma_px_after"], "ranking": ranking[1:],
                       "method": "first-order: one more ray per visible triangulated keypoint"},
        "object_moved_method": ("appearance: surface colours from the clicked frames compared in every frame at the "
                                "label and at shifted positions; depth: free-space violations; combined over time "
                                "as the one stretch of frames, holding the clicked ones, that best explains them")
                               if app is not None else "not checked (no mesh)",
    }
    labels.report = report
    return report


# --------------------------------------------------------------------------- COCO export and writing


def coco_keypoints(labels: LabelSet, names: Sequence[str], areas: np.ndarray | None = None,
                   file_names: Sequence[str] | None = None, category_name: str | None = None) -> dict:
    """The labels as a COCO keypoints dataset (one image per frame, one annotation per frame).

    COCO visibility: 2 = visible, 1 = in the image but occluded, 0 = outside the image (then x = y = 0, as
    COCO requires). ``bbox`` is the projected-model box clipped to the image; ``area`` the visible mask's
    pixel count (``areas``) or the box area. Image ids are the BOP frame ids.
    """
    w, h = labels.image_size
    K = labels.keypoints.shape[1]
    images, anns = [], []
    for i, f in enumerate(labels.frame_ids):
        f = int(f)
        images.append({"id": f, "file_name": file_names[i] if file_names is not None else f"rgb/{f:06d}.png",
                       "width": w, "height": h})
        uv = labels.keypoints[i]
        inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & \
            (uv[:, 1] <= h - 1)
        flag = np.where(inside, np.where(labels.visible[i], 2, 1), 0)
        kps = []
        for k in range(K):
            kps += [float(uv[k, 0]), float(uv[k, 1]), int(flag[k])] if flag[k] else [0.0, 0.0, 0]
        box = _bbox_xywh(np.asarray(labels_box_corners(labels.bbox_obj[i])), (w, h))
        area = float(areas[i]) if areas is not None and areas[i] > 0 else float(max(box[2], 0) * max(box[3], 0))
        anns.append({"id": len(anns) + 1, "image_id": f, "category_id": labels.obj_id, "keypoints": kps,
                     "num_keypoints": int((flag > 0).sum()), "bbox": box, "area": area, "iscrowd": 0})
    cat = {"id": labels.obj_id, "name": category_name or f"obj_{labels.obj_id:06d}", "supercategory": "object",
           "keypoints": list(names), "skeleton": []}
    return {"info": {"description": "keypoint labels propagated from clicks (helpers.labeling)"},
            "images": images, "annotations": anns, "categories": [cat]}


def labels_box_corners(b) -> np.ndarray:
    """The two corners (2, 2) of an (x, y, w, h) box."""
    x, y, bw, bh = (float(v) for v in b)
    return np.array([[x, y], [x + bw, y + bh]])


def write_labels(labels: LabelSet, scene, out, mesh=None, *, report: dict | None = None, names=None,
                 masks: bool = True, overwrite: bool = False, caster: MeshCaster | None = None,
                 drop_flagged: bool = False) -> Path:
    """Write the labels as a complete BOP scene under ``out`` (see the module docstring for the layout).

    Every frame with a camera pose is written; each scene_gt_info.json row carries ``label_flags`` (the
    report's flags for that frame, e.g. ``object_moved``) so a trainer can drop doubtful frames, or pass
    ``drop_flagged=True`` to leave flagged frames out here. Existing label files are refused
    (FileExistsError naming them) unless ``overwrite``; ``rgb/`` and ``depth/`` are symlinks to the source
    scene's (``io.link_scene_images``). Without a mesh no masks are written and scene_gt_info's boxes are those
    of the projected keypoints.
    """
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    out = Path(out)
    existing = [str(out / n) for n in LABEL_FILES if (out / n).exists()]
    existing += [str(out / d) for d in ("mask", "mask_visib", "mask_hull")
                 if (out / d).is_dir() and any((out / d).iterdir())]
    if existing and not overwrite:
        raise FileExistsError(f"labels exist: {', '.join(existing)}; pass overwrite=True (--overwrite) to replace them")
    if mesh is not None and caster is None:
        caster = MeshCaster(mesh)
    size = labels.image_size
    w, h = size
    cams, gt, info, kpts = {}, {}, {}, {}
    areas = np.zeros(len(labels.frame_ids))
    rep = report if report is not None else labels.report
    frame_flags = {int(k): v.get("flags", []) for k, v in rep.get("frames", {}).items()}
    keep = np.array([not (drop_flagged and frame_flags.get(int(f))) for f in labels.frame_ids], dtype=bool)
    for i, f in enumerate(labels.frame_ids):
        f = int(f)
        if not keep[i]:
            continue
        cam = scene.cameras[f]
        cams[f] = io.Camera(K=cam.K, depth_scale=cam.depth_scale, T_cam_marker=labels.T_cam_marker[i],
                                 dist=cam.dist, extra=dict(cam.extra))
        gt[f] = [io.GTInstance(labels.obj_id, labels.T_cam_obj[i])]
        kp = np.concatenate([labels.keypoints[i], labels.visible[i][:, None].astype(float)], axis=1)
        kpts[f] = [{"obj_id": labels.obj_id, "keypoints": np.nan_to_num(kp, nan=-1.0)}]
        row = {"bbox_obj": [float(v) for v in labels.bbox_obj[i]], "label_flags": list(frame_flags.get(f, []))}
        if caster is not None and masks:
            uv_hull = project_batch(transform_points(labels.T_cam_obj[i], caster.hull_vertices)[None], cam.K,
                                    cam.dist)[0]
            rd = render_object(caster, labels.T_cam_obj[i], cam.K, cam.dist, size, uv_hull)
            full = rd > 0
            visib = full.copy()
            valid = full.copy()
            if scene.has_depth(f):
                meas = scene.depth(f)
                valid = full & (meas > 0)
                visib = full & ~((meas > 0) & (meas < rd - DEPTH_TOL))
            hull = hull_mask(uv_hull, size)
            for sub, m in (("mask", full), ("mask_visib", visib), ("mask_hull", hull)):
                io.write_image(out / sub / f"{f:06d}_000000.png", m.astype(np.uint8) * 255, overwrite=overwrite)
            n_all, n_vis = int(full.sum()), int(visib.sum())
            row.update({"bbox_visib": _mask_bbox(visib), "px_count_all": n_all, "px_count_valid": int(valid.sum()),
                        "px_count_visib": n_vis, "visib_fract": float(n_vis / n_all) if n_all else 0.0,
                        "bbox_hull": _mask_bbox(hull)})
            areas[i] = n_vis
        else:
            row.update({"bbox_visib": _bbox_xywh(labels.keypoints[i][labels.visible[i]], size),
                        "visib_fract": float(labels.visible[i].mean())})
        info[f] = [row]
    io.write_scene_camera(out / "scene_camera.json", cams, overwrite=overwrite)
    io.write_scene_gt(out / "scene_gt.json", gt, overwrite=overwrite)
    io.write_scene_gt_info(out / "scene_gt_info.json", info, overwrite=overwrite)
    io.write_scene_kpts(out / "scene_kpts.json", kpts, overwrite=overwrite)
    names = list(names) if names is not None else [f"kp{k:02d}" for k in range(labels.keypoints.shape[1])]
    kept = labels if keep.all() else _subset(labels, keep)
    io.write_json(out / "coco_keypoints.json", coco_keypoints(kept, names, areas[keep] if areas.any() else None),
                  overwrite=overwrite, indent=None)
    io.write_json(out / "label_report.json", rep, overwrite=overwrite)
    io.link_scene_images(scene.root, out)
    return out


def _subset(labels: LabelSet, keep: np.ndarray) -> LabelSet:
    import dataclasses

    return dataclasses.replace(labels, frame_ids=labels.frame_ids[keep], T_cam_marker=labels.T_cam_marker[keep],
                               T_cam_obj=labels.T_cam_obj[keep], keypoints=labels.keypoints[keep],
                               visible=labels.visible[keep], bbox_obj=labels.bbox_obj[keep])


# --------------------------------------------------------------------------- the click tool's state


class ClickSession:
    """State of the notebook's click tool: which frame and keypoint come next, and the clicks so far.

    The notebook wires it to matplotlib events (ipympl) or ipywidgets buttons; it is plain Python, so the
    same code runs headless (CI feeds it a committed click file) and is tested.

    Parameters
    ----------
    frames : frame ids to annotate, in order.
    keypoints : keypoint indices to click in each frame, in order.
    obj_id : the object's id (written to the click file).
    image_size : (width, height); clicks outside the image raise.
    """

    def __init__(self, frames: Sequence[int], keypoints: Sequence[int], obj_id: int = 1,
                 image_size: tuple[int, int] | None = None):
        if not frames or not keypoints:
            raise ValueError("frames and keypoints to annotate must not be empty")
        self.frames = [int(f) for f in frames]
        self.keypoints = [int(k) for k in keypoints]
        self.obj_id = int(obj_id)
        self.image_size = image_size
        self.clicks: dict[int, dict[int, np.ndarray]] = {}
        self._pos = 0  # index into frames x keypoints
        self._history: list[tuple[int, int, np.ndarray | None]] = []

    @property
    def done(self) -> bool:
        return self._pos >= len(self.frames) * len(self.keypoints)

    @property
    def current(self) -> tuple[int, int] | None:
        """(frame id, keypoint index) to click next, or None when done."""
        if self.done:
            return None
        return self.frames[self._pos // len(self.keypoints)], self.keypoints[self._pos % len(self.keypoints)]

    def click(self, u: float, v: float) -> tuple[int, int] | None:
        """Record a click (u, v) px for the current keypoint and move on; returns what was clicked."""
        if self.done:
            raise ValueError("every keypoint of every frame is annotated; save or undo")
        f, k = self.current
        if self.image_size is not None:
            w, h = self.image_size
            if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
                raise ValueError(f"frame {f} keypoint {k}: click ({u:.1f}, {v:.1f}) is outside the {w}x{h} image")
        self._history.append((f, k, self.clicks.get(f, {}).get(k)))
        self.clicks.setdefault(f, {})[k] = np.array([float(u), float(v)])
        self._pos += 1
        return f, k

    def skip(self) -> tuple[int, int] | None:
        """Move on without a click (the keypoint is not visible in this frame)."""
        if self.done:
            return None
        f, k = self.current
        self._history.append((f, k, self.clicks.get(f, {}).get(k)))
        self.clicks.get(f, {}).pop(k, None)
        self._pos += 1
        return f, k

    def undo(self) -> None:
        """Take back the last click or skip."""
        if not self._history:
            return
        f, k, before = self._history.pop()
        if before is None:
            self.clicks.get(f, {}).pop(k, None)
        else:
            self.clicks.setdefault(f, {})[k] = before
        self._pos -= 1

    def to_clicks(self) -> io.Clicks:
        return io.Clicks(obj_id=self.obj_id, frames={f: dict(v) for f, v in self.clicks.items() if v})

    def save(self, path, overwrite: bool = False) -> Path:
        """Write the click file (GUIDE format)."""
        return io.write_clicks(path, self.to_clicks(), overwrite=overwrite)


# --------------------------------------------------------------------------- command line


def _find_mesh(kp_path: Path, scene_root: Path, obj_id: int) -> Path | None:
    name = f"obj_{obj_id:06d}.ply"
    for d in (kp_path.parent, kp_path.parent / "models", scene_root.parent / "models", scene_root / "models"):
        if (d / name).is_file():
            return d / name
    return None


def main(argv: list[str] | None = None) -> int:
    """``python -m helpers label SCENE --clicks C --keypoints KP [--mesh M] --out OUT [--overwrite]``."""
    ap = argparse.ArgumentParser(prog="python -m helpers label",
                                 description="clicks -> T_marker_obj -> labels for every frame of SCENE (a BOP "
                                             "scene whose scene_camera.json holds T_cam_marker)")
    ap.add_argument("scene", type=Path, help="BOP scene folder (scene_camera.json with cam_R_w2c/cam_t_w2c, rgb/)")
    ap.add_argument("--clicks", type=Path, required=True, help="click file (JSON: frame -> keypoint -> [u, v])")
    ap.add_argument("--keypoints", type=Path, required=True, help="model keypoints (JSON in mm, or MeshLab .pp)")
    ap.add_argument("--mesh", type=Path, default=None, help="model mesh in mm (default: obj_XXXXXX.ply beside the "
                                                           "keypoints or in models/)")
    ap.add_argument("--obj-id", type=int, default=None, help="object id (default: the click file's)")
    ap.add_argument("--out", type=Path, required=True, help="output folder (a BOP scene of labels)")
    ap.add_argument("--sigma-px", type=float, default=2.0, help="click noise, px (default 2)")
    ap.add_argument("--marker-sigma-deg", type=float, default=0.1, help="marker rotation error per axis, deg")
    ap.add_argument("--marker-sigma-mm", type=float, default=1.0, help="marker translation error per axis, mm")
    ap.add_argument("--mc-samples", type=int, default=100, help="Monte-Carlo samples for the report")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-occlusion", action="store_true", help="skip the visibility tests")
    ap.add_argument("--no-appearance", action="store_true", help="skip the image check for a moved object")
    ap.add_argument("--drop-flagged", action="store_true", help="leave frames the report flags out of the labels")
    ap.add_argument("--overwrite", action="store_true", help="replace existing labels in OUT")
    a = ap.parse_args(argv)
    scene = io.BopScene(a.scene)
    clicks = io.read_clicks(a.clicks)
    obj_id = a.obj_id if a.obj_id is not None else clicks.obj_id
    kp = io.read_keypoints(a.keypoints, obj_id=obj_id)
    mesh_path = a.mesh if a.mesh is not None else _find_mesh(a.keypoints, a.scene, kp.obj_id)
    mesh = io.read_mesh(mesh_path) if mesh_path is not None else None
    out = Path(a.out)
    existing = [n for n in LABEL_FILES if (out / n).exists()]
    if existing and not a.overwrite:
        raise FileExistsError(f"{out} already holds labels ({', '.join(existing)}); pass --overwrite to replace them")
    caster = MeshCaster(mesh) if mesh is not None else None
    labels = label_scene(scene, clicks, kp, mesh, sigma_px=a.sigma_px, occlusion=not a.no_occlusion, caster=caster)
    report = label_report(labels, scene, mesh, sigma_px=a.sigma_px, marker_sigma_deg=a.marker_sigma_deg,
                          marker_sigma_mm=a.marker_sigma_mm, n_mc=a.mc_samples, seed=a.seed,
                          check_appearance=not a.no_appearance)
    write_labels(labels, scene, out, mesh, report=report, names=kp.names, overwrite=a.overwrite, caster=caster,
                 drop_flagged=a.drop_flagged)
    fl = report["flagged"]
    print(f"labelled {len(labels.frame_ids)} frames of {scene.root} -> {out}")
    print(f"  T_marker_obj from {len(labels.triangulation.points)} keypoints, {labels.clicks.n_clicks()} clicks; "
          f"click residual median {report['clicks']['label_px_median']:.2f} px; predicted label sigma median "
          f"{report['uncertainty']['sigma_px_median']:.2f} px")
    print(f"  flagged: no pose {len(fl['no_camera_pose'])}, marker unreliable {len(fl['marker_unreliable'])}, "
          f"object moved {len(fl['object_moved'])}, inconsistent clicked frames {fl['clicked_frame_inconsistent']}")
    print(f"  next frame worth annotating: {report['next_frame']['frame']}")
    return 0
