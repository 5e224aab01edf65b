"""The twin's exact labels and files: whether the board can be detected in a frame, the keypoints with their
visibility and BOP's gt_info (bounding boxes, pixel counts, visible fraction); a capture video rendered as a BOP
scene folder with that ground truth, and a board-only calibration set with its true intrinsics and board poses."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..core import io
from ..core.geometry import invert_T, transform_points
from .camera import calibration_poses, camera_trajectory, lens_projection, pixel_directions
from .objects import TwinObject
from .render import Frame, render_frame
from .scene import Setting, TwinScene, make_scene, positive_int

__all__ = ["board_visible", "frame_labels", "render_scene", "render_calibration"]


def board_visible(sc: TwinScene, T_cam_marker, casters=None) -> bool:
    """True when every square corner of the board (outer ones included) is in the image, 6 px from its border,
    and no object or stray hides it: the frames where the board must be detected."""
    cols, rows = sc.marker.inner_corners
    g = np.mgrid[-1 : cols + 1, -1 : rows + 1].T.reshape(-1, 2) * sc.marker.square
    P = np.concatenate([g, np.zeros((len(g), 1))], 1)
    uv, ok = lens_projection(transform_points(T_cam_marker, P), sc.camera)
    if not (ok.all() and (uv >= 6.0).all() and (uv <= np.array([sc.camera.width, sc.camera.height]) - 7.0).all()):
        return False
    if casters is None:
        return True
    o = invert_T(T_cam_marker)[:3, 3]
    v = P - o
    dist = np.linalg.norm(v, axis=1)
    t = casters.first_hit(o, v / dist[:, None])
    return bool(np.all(t > dist - 1e-4))


def frame_labels(sc: TwinScene, frame: Frame) -> dict:
    """Exact labels of a rendered frame: keypoints (K, 3) u, v, visible; BOP gt_info; the board flag.

    A keypoint is visible when it projects into the image, faces the camera, the ray from the camera reaches
    it before anything else, and its pixel shows it (the pixel's ray meets the keypoint's surface).
    """
    out = {"board_visible": board_visible(sc, frame.T_cam_marker, frame.info.get("casters"))}
    if sc.obj is None:
        return out
    cam = sc.camera
    T_cam_obj = frame.T_cam_obj
    kp_cam = transform_points(T_cam_obj, sc.obj.keypoints)
    uv, ok = lens_projection(kp_cam, cam)
    in_img = ok & (uv[:, 0] > -0.5) & (uv[:, 0] < cam.width - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < cam.height - 0.5)
    o = invert_T(frame.T_cam_marker)[:3, 3]
    v = transform_points(sc.T_marker_obj, sc.obj.keypoints) - o
    dist = np.linalg.norm(v, axis=1)
    dirs = v / dist[:, None]
    t = frame.info["casters"].first_hit(o, dirs)
    unocc = np.abs(t - dist) < 1e-3
    n_m = sc.obj.keypoint_normals @ sc.T_marker_obj[:3, :3].T
    facing = np.einsum("ij,ij->i", n_m, dirs) < -0.15
    vis = in_img & unocc & facing
    # ... and seen at its pixel: the nearest pixel's ray meets the keypoint's own surface (its tangent plane,
    # within 0.5 mm), not an edge in front of it that the exact ray to the keypoint just clears
    d_pix = pixel_directions(cam)
    n_c = sc.obj.keypoint_normals @ T_cam_obj[:3, :3].T
    for k in np.flatnonzero(vis):
        c, r = np.clip(np.round(uv[k]).astype(int), 0, [cam.width - 1, cam.height - 1])  # the nearest pixel
        ray = d_pix[r * cam.width + c].astype(np.float64)
        den = float(n_c[k] @ ray)
        z_plane = (n_c[k] @ kp_cam[k]) / den * ray[2] if abs(den) > 1e-9 else np.inf
        if not (frame.mask_visib[r, c] and abs(frame.depth[r, c] - z_plane) < 5e-4):
            vis[k] = False
    out["keypoints"] = np.concatenate([uv, vis[:, None].astype(np.float64)], 1)
    # BOP gt_info
    if sc._obj_vertices is None:
        sc._obj_vertices = np.unique(np.asarray(sc.obj.mesh.vertices), axis=0)
    V_cam = transform_points(T_cam_obj, sc._obj_vertices)
    uv_v, _ = lens_projection(V_cam[V_cam[:, 2] > 1e-3], cam)  # (0, 2) when every vertex is behind the camera
    if len(uv_v):
        (x_lo, y_lo), (x_hi, y_hi) = np.floor(uv_v.min(0)), np.ceil(uv_v.max(0))
        bbox_obj = [int(x_lo), int(y_lo), int(x_hi - x_lo), int(y_hi - y_lo)]
    else:
        bbox_obj = [-1, -1, -1, -1]
    mv8 = frame.mask_visib.view(np.uint8)
    n_vis = int(cv2.countNonZero(mv8))
    bbox_visib = [int(x) for x in cv2.boundingRect(mv8)] if n_vis else [-1, -1, -1, -1]
    n_all = int(cv2.countNonZero(frame.mask.view(np.uint8)))
    n_valid = int(cv2.countNonZero((frame.mask & (frame.depth > 0)).view(np.uint8)))
    out["gt_info"] = {
        "bbox_obj": bbox_obj, "bbox_visib": bbox_visib, "px_count_all": n_all, "px_count_valid": n_valid,
        "px_count_visib": n_vis, "visib_fract": float(n_vis / n_all) if n_all else 0.0,
    }
    return out


def render_scene(out, setting: str | Setting = "flat", seed: int = 0, n_frames: int = 100, frame_ids=None,
                 obj: TwinObject | None = None, backgrounds=None, overwrite: bool = False,
                 progress: bool = False) -> Path:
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
    sc = make_scene(setting, seed, n_frames, obj=obj, backgrounds=backgrounds)
    cam = sc.camera
    cameras, gts, infos, kpts, flags = {}, {}, {}, {}, {}
    it = zip(ids, camera_trajectory(sc, ids))
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(list(it), desc=f"render {out.name}", leave=False, disable=None)
    for fid, T in it:
        fr = render_frame(sc, T, fid)
        lab = frame_labels(sc, fr)
        name = f"{fid:06d}"
        io.write_image(out / "rgb" / f"{name}.png", fr.rgb, overwrite=overwrite)
        io.write_depth(out / "depth" / f"{name}.png", fr.depth, overwrite=overwrite)
        for kind, mask in (("mask", fr.mask), ("mask_visib", fr.mask_visib)):
            io.write_image(out / kind / f"{name}_000000.png", mask.astype(np.uint8) * 255, overwrite=overwrite)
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
    if sc.setting.distractors:  # clutter and camera gains beyond the built-in settings
        twin_gt["distractors"] = [Path(f).name for f in sc.setting.distractors]
    if sc.setting.exposure != 1.0 or tuple(sc.setting.white_balance) != (1.0, 1.0, 1.0):
        twin_gt["camera_gains"] = {"exposure": sc.setting.exposure, "white_balance": list(sc.setting.white_balance)}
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

