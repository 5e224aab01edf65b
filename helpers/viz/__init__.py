"""Figures and 3D scenes for the notebooks: ``figures`` (matplotlib overlays, the pose outlines, meshcat scenes) and
``clicks`` (the click tool). Not a pipeline stage: it may import any stage."""

from .clicks import ClickTool, canvas_to_image, image_to_canvas  # noqa: F401
from .figures import (  # noqa: F401
    add_frustum,
    add_mesh,
    add_points,
    add_rays,
    add_trajectory,
    add_triad,
    draw_axes,
    draw_bbox,
    draw_keypoints,
    draw_pose_outlines,
    image_grid,
    keypoint_colors,
    new_scene,
    pose_outline,
    save_html,
)
