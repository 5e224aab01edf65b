"""Labels against known poses: a test scene whose marker is an object's ground truth, and the label errors.

For evaluation, beyond the paper: real frames with known camera motion (LM-O, where every object has ground
truth) become a labelling problem by taking one object's pose as the marker; the labels of another are then
compared with its ground truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core import io
from ..core.geometry import invert_T, project_points, rotation_error_deg, stack_dists, transform_points
from .labels import LabelSet, bbox_batch, propagate
from .visibility import MeshCaster, keypoint_visibility

__all__ = ["ground_truth_pose", "scene_with_object_as_marker", "label_errors", "arrangement_starts",
           "object_arrangements", "ground_truth_labels"]


def ground_truth_pose(scene, fid: int, obj_id: int) -> np.ndarray | None:
    """The true ``T_cam_obj`` (4, 4) of ``obj_id`` in frame ``fid`` (scene_gt.json), or None where it is absent."""
    if scene.gt is None:
        raise ValueError(f"{scene.root} has no scene_gt.json to simulate clicks from")
    for inst in scene.gt.get(int(fid), []):
        if inst.obj_id == obj_id:
            return inst.T_cam_obj
    return None


def scene_with_object_as_marker(src, marker_obj_id: int, out, keep_obj_ids: Sequence[int] | None = None,
                                overwrite: bool = False) -> io.BopScene:
    """A scene whose "marker" is one object's ground-truth pose: real frames with known camera motion (LM-O).

    Writes ``out/scene_camera.json`` with ``T_cam_marker = T_cam_obj`` of ``marker_obj_id`` (frames without
    that object get no pose), ``out/scene_gt.json`` / ``scene_gt_info.json`` with the objects ``keep_obj_ids``
    (all others by default) and links ``rgb/`` ``depth/``.
    """
    src_scene = io.BopScene(src)
    if src_scene.gt is None:
        raise ValueError(f"{src}: scene_gt.json is needed to take a marker from an object")
    out = Path(out)
    cams, gt, info = {}, {}, {}
    for fid in src_scene.frame_ids:
        cam = src_scene.cameras[fid]
        T = ground_truth_pose(src_scene, fid, marker_obj_id)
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


def _written_labels(folder) -> tuple[int, list[int], list[np.ndarray], list[np.ndarray]]:
    """(obj_id, frame ids, keypoints (N, 2) px, T_cam_obj (4, 4)) per frame of a folder of labels (its
    scene_kpts.json and scene_gt.json, as the label step writes them)."""
    folder = Path(folder)
    kpts, gt = io.read_scene_kpts(folder / "scene_kpts.json"), io.read_scene_gt(folder / "scene_gt.json")
    fids = [f for f in kpts if kpts[f] and gt.get(f)]
    if not fids:
        raise ValueError(f"{folder}: no labelled frame in scene_kpts.json and scene_gt.json")
    obj_id = int(kpts[fids[0]][0]["obj_id"])
    return (obj_id, fids, [kpts[f][0]["keypoints"][:, :2] for f in fids], [gt[f][0].T_cam_obj for f in fids])


def label_errors(labels, truth_scene, obj_id: int | None = None) -> dict:
    """Labels against ground truth over the labelled frames that have it: ``{"frame_ids" (F,), "px" (F, N)
    keypoint errors, "t_mm" (F,), "rot_deg" (F,)}``.

    ``labels``: a LabelSet, or a folder of labels (a BOP scene the label step wrote). ``truth_scene``: the true
    ``T_cam_obj`` with the labels' cameras. The true keypoints are the model keypoints of a LabelSet projected
    with the true pose; a folder holds no model, so its keypoints are compared with the truth's keypoint labels
    (its scene_kpts.json, e.g. a rendered twin's), in the frames that have both.
    """
    truth_scene = truth_scene if isinstance(truth_scene, io.BopScene) else io.BopScene(truth_scene)
    if isinstance(labels, LabelSet):
        own_id, frame_ids, keypoints, T_cam_obj = labels.obj_id, labels.frame_ids, labels.keypoints, labels.T_cam_obj
    else:
        own_id, frame_ids, keypoints, T_cam_obj = _written_labels(labels)
        if truth_scene.kpts is None:
            raise ValueError(f"{truth_scene.root} has no scene_kpts.json to compare the labels in {labels} with")
    obj_id = own_id if obj_id is None else int(obj_id)
    fids, px, t_mm, rot = [], [], [], []
    for i, fid in enumerate(frame_ids):
        T = ground_truth_pose(truth_scene, int(fid), obj_id)
        if T is None:
            continue
        if isinstance(labels, LabelSet):
            cam = truth_scene.cameras[int(fid)]
            uv = project_points(transform_points(T, labels.model_keypoints), cam.K, cam.dist)
        else:
            rows = [r for r in truth_scene.kpts.get(int(fid), []) if r["obj_id"] == obj_id]
            if not rows:
                continue
            uv = rows[0]["keypoints"][:, :2]
        fids.append(int(fid))
        px.append(np.linalg.norm(keypoints[i] - uv, axis=1))
        t_mm.append(1000 * np.linalg.norm(T_cam_obj[i][:3, 3] - T[:3, 3]))
        rot.append(rotation_error_deg(T[:3, :3], T_cam_obj[i][:3, :3]))
    n_kp = len(keypoints[0]) if len(keypoints) else 0
    return {"frame_ids": np.array(fids, dtype=int), "px": np.array(px).reshape(len(fids), n_kp),
            "t_mm": np.array(t_mm), "rot_deg": np.array(rot)}


def arrangement_starts(T_marker_obj, tol_mm: float = 5.0, tol_deg: float = 2.0) -> np.ndarray:
    """Indices (S,) of the poses that start a new arrangement: index 0, and every pose that moved more than
    ``tol_mm`` or turned more than ``tol_deg`` from the one before it. ``T_marker_obj`` (F, 4, 4), metres: the
    object's pose relative to the marker in consecutive frames."""
    T = np.asarray(T_marker_obj, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or len(T) == 0:
        raise ValueError(f"T_marker_obj must be (F, 4, 4) with F >= 1; got shape {T.shape}")
    moved_mm = 1000 * np.linalg.norm(T[1:, :3, 3] - T[:-1, :3, 3], axis=1)
    turned_deg = np.array([rotation_error_deg(a[:3, :3], b[:3, :3]) for a, b in zip(T[1:], T[:-1])])
    return np.concatenate([[0], 1 + np.flatnonzero((moved_mm > tol_mm) | (turned_deg > tol_deg))]).astype(int)


def object_arrangements(scene, obj_id: int, tol_mm: float = 5.0, tol_deg: float = 2.0) -> list[tuple[int, int]]:
    """The frame ranges over which ``obj_id`` stays put relative to the marker: one capture each.

    ``scene`` (BopScene or folder) has ``T_cam_marker`` and ground truth of ``obj_id``. A new range starts where
    ``T_marker_obj`` jumps (:func:`arrangement_starts`). Ranges ``(first, last)`` are inclusive and tile the
    frame ids from the first posed frame on: a range ends the frame before the next one starts. Frames without a
    marker pose or without the object are skipped.
    """
    scene = scene if isinstance(scene, io.BopScene) else io.BopScene(scene)
    fids, poses = [], []
    for fid in scene.frame_ids:
        T_cam_obj, T_cam_marker = ground_truth_pose(scene, fid, obj_id), scene.cameras[fid].T_cam_marker
        if T_cam_obj is not None and T_cam_marker is not None:
            fids.append(int(fid))
            poses.append(invert_T(T_cam_marker) @ T_cam_obj)
    if not fids:
        raise ValueError(f"{scene.root}: no frame has both a marker pose and object {obj_id}")
    starts = [fids[i] for i in arrangement_starts(np.stack(poses), tol_mm, tol_deg)]
    last = int(scene.frame_ids[-1])
    return [(a, b - 1) for a, b in zip(starts, starts[1:])] + [(starts[-1], last)]


def ground_truth_labels(labels: LabelSet, truth_scene, mesh) -> LabelSet:
    """``labels`` re-made from the true poses: every labelled frame that has ground truth, its keypoints, boxes
    and self-visibility from ``T_cam_obj`` of ``truth_scene`` (a BopScene with the labels' cameras) — the
    reference a network trained on click labels is scored against."""
    truth_scene = truth_scene if isinstance(truth_scene, io.BopScene) else io.BopScene(truth_scene)
    has = np.array([ground_truth_pose(truth_scene, int(f), labels.obj_id) is not None for f in labels.frame_ids])
    if not has.any():
        raise ValueError(f"{truth_scene.root}: no labelled frame has ground truth of object {labels.obj_id}")
    sub = labels.subset(has)
    T_gt = np.stack([ground_truth_pose(truth_scene, int(f), sub.obj_id) for f in sub.frame_ids])
    Ks = np.stack([truth_scene.cameras[int(f)].K for f in sub.frame_ids])
    D = stack_dists([truth_scene.cameras[int(f)].dist for f in sub.frame_ids])
    uv, _, _ = propagate(np.eye(4), T_gt, sub.model_keypoints, Ks, D)
    caster = MeshCaster(mesh)
    vis = keypoint_visibility(caster, T_gt, sub.model_keypoints, uv, sub.image_size, None)
    return replace(sub, T_cam_obj=T_gt, keypoints=uv, visible=vis,
                   bbox_obj=bbox_batch(T_gt, caster.hull_vertices, Ks, D), report={})
