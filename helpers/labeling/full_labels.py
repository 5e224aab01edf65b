"""The label step as ``python -m helpers label`` runs it: the paper's labels (:mod:`.labels`) with the extras.

:func:`label_scene_full` checks the clicks and triangulates them with their covariances
(:mod:`.triangulation_quality`), fits Horn's pose and refines it on the clicks (:mod:`.refinement`), and tests
each keypoint's visibility (:mod:`.visibility`). :func:`write_labels_full` writes the paper's files and mask
plus the exact masks ``mask/`` and ``mask_visib/`` (:mod:`.visibility`), each frame's report flags,
``label_report.json`` (:mod:`.label_report`) and ``coco_keypoints.json`` (:mod:`.coco_export`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core import io
from ..core.masks import mask_bbox
from .coco_export import write_coco_keypoints
from .labels import (
    SCENE_FILES,
    LabelSet,
    as_clicks,
    hull_mask_in_frame,
    keypoint_box_info,
    label_frames,
    refuse_existing_labels,
    scene_image_size,
    write_label_files,
    write_mask,
)
from .refinement import refine_T_marker_obj
from .triangulation_quality import MIN_RAY_ANGLE_DEG, fit_T_marker_obj_checked
from .visibility import as_caster, exact_masks, keypoint_visibility

__all__ = ["LABEL_FILES", "label_scene_full", "write_labels_full"]

#: Files the label step writes (refused without overwrite when any exists).
LABEL_FILES = (*SCENE_FILES, "label_report.json", "coco_keypoints.json")


def label_scene_full(scene, clicks, keypoints: io.Keypoints, mesh=None, *, sigma_px: float = 2.0,
                     occlusion: bool = True, image_size: tuple[int, int] | None = None,
                     min_angle_deg: float = MIN_RAY_ANGLE_DEG, refine: bool = True,
                     frames: Sequence[int] | None = None) -> LabelSet:
    """Labels (a LabelSet) for every frame of ``scene`` (a ``io.BopScene`` or its folder) from a few clicks.

    The scene's scene_camera.json carries ``T_cam_marker``; ``clicks`` is ``io.Clicks``, a click-file path or
    frame id -> {keypoint index: (u, v)}; ``mesh`` (a trimesh.Trimesh in metres, the MeshCaster of one, or
    None) gives the box (projected vertices) and self-occlusion, else the box is that of the keypoints.
    ``sigma_px``: the assumed click noise for the covariances; ``occlusion``: test self-occlusion (mesh) and
    scene occlusion (depth, where present); ``refine``: after Horn (the paper) refine the pose on the clicks,
    False keeps Horn's; ``frames``: label only these frame ids (one segment of a video, :mod:`.segments`),
    default every frame.
    """
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    clicks = as_clicks(clicks)
    size = scene_image_size(scene, image_size)
    P_model = np.asarray(keypoints.points, dtype=np.float64)
    T_horn, tri = fit_T_marker_obj_checked(clicks, scene.cameras, P_model, sigma_px, size, min_angle_deg)
    T_marker_obj = refine_T_marker_obj(T_horn, clicks, scene.cameras, P_model) if refine else T_horn
    caster = as_caster(mesh)
    labels = label_frames(scene, T_marker_obj, clicks, keypoints, caster.hull_vertices if caster else None, size,
                          frames)
    depths = None
    if occlusion:
        depths = {i: scene.depth(int(f)) for i, f in enumerate(labels.frame_ids) if scene.has_depth(int(f))}
    vis = keypoint_visibility(caster if occlusion else None, labels.T_cam_obj, P_model, labels.keypoints, size,
                              depths)
    return replace(labels, visible=vis, triangulation=tri, T_marker_obj_horn=T_horn, refined=bool(refine))


def write_labels_full(labels: LabelSet, scene, out, mesh=None, *, report: dict | None = None,
                      names=None, overwrite: bool = False, drop_flagged: bool = False) -> Path:
    """Write the labels as a complete BOP scene under ``out``: ``scene_camera.json`` (the camera poses used),
    ``scene_gt.json``, ``scene_gt_info.json``, ``scene_kpts.json``, ``mask_hull/`` (the paper's mask), ``mask/`` and
    ``mask_visib/``, ``label_report.json``, ``coco_keypoints.json``, and ``rgb/`` ``depth/`` linked to the source.

    ``mesh``: a trimesh.Trimesh (metres), its MeshCaster, or None. Every frame with a camera pose is written;
    each scene_gt_info.json row carries ``label_flags`` (the report's flags for that frame, e.g.
    ``object_moved``) so a trainer can drop doubtful frames, or pass ``drop_flagged=True`` to leave flagged frames
    out here. Existing label files are refused (FileExistsError naming them) unless ``overwrite``. Without a mesh
    no masks are written and scene_gt_info's boxes are those of the projected keypoints.
    """
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    out = Path(out)
    refuse_existing_labels(out, LABEL_FILES, ("mask", "mask_visib", "mask_hull"), overwrite)
    caster = as_caster(mesh)
    size = labels.image_size
    info = {}
    areas = np.zeros(len(labels.frame_ids))
    rep = report if report is not None else labels.report
    frame_flags = {int(k): v.get("flags", []) for k, v in rep.get("frames", {}).items()}
    keep = np.array([not (drop_flagged and frame_flags.get(int(f))) for f in labels.frame_ids], dtype=bool)
    for i, f in enumerate(labels.frame_ids):
        f = int(f)
        if not keep[i]:
            continue
        row = {"bbox_obj": [float(v) for v in labels.bbox_obj[i]], "label_flags": list(frame_flags.get(f, []))}
        if caster is not None:
            cam = scene.cameras[f]
            uv_hull, hull = hull_mask_in_frame(labels.T_cam_obj[i], caster.hull_vertices, cam.K, cam.dist, size)
            full, visib, exact = exact_masks(caster, labels.T_cam_obj[i], cam.K, cam.dist, size, uv_hull,
                                             scene.depth(f) if scene.has_depth(f) else None)
            for sub, m in (("mask", full), ("mask_visib", visib), ("mask_hull", hull)):
                write_mask(out, sub, f, m, overwrite)
            row.update(exact)
            row["bbox_hull"] = mask_bbox(hull)
            areas[i] = exact["px_count_visib"]
        else:
            row.update(keypoint_box_info(labels, i))
        info[f] = [row]
    write_label_files(labels, scene, out, info, overwrite)
    write_coco_keypoints(out / "coco_keypoints.json", labels, names, areas, keep, overwrite)
    io.write_json(out / "label_report.json", rep, overwrite=overwrite)
    return out
