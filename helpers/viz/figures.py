"""Figures: matplotlib overlays on images (the pose figure of notebook 06 among them), and meshcat 3D scenes that
can be saved as standalone HTML.

meshcat's server runs without a browser, so the same cells run in CI; ``save_html`` packs a scene (viewer code
included) into one file that any browser opens offline.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..core.geometry import as_camera_matrix, as_pixels, as_points, as_transform, project_points, transform_points
from ..core.io import atomic_write_text

__all__ = ["keypoint_colors", "draw_keypoints", "draw_bbox", "draw_axes", "image_grid", "new_scene", "add_frustum",
           "add_points", "add_rays", "add_mesh", "add_triad", "add_trajectory", "save_html",
           "pose_outline", "draw_pose_outlines"]


# --------------------------------------------------------------------------- matplotlib


def keypoint_colors(n: int) -> np.ndarray:
    """``n`` distinct RGB colors in [0, 1], (n, 3), one per keypoint index (stable across figures)."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    return np.array([cmap(i % 20)[:3] for i in range(n)])


def draw_keypoints(ax, uv, visible=None, names=None, size: float = 30):
    """Scatter keypoints ``uv`` (N, 2) px on a matplotlib axis, colored by index; invisible ones (``visible`` (N,)
    falsy) hollow."""
    uv = as_pixels(uv)
    colors = keypoint_colors(len(uv))
    vis = np.ones(len(uv), bool) if visible is None else np.asarray(visible).astype(bool).reshape(-1)
    ax.scatter(uv[vis, 0], uv[vis, 1], s=size, c=colors[vis], marker="o", edgecolors="k", linewidths=0.6)
    if (~vis).any():
        ax.scatter(uv[~vis, 0], uv[~vis, 1], s=size, facecolors="none", edgecolors=colors[~vis], marker="o",
                   linewidths=1.2)
    if names is not None:
        for (u, v), name in zip(uv, names):
            ax.annotate(str(name), (u, v), xytext=(3, -3), textcoords="offset points", fontsize=6, color="w")
    return ax


def draw_bbox(ax, bbox, color="lime", label: str | None = None, lw: float = 1.5):
    """Draw a box (x, y, w, h) px."""
    from matplotlib.patches import Rectangle

    x, y, w, h = (float(v) for v in bbox)
    ax.add_patch(Rectangle((x, y), w, h, fill=False, edgecolor=color, linewidth=lw, label=label))
    return ax


def draw_axes(ax, T_cam_obj, K, dist=None, length: float = 0.05, lw: float = 2.0):
    """Draw an object frame's x/y/z axes (red/green/blue) of ``length`` metres projected into the image."""
    T = as_transform(T_cam_obj, "T_cam_obj")
    P = np.array([[0, 0, 0], [length, 0, 0], [0, length, 0], [0, 0, length]], float)
    Pc = transform_points(T, P)
    if np.any(Pc[:, 2] <= 0):
        return ax
    uv = project_points(Pc, K, dist)
    for i, c in zip((1, 2, 3), ("r", "g", "b")):
        ax.plot([uv[0, 0], uv[i, 0]], [uv[0, 1], uv[i, 1]], color=c, lw=lw)
    return ax


def image_grid(images, titles=None, cols: int = 4, size: float = 3.0):
    """A figure showing ``images`` (list of (H, W[, 3]) arrays) in a grid; returns (fig, axes (flat))."""
    import matplotlib.pyplot as plt

    n = len(images)
    if n == 0:
        raise ValueError("images must not be empty")
    cols = min(cols, n)
    rows = int(np.ceil(n / cols))
    h, w = np.asarray(images[0]).shape[:2]
    fig, axes = plt.subplots(rows, cols, figsize=(cols * size, rows * size * h / w), squeeze=False)
    axes = axes.ravel()
    for i, ax in enumerate(axes):
        ax.axis("off")
        if i < n:
            img = np.asarray(images[i])
            ax.imshow(img, cmap="gray" if img.ndim == 2 else None)
            if titles is not None:
                ax.set_title(str(titles[i]), fontsize=8)
    fig.tight_layout()
    return fig, axes


# --------------------------------------------------------------------------- the pose figure of notebook 06


#: Outline colors by method name (others cycle through matplotlib's defaults); the ground truth is drawn in each panel.
OUTLINE_COLORS = {"gt": "lime", "pnp": "deepskyblue", "horn": "magenta", "horn+icp": "orange"}


def pose_outline(T_cam_obj, model_points, K, dist=None) -> np.ndarray:
    """The convex hull (M, 2) px of the model points (N, 3, object frame) projected under ``T_cam_obj``: the
    object's silhouette outline (the paper's hull mask), closed (first point repeated); (0, 2) if none in front."""
    uv = project_points(transform_points(T_cam_obj, model_points), K, dist, behind="nan")
    uv = uv[np.isfinite(uv).all(axis=1)]
    if len(uv) < 3:
        return np.zeros((0, 2))
    hull = cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    return np.vstack([hull, hull[:1]])


def draw_pose_outlines(image, K, model_points, poses: dict, T_gt=None, dist=None, margin_px: int = 40,
                       titles: dict | None = None, size: float = 3.2):
    """One panel per estimate: the image cropped around the object, the estimate's outline over the ground truth's.

    ``image`` (H, W, 3) RGB with its camera ``K``, ``dist``; ``model_points`` (N, 3) metres, object frame (e.g.
    mesh vertices); ``poses`` {method name: T_cam_obj (4, 4) or None (no pose: the panel says so)}, e.g. PnP,
    HORN, HORN+ICP; ``T_gt`` (4, 4) ground truth, drawn in green in every panel (its extent sets the crop), or
    None; ``titles`` {method name: panel title} (default the name). Returns the matplotlib figure.
    """
    import matplotlib.pyplot as plt

    outlines = {name: None if T is None else pose_outline(T, model_points, K, dist) for name, T in poses.items()}
    gt = None if T_gt is None else pose_outline(T_gt, model_points, K, dist)
    pts = [o for o in [gt, *outlines.values()] if o is not None and len(o)]
    H, W = image.shape[:2]
    if pts:
        lo = np.clip(np.min(np.vstack(pts), axis=0) - margin_px, 0, [W - 1, H - 1])
        hi = np.clip(np.max(np.vstack(pts), axis=0) + margin_px, 0, [W - 1, H - 1])
    else:
        lo, hi = np.zeros(2), np.array([W - 1, H - 1])
    fig, axes = plt.subplots(1, max(len(poses), 1), figsize=(size * max(len(poses), 1), size), squeeze=False)
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (ax, (name, o)) in enumerate(zip(axes[0], outlines.items())):
        ax.imshow(image)
        if gt is not None and len(gt):
            ax.plot(gt[:, 0], gt[:, 1], color=OUTLINE_COLORS["gt"], lw=1.5, label="ground truth")
        if o is not None and len(o):
            ax.plot(o[:, 0], o[:, 1], color=OUTLINE_COLORS.get(name.lower(), cycle[i % len(cycle)]), lw=1.5,
                    ls="--", label=name)
        title = (titles or {}).get(name, name)
        ax.set_title(title if o is not None else f"{title}: no pose", fontsize=9)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(hi[1], lo[1])
        ax.legend(loc="lower right", fontsize=7)
        ax.axis("off")
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- meshcat


def _hex(color) -> int:
    if isinstance(color, int):
        return color
    r, g, b = (int(round(255 * float(c))) for c in color[:3])
    return (r << 16) | (g << 8) | b


def new_scene():
    """A fresh meshcat Visualizer (starts a local server; no browser needed) with the scene cleared."""
    import meshcat

    vis = meshcat.Visualizer()
    vis.delete()
    return vis


def add_frustum(vis, name: str, T_world_cam, K, image_size=(640, 480), depth: float = 0.08, color=(0.2, 0.4, 1.0)):
    """Draw a camera as a wire pyramid: apex at the centre, base = the image corners at ``depth`` metres."""
    import meshcat.geometry as mg

    K = as_camera_matrix(K)
    w, h = image_size
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    xy = (corners - K[:2, 2]) / [K[0, 0], K[1, 1]]
    base = np.c_[xy * depth, np.full(4, depth)]
    segs = []
    for i in range(4):
        segs += [np.zeros(3), base[i], base[i], base[(i + 1) % 4]]
    # a short tick marks the image's top edge (v = 0) so the camera's roll is readable
    top = 0.5 * (base[0] + base[1])
    segs += [top, top + [0, -depth * 0.2, 0]]
    pts = np.asarray(segs).T.astype(np.float32)
    vis[name].set_object(mg.LineSegments(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=_hex(color))))
    vis[name].set_transform(as_transform(T_world_cam, "T_world_cam"))
    return vis[name]


def add_points(vis, name: str, P, color=(1.0, 0.2, 0.2), size: float = 0.01):
    """Draw points (N, 3) metres; ``color`` is one RGB or (N, 3) per point."""
    import meshcat.geometry as mg

    P = as_points(P)
    c = np.asarray(color, float)
    cols = np.broadcast_to(c if c.ndim == 2 else c[None], P.shape).T.astype(np.float32)
    vis[name].set_object(mg.PointCloud(P.T.astype(np.float32), cols, size=size))
    return vis[name]


def add_rays(vis, name: str, origins, directions, length: float = 1.0, color=(1.0, 0.8, 0.0)):
    """Draw rays as segments from ``origins`` (N, 3) along unit ``directions`` (N, 3) for ``length`` metres."""
    import meshcat.geometry as mg

    o = as_points(origins, "origins")
    d = as_points(directions, "directions")
    if o.shape != d.shape:
        raise ValueError(f"origins and directions must have the same shape; got {o.shape} and {d.shape}")
    pts = np.stack([o, o + length * d], axis=1).reshape(-1, 3)  # segment i: origin i -> its end
    vis[name].set_object(mg.LineSegments(mg.PointsGeometry(pts.T.astype(np.float32)),
                                         mg.LineBasicMaterial(color=_hex(color))))
    return vis[name]


def add_mesh(vis, name: str, mesh, T_world_obj=None, color=(0.8, 0.6, 0.2), opacity: float = 1.0):
    """Draw a trimesh mesh (metres) at ``T_world_obj``."""
    import meshcat.geometry as mg

    geom = mg.TriangularMeshGeometry(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32))
    mat = mg.MeshLambertMaterial(color=_hex(color), opacity=opacity, transparent=opacity < 1.0)
    vis[name].set_object(geom, mat)
    if T_world_obj is not None:
        vis[name].set_transform(as_transform(T_world_obj, "T_world_obj"))
    return vis[name]


def add_triad(vis, name: str, T_world_frame=None, length: float = 0.05):
    """Draw a coordinate frame (x red, y green, z blue) of ``length`` metres."""
    import meshcat.geometry as mg

    vis[name].set_object(mg.triad(length))
    if T_world_frame is not None:
        vis[name].set_transform(as_transform(T_world_frame, "T_world_frame"))
    return vis[name]


def add_trajectory(vis, name: str, T_world_cams, K, image_size=(640, 480), every: int = 1, depth: float = 0.05,
                   color=(0.2, 0.4, 1.0)):
    """Draw a list of camera poses as frustums (every ``every``-th) plus the path of their centres."""
    import meshcat.geometry as mg

    Ts = [as_transform(T, "T_world_cam") for T in T_world_cams]
    for i, T in enumerate(Ts[::every]):
        add_frustum(vis, f"{name}/cam{i:04d}", T, K, image_size, depth, color)
    if len(Ts) > 1:
        c = np.array([T[:3, 3] for T in Ts])
        pts = np.repeat(c, 2, axis=0)[1:-1]
        vis[f"{name}/path"].set_object(mg.LineSegments(mg.PointsGeometry(pts.T.astype(np.float32)),
                                                       mg.LineBasicMaterial(color=_hex(color))))
    return vis[name]


def save_html(vis, path, overwrite: bool = False) -> Path:
    """Save the scene as one standalone HTML file (viewer code and geometry inside; opens offline)."""
    html = vis.static_html()
    if "<html" not in html.lower():
        raise ValueError("meshcat returned no HTML for the scene")
    return atomic_write_text(path, html, overwrite)
