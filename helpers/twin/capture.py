"""The twin's files: a capture video rendered as a BOP scene folder with exact ground truth, and a board-only
calibration set with its true intrinsics and board poses."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core import io
from .camera_paths import calibration_poses, camera_trajectory
from .labels import frame_labels
from .objects import TwinObject
from .render import render_frame
from .scene import Setting, make_scene, positive_int

__all__ = ["render_scene", "render_calibration"]


def render_scene(
    out,
    setting: str | Setting = "flat",
    seed: int = 0,
    n_frames: int = 100,
    frame_ids=None,
    obj: TwinObject | None = None,
    backgrounds=None,
    overwrite: bool = False,
    progress: bool = False,
    backend: str = "auto",
) -> Path:
    """Render one capture video as a BOP scene folder ``out`` with exact ground truth.

    Writes rgb/, depth/ (uint16 mm), mask/, mask_visib/, scene_camera.json (true K, dist, T_cam_marker and
    "board_visible"), scene_gt.json, scene_gt_info.json, scene_kpts.json, marker.json and twin_gt.json
    (T_marker_obj in metres, per-frame flags, the setting). ``frame_ids`` renders a subset of the
    ``n_frames``-frame video with the same ids and identical pixels. Returns ``out``.
    """
    n_frames = positive_int(n_frames, "n_frames")
    ids = list(range(n_frames)) if frame_ids is None else [int(i) for i in frame_ids]
    bad = [i for i in ids if not 0 <= i < n_frames]
    if bad:
        raise ValueError(f"frame ids must lie in [0, {n_frames}); got {bad[:5]}")
    out = Path(out)
    if (out / "scene_camera.json").exists() and not overwrite:
        raise FileExistsError(f"{out} already holds a scene; pass overwrite=True (--overwrite) to replace it")
    sc = make_scene(setting, seed, n_frames, obj=obj, backgrounds=backgrounds, backend=backend)
    cam = sc.camera
    cameras, gts, infos, kpts, flags = {}, {}, {}, {}, {}
    poses = camera_trajectory(sc, ids)
    it = zip(ids, poses)
    if progress:
        try:
            from tqdm.auto import tqdm

            it = tqdm(list(it), desc=f"render {out.name}", leave=False, disable=None)
        except ImportError:
            pass
    for fid, T in it:
        fr = render_frame(sc, T, fid)
        lab = frame_labels(sc, fr)
        name = f"{fid:06d}"
        io.write_image(out / "rgb" / f"{name}.png", fr.rgb, overwrite=overwrite)
        io.write_depth(out / "depth" / f"{name}.png", fr.depth, overwrite=overwrite)
        io.write_image(out / "mask" / f"{name}_000000.png", fr.mask.astype(np.uint8) * 255, overwrite=overwrite)
        io.write_image(out / "mask_visib" / f"{name}_000000.png", fr.mask_visib.astype(np.uint8) * 255,
                        overwrite=overwrite)
        cameras[fid] = io.Camera(K=cam.K, depth_scale=1.0, T_cam_marker=T, dist=cam.dist,
                                 extra={"board_visible": lab["board_visible"]})
        gts[fid] = [io.GTInstance(obj_id=sc.obj.obj_id, T_cam_obj=fr.T_cam_obj)]
        infos[fid] = [lab["gt_info"]]
        kpts[fid] = [{"obj_id": sc.obj.obj_id, "keypoints": lab["keypoints"]}]
        flags[str(fid)] = {"board_visible": lab["board_visible"], "visib_fract": lab["gt_info"]["visib_fract"],
                           "n_keypoints_visible": int(lab["keypoints"][:, 2].sum())}
    io.write_scene_camera(out / "scene_camera.json", cameras, overwrite=overwrite)
    io.write_scene_gt(out / "scene_gt.json", gts, overwrite=overwrite)
    io.write_scene_gt_info(out / "scene_gt_info.json", infos, overwrite=overwrite)
    io.write_scene_kpts(out / "scene_kpts.json", kpts, overwrite=overwrite)
    io.write_marker(out / "marker.json", sc.marker, overwrite=overwrite)
    twin_gt = {
        "T_marker_obj": sc.T_marker_obj.tolist(), "units": "m", "obj_id": sc.obj.obj_id,
        "setting": sc.setting.name, "pose": sc.setting.pose, "seed": sc.seed, "n_frames": n_frames,
        "table": Path(sc.setting.table if backgrounds is None else "photo").name,
        "light": {"direction_to_light": sc.light.direction().tolist(), "intensity": sc.light.intensity,
                  "color": list(sc.light.color), "ambient": sc.light.ambient},
        "keypoint_names": list(sc.obj.names), "frames": flags,
    }
    io.write_json(out / "twin_gt.json", twin_gt, overwrite=overwrite)
    return out


def render_calibration(out, n: int = 15, seed: int = 0, ids=None, overwrite: bool = False, backgrounds=None) -> Path:
    """Board-only calibration images ``out/000000.png ...``, with marker.json, intrinsics_gt.yml (the true K and
    dist) and camera_gt.json (the true T_cam_marker of each image, scene_camera.json format). ``ids`` renders a
    subset of the ``n`` images (same names, same pixels)."""
    n = positive_int(n, "n")
    ids = list(range(n)) if ids is None else [int(i) for i in ids]
    out = Path(out)
    sc = make_scene("calibration", seed, n_frames=n, with_object=False, backgrounds=backgrounds)
    poses = calibration_poses(n, seed, sc.camera, sc.marker)
    cams = {}
    for i in ids:
        fr = render_frame(sc, poses[i], i)
        io.write_image(out / f"{i:06d}.png", fr.rgb, overwrite=overwrite)
        cams[i] = io.Camera(K=sc.camera.K, T_cam_marker=poses[i], dist=sc.camera.dist)
    io.write_marker(out / "marker.json", sc.marker, overwrite=overwrite)
    intr = io.Camera(K=sc.camera.K, dist=sc.camera.dist, width=sc.camera.width, height=sc.camera.height, rms=0.0)
    io.write_intrinsics(out / "intrinsics_gt.yml", intr, overwrite=overwrite)
    io.write_scene_camera(out / "camera_gt.json", cams, overwrite=overwrite)
    return out

