"""Beyond the paper: the labels of another keypoint set of the same object.

The clicked keypoints are the few an annotator can find in a photo; the network may predict others, e.g. many
points spread over the mesh's surface, which PnP turns into a pose with less error per pixel of keypoint error.
Once every frame has the object's pose (``scene_gt.json``, from the clicks), any 3D points of the model project
into every frame as exactly as the clicked ones: :func:`relabel_keypoints` writes those labels.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ..core import io
from ..core.geometry import project_points, transform_points
from .labels import scene_image_size
from .visibility import MeshCaster, keypoint_visibility

__all__ = ["relabel_keypoints"]


def relabel_keypoints(src, dst, keypoints: io.Keypoints, mesh, overwrite: bool = False) -> Path:
    """A copy of the labelled scene folder ``src`` whose ``scene_kpts.json`` holds ``keypoints`` instead.

    Each frame's keypoints are projected with the frame's pose of ``keypoints.obj_id`` in ``src/scene_gt.json``
    and its camera in ``scene_camera.json``; a keypoint is visible when it is in the image and no part of
    ``mesh`` (trimesh, metres) hides it (``visibility.keypoint_visibility``, self-occlusion only). Every other
    file of ``src`` is copied (images linked). ``keypoints.points`` (N, 3) metres, model frame.
    Returns ``dst``; refuses an existing ``dst`` unless ``overwrite``, and ``dst`` equal to ``src``.
    """
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise ValueError(f"relabel_keypoints writes a new folder; dst is the source {src}")
    if dst.exists() and not overwrite:
        raise FileExistsError(f"{dst} exists; pass overwrite=True to replace it")
    scene = io.BopScene(src)
    if scene.gt is None:
        raise ValueError(f"{src} has no scene_gt.json: the frames' poses are needed to project keypoints")
    points = np.asarray(keypoints.points, dtype=np.float64)
    caster, size = MeshCaster(mesh), scene_image_size(scene)
    rows = {}
    for fid in scene.frame_ids:
        poses = [g.T_cam_obj for g in scene.gt.get(fid, []) if g.obj_id == keypoints.obj_id]
        if not poses:
            continue
        cam = scene.cameras[fid]
        uv = project_points(transform_points(poses[0], points), cam.K, cam.dist, behind="nan")
        vis = keypoint_visibility(caster, poses[0][None], points, uv[None], size)[0]
        rows[fid] = [{"obj_id": int(keypoints.obj_id), "keypoints": np.c_[uv, vis.astype(float)]}]
    if not rows:
        raise ValueError(f"{src}/scene_gt.json has no pose of obj_id {keypoints.obj_id}")
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for f in src.iterdir():
        if f.name == "scene_kpts.json":
            continue
        if f.is_dir():
            (dst / f.name).mkdir()
            for g in f.iterdir():
                (dst / f.name / g.name).symlink_to(g.resolve())
        else:
            shutil.copy2(f, dst / f.name)
    io.write_scene_kpts(dst / "scene_kpts.json", rows)
    return dst
