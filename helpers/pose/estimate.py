"""Poses of a scene's frames from their keypoints, and the BOP19 results file: the library behind ``python -m
helpers estimate`` (``cli.main``).

``estimate_pose`` runs PnP (``keypoint_pose.pose_pnp``, or with ``visible`` ``visible_pnp.pose_pnp_visible``: the
pose refined on the keypoints it leaves unhidden) or the checked Horn estimator (``horn_checks.pose_horn_checked``,
or with ``visible`` ``visible_horn.pose_horn_visible``: again on those keypoints) on one frame, then optionally ICP
and the color turn; ``estimate_scene`` runs it on every frame of a scene. ``keypoint_rows`` and
``noisy_gt_keypoints`` give the keypoints it reads; ``write_bop_results`` writes the poses.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..core import io
from ..core.geometry import as_transform
from .color_turn import ColoredSurface, refine_roll_color
from .horn_checks import pose_horn_checked
from .keypoint_pose import PoseResult, as_keypoint_pixels, as_model_keypoints, failed_pose, pose_pnp
from .refinement import depth_points_near, refine_icp
from .visible_horn import pose_horn_visible
from .visible_pnp import pose_pnp_visible

__all__ = ["estimate_pose", "estimate_scene", "keypoint_rows", "noisy_gt_keypoints", "write_bop_results"]


def estimate_pose(uv, K, model_kp, method: str = "pnp", depth=None, *, dist=None, conf=None, icp: bool = False,
                  model_points=None, reject: str | None = "eigen", seed: int = 0, color: ColoredSurface | None = None,
                  image=None, visible=None, **kwargs) -> PoseResult:
    """One frame: ``method`` "pnp" (``pose_pnp``) or "horn" (``horn_checks.pose_horn_checked``, needs ``depth``,
    metres), then optionally ICP (``icp``, needs depth and ``model_points`` (M, 3); a failed ICP keeps the pose,
    ``info["icp"]``) and the turn about the long axis from the mesh's colors (``color``, a ``ColoredSurface``, with
    ``image`` (H, W, 3) RGB; ICP once more after it). ``visible``: the model's ``core.raycast.RayCaster``
    (``visible_pnp.as_ray_caster``): PnP's pose is refined on the keypoints it leaves unhidden
    (``visible_pnp``), Horn runs again on them (``visible_horn``); None: every keypoint. ``kwargs`` go to the
    solver. ``info["time_s"]``: the solver's time, ``info["icp_time_s"]``: ICP's and the color step's."""
    t0 = time.perf_counter()
    if method == "horn" and visible is not None and depth is not None:
        res = pose_horn_visible(uv, depth, K, model_kp, visible, dist=dist, conf=conf, reject=reject, seed=seed,
                                **kwargs)
    elif method == "pnp" and visible is not None:
        res = pose_pnp_visible(uv, model_kp, K, visible, dist=dist, conf=conf, seed=seed, **kwargs)
    elif method == "pnp":
        res = pose_pnp(uv, model_kp, K, dist=dist, conf=conf, seed=seed, **kwargs)
    elif method == "horn":
        if depth is None:
            return failed_pose(len(as_keypoint_pixels(uv)), "no depth image for Horn's method", "horn")
        res = pose_horn_checked(uv, depth, K, model_kp, dist=dist, conf=conf, reject=reject, seed=seed, **kwargs)
    else:
        raise ValueError(f"method must be 'pnp' or 'horn'; got {method!r}")
    res.info["time_s"] = time.perf_counter() - t0
    if not res.ok:
        return res
    if icp and (depth is None or model_points is None):
        raise ValueError("icp=True needs depth and model_points")
    if color is not None and image is None:
        raise ValueError("color refinement needs the image")
    t1 = time.perf_counter()

    def run_icp(key):
        r = refine_icp(res.T_cam_obj, model_points, depth_points_near(depth, K, res.T_cam_obj, model_points, dist))
        res.info[key] = {"ok": r.ok, "reason": r.reason, "cost": r.cost, "n_points": r.n_points}
        if r.ok:
            res.T_cam_obj = r.T_cam_obj
        return r.ok

    if icp and run_icp("icp"):
        res.method += "+icp"
    if color is not None:
        c = refine_roll_color(res.T_cam_obj, color, image, K, depth, dist)
        res.info["color"] = {"ok": c.ok, "reason": c.reason, "angle_deg": c.angle_deg, "score": c.score,
                             "score_before": c.score_before}
        if c.ok:
            res.T_cam_obj = c.T_cam_obj
            res.method += "+color"
            if icp:
                run_icp("icp_after_color")
    if icp or color is not None:
        res.info["icp_time_s"] = time.perf_counter() - t1
    return res


def estimate_scene(scene, keypoints: dict, model_kp, method: str = "pnp", icp: bool = False, model_points=None,
                   reject: str | None = "eigen", obj_id: int = 1, seed: int = 0, frame_ids=None,
                   color: ColoredSurface | None = None, **kwargs) -> dict[int, PoseResult]:
    """``estimate_pose`` on every frame of a ``helpers.core.io.BopScene`` (with ``color``, on each frame's image)
    from ``keypoints`` {frame id: rows} as ``keypoint_rows`` / ``noisy_gt_keypoints`` give. Returns {frame id:
    PoseResult} for every frame, failures included (a frame without keypoints fails with that reason)."""
    model = as_model_keypoints(model_kp)
    out = {}
    for fid in scene.frame_ids if frame_ids is None else frame_ids:
        rows = [r for r in keypoints.get(fid) or [] if int(r["obj_id"]) == obj_id]
        if not rows:
            out[fid] = failed_pose(len(model), "no keypoints for this frame", method)
            continue
        kp, conf = np.asarray(rows[0]["keypoints"], dtype=np.float64), rows[0].get("confidence")
        conf = None if conf is None else np.asarray(conf, dtype=np.float64).reshape(-1)
        cam = scene.cameras[fid]
        depth = scene.depth(fid) if (method == "horn" or icp) and scene.has_depth(fid) else None
        image = scene.rgb(fid) if color is not None else None
        out[fid] = estimate_pose(kp[:, :2], cam.K, model, method=method, depth=depth, dist=cam.dist, conf=conf,
                                 icp=icp and depth is not None, model_points=model_points, reject=reject,
                                 seed=seed + int(fid), color=color, image=image, **kwargs)
    return out


def write_bop_results(path, rows, overwrite: bool = False) -> Path:
    """Write a BOP19 results CSV ``scene_id,im_id,obj_id,score,R,t,time`` (R row-major, t in mm, time s).

    ``rows``: iterable of dicts with scene_id, im_id, obj_id, score, T_cam_obj (4, 4, metres), time (s; the
    BOP toolkit wants the same time for every estimate of one image, -1 if unknown). Frames without a pose are
    simply absent, as BOP expects; the evaluator counts them as failures.
    """
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for r in rows:
        T = as_transform(r["T_cam_obj"], f"T_cam_obj of image {r['im_id']}")
        R_list = " ".join(f"{x:.8f}" for x in T[:3, :3].reshape(-1))
        t = " ".join(f"{x:.4f}" for x in T[:3, 3] * io.MM_PER_M)
        lines.append(f"{int(r['scene_id'])},{int(r['im_id'])},{int(r['obj_id'])},{float(r['score']):.6f},"
                     f"{R_list},{t},{float(r.get('time', -1.0)):.6f}")
    return io.atomic_write_text(path, "\n".join(lines) + "\n", overwrite)


def keypoint_rows(predictions) -> dict:
    """Predicted keypoints in one layout: {frame id: [{"obj_id", "keypoints" (K, 3), "confidence" (K,)}]}.

    Accepts a scene_kpts.json path (what ``python -m helpers predict`` writes), its parsed form, or the networks'
    in-memory predictions {frame id: {"obj_id", "keypoints" (K, 3) as u, v, confidence, ...}}.
    """
    if isinstance(predictions, (str, Path)):
        return io.read_scene_kpts(predictions)
    out = {}
    for fid, v in predictions.items():
        if isinstance(v, dict):
            kp = np.asarray(v["keypoints"], dtype=np.float64)
            conf = v.get("confidence", kp[:, 2] if kp.shape[1] > 2 else None)
            v = [{"obj_id": int(v.get("obj_id", 1)), "keypoints": kp, "confidence": conf}]
        out[int(fid)] = v
    return out


def noisy_gt_keypoints(scene, noise_px: float, rng: np.random.Generator) -> dict:
    """The scene's exact keypoint labels (scene_kpts.json) plus Gaussian pixel noise of ``noise_px`` per axis,
    in the layout of ``keypoint_rows`` (no confidences): a controlled stand-in for the networks."""
    if scene.kpts is None:
        raise FileNotFoundError(f"{scene.root / 'scene_kpts.json'} does not exist: GT keypoints need it")
    out = {fid: [{"obj_id": r["obj_id"], "keypoints": np.array(r["keypoints"], dtype=np.float64)} for r in rows]
           for fid, rows in scene.kpts.items()}
    for rows in out.values():
        for r in rows:
            r["keypoints"][:, :2] += rng.normal(scale=noise_px, size=(len(r["keypoints"]), 2))
    return out
