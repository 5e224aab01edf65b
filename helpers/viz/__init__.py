"""Figures and 3D scenes for the notebooks (matplotlib, meshcat). Not a pipeline stage: it may import any stage."""

from .figures import (  # noqa: F401
    keypoint_colors,
    draw_keypoints,
    draw_bbox,
    draw_axes,
    image_grid,
    new_scene,
    add_frustum,
    add_points,
    add_rays,
    add_mesh,
    add_triad,
    add_trajectory,
    save_html,
)
