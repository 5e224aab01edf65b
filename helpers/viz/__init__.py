"""Figures and 3D scenes for the notebooks (matplotlib, meshcat). Not a pipeline stage: it may import any stage."""

from .clicks import ClickTool, canvas_to_image, click_tool, image_to_canvas  # noqa: F401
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
from .pose_figure import draw_pose_outlines, pose_outline  # noqa: F401
