"""Figures: matplotlib overlays on images, and meshcat 3D scenes that can be saved as standalone HTML.

meshcat's server runs without a browser, so the same cells run in CI; ``save_html`` packs a scene (viewer code
included) into one file that any browser opens offline.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.geometry import as_camera_matrix, as_pixels, as_points, as_transform, project_points, transform_points
from ..core.io import atomic_write_text

__all__ = [
    "keypoint_colors",
    "draw_keypoints",
    "draw_bbox",
    "draw_axes",
    "image_grid",
    "new_scene",
    "add_frustum",
    "add_points",
    "add_rays",
    "add_mesh",
    "add_triad",
    "add_trajectory",
    "save_html",
]


# --------------------------------------------------------------------------- matplotlib


def keypoint_colors(n: int) -> np.ndarray:
    """``n`` distinct RGB colors in [0, 1], (n, 3), one per keypoint index (stable across figures)."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    return np.array([cmap(i % 20)[:3] for i in range(n)])


def draw_keypoints(ax, uv, visible=None, names=None, size: float = 30, marker: str = "o", label: str | None = None,
                   colors=None):
    """Scatter keypoints ``uv`` (N, 2) px on a matplotlib axis; invisible ones (``visible`` (N,) falsy) hollow."""
    uv = as_pixels(uv)
    n = uv.shape[0]
    colors = keypoint_colors(n) if colors is None else np.broadcast_to(np.asarray(colors, float), (n, 3))
    vis = np.ones(n, bool) if visible is None else np.asarray(visible).astype(bool).reshape(-1)
    ax.scatter(uv[vis, 0], uv[vis, 1], s=size, c=colors[vis], marker=marker, edgecolors="k", linewidths=0.6,
               label=label)
    if (~vis).any():
        ax.scatter(uv[~vis, 0], uv[~vis, 1], s=size, facecolors="none", edgecolors=colors[~vis], marker=marker,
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


# --------------------------------------------------------------------------- meshcat


def _hex(color) -> int:
    if isinstance(color, int):
        return color
    r, g, b = (int(round(255 * float(c))) for c in color[:3])
    return (r << 16) | (g << 8) | b


def new_scene(zmq_url: str | None = None):
    """A fresh meshcat Visualizer (starts a local server; no browser needed) with the scene cleared."""
    import meshcat

    vis = meshcat.Visualizer(zmq_url=zmq_url) if zmq_url else meshcat.Visualizer()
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
    segs += [base[0] * 0.5 + base[1] * 0.5, (base[0] * 0.5 + base[1] * 0.5) * 1.0 + [0, -depth * 0.2, 0]]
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
    pts = np.empty((2 * len(o), 3))
    pts[0::2] = o
    pts[1::2] = o + length * d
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
