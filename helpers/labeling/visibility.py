"""What the camera sees of the model: ray casting the mesh for keypoint visibility and the exact silhouette.

Beyond the paper, which projects every keypoint (visible or not) and boxes the projected vertices: a label
says whether each keypoint is visible (:func:`keypoint_visibility`), and the masks are the model's exact
silhouette and its visible part (:func:`exact_masks`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..core.geometry import as_camera_matrix, pixel_rays, project_points, transform_points
from ..core.masks import mask_bbox
from ..core.raycast import RayCaster
from .labels import hull_vertices, in_image

__all__ = ["SELF_OCCLUSION_EPS", "FACING_MIN", "DEPTH_TOL", "MeshCaster", "as_caster", "keypoint_visibility",
           "render_object", "exact_masks"]

#: A keypoint is self-occluded when the mesh is hit more than this (m) before it along the camera ray.
SELF_OCCLUSION_EPS = 0.003
#: A keypoint is visible only where its surface faces the camera at least this much (cosine; ~81 deg from normal).
FACING_MIN = 0.15
#: A keypoint / pixel is hidden by the scene when the measured depth is this much (m) in front of it.
DEPTH_TOL = 0.015


class MeshCaster(RayCaster):
    """The model mesh (object frame, metres) as :class:`helpers.core.raycast.RayCaster` sees it, plus the outward
    normals at the keypoints and the convex-hull vertices. Rays are cast in the object frame, so one acceleration
    structure serves every frame."""

    def __init__(self, mesh):
        import trimesh

        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"mesh must be a trimesh.Trimesh; got {type(mesh).__name__}")
        super().__init__(mesh)
        self.mesh = mesh
        self.hull_vertices = hull_vertices(mesh)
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
            faces_of = [set(m.vertex_faces[v][m.vertex_faces[v] >= 0].tolist()) for v in faces[i][on]]
            rows.append(m.face_normals[sorted(set.intersection(*faces_of) | {int(tri[i])})])
        width = max(len(r) for r in rows)
        out = np.stack([np.concatenate([r, np.repeat(r[:1], width - len(r), axis=0)]) for r in rows])
        self._normals[key] = out
        return out


def as_caster(mesh) -> MeshCaster | None:
    """The model as a MeshCaster: ``mesh`` itself when it is one, one built from a trimesh.Trimesh (metres), or None
    for None (no mesh)."""
    if mesh is None or isinstance(mesh, MeshCaster):
        return mesh
    return MeshCaster(mesh)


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
    u, v = uv[..., 0], uv[..., 1]
    vis = in_image(uv, image_size)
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
        P_cam = transform_points(T, Pm)
        for f, D in depths.items():
            if D is None:
                continue
            ui = np.clip(np.round(u[f]).astype(int), 0, D.shape[1] - 1)
            vi = np.clip(np.round(v[f]).astype(int), 0, D.shape[0] - 1)
            z_meas = D[vi, ui]
            vis[f] &= ~((z_meas > 0) & (z_meas < P_cam[f, :, 2] - depth_tol))
    return vis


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
        uv_hull = project_points(transform_points(T, caster.hull_vertices), K, dist, behind="nan")
    ok = np.isfinite(uv_hull).all(axis=1)
    if not ok.any():
        return out
    x0, y0 = np.floor(uv_hull[ok].min(axis=0)).astype(int) - 2  # the hull's box, 2 px margin, clipped to the image
    x1, y1 = np.ceil(uv_hull[ok].max(axis=0)).astype(int) + 2
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
    if x1 < x0 or y1 < y0:
        return out
    uu, vv = np.meshgrid(np.arange(x0, x1 + 1, dtype=np.float64), np.arange(y0, y1 + 1, dtype=np.float64))
    _, d_cam = pixel_rays(np.stack([uu.ravel(), vv.ravel()], axis=1), K, dist)
    R, t = T[:3, :3], T[:3, 3]
    hit = caster.first_hit(-R.T @ t, d_cam @ R)  # from the camera centre, in the object frame
    z = np.where(np.isfinite(hit), hit * d_cam[:, 2], 0.0)
    out[y0 : y1 + 1, x0 : x1 + 1] = z.reshape(y1 - y0 + 1, x1 - x0 + 1)
    return out


def exact_masks(caster: MeshCaster, T_cam_obj, K, dist, image_size: tuple[int, int], uv_hull=None, depth=None):
    """The model's exact silhouette and its visible part in one frame, by ray casting (BOP's ``mask/`` and
    ``mask_visib/``): (full (H, W) bool, visible (H, W) bool, their scene_gt_info.json entries).

    ``depth`` (H, W) m, the measured depth or None: a pixel is hidden where it is more than DEPTH_TOL in front
    of the model; ``uv_hull`` as for :func:`render_object`.
    """
    rd = render_object(caster, T_cam_obj, K, dist, image_size, uv_hull)
    full = rd > 0
    visib = full.copy()
    valid = full.copy()
    if depth is not None:
        valid = full & (depth > 0)
        visib = full & ~((depth > 0) & (depth < rd - DEPTH_TOL))
    n_all, n_vis = int(full.sum()), int(visib.sum())
    info = {"bbox_visib": mask_bbox(visib), "px_count_all": n_all, "px_count_valid": int(valid.sum()),
            "px_count_visib": n_vis, "visib_fract": float(n_vis / n_all) if n_all else 0.0}
    return full, visib, info
