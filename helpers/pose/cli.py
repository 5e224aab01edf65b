"""``python -m helpers estimate`` (``main``): a scene's poses from keypoints (predicted, ``--keypoints-from``, or
the scene's labels plus noise, ``--gt-keypoints-noise``) as a BOP19 results CSV; ``python -m helpers evaluate``
(``main_evaluate``): such a CSV scored against the scene's ground truth.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..core import io
from ..core.config import DATA_SAMPLES
from ..core.geometry import as_transform
from . import metrics
from .color_turn import ColoredSurface, colored_surface, refine_roll_color
from .keypoint_pose import PoseResult, as_keypoint_pixels, as_model_keypoints, failed_pose, pose_horn, pose_pnp
from .refinement import depth_points_near, refine_icp, surface_points

__all__ = ["estimate_pose", "estimate_scene", "keypoint_rows", "noisy_gt_keypoints", "write_bop_results", "main",
           "main_evaluate"]


def estimate_pose(uv, K, model_kp, method: str = "pnp", depth=None, dist=None, conf=None, icp: bool = False,
                  model_points=None, reject: str | None = "eigen", seed: int = 0, color: ColoredSurface | None = None,
                  image=None, **kwargs) -> PoseResult:
    """One frame: ``method`` "pnp" or "horn" (needs ``depth``, metres), then optionally ICP (``icp``, needs
    depth and ``model_points`` (M, 3); a failed ICP keeps the pose, ``info["icp"]``) and the turn about the long
    axis from the mesh's colors (``color``, a ``ColoredSurface``, with ``image`` (H, W, 3) RGB; ICP once more
    after it). ``kwargs`` go to the solver. ``info["time_s"]``: the solver's time, ``info["icp_time_s"]``: ICP's
    and the color step's."""
    t0 = time.perf_counter()
    if method == "pnp":
        res = pose_pnp(uv, model_kp, K, dist, conf, seed=seed, **kwargs)
    elif method == "horn":
        if depth is None:
            return failed_pose(len(as_keypoint_pixels(uv)), "no depth image for Horn's method", "horn")
        res = pose_horn(uv, depth, K, model_kp, dist, conf, reject=reject, seed=seed, **kwargs)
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
        out[fid] = estimate_pose(kp[:, :2], cam.K, model, method, depth, cam.dist, conf, icp and depth is not None,
                                 model_points, reject=reject, seed=seed + int(fid), color=color, image=image,
                                 **kwargs)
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m helpers estimate",
                                description="Object poses from 2D keypoints (PnP-RANSAC or Horn) -> BOP19 CSV.")
    p.add_argument("scene", type=Path, help="BOP scene folder (rgb/, depth/, scene_camera.json)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--keypoints-from", type=Path,
                     help="predicted keypoints, scene_kpts.json format with confidences (python -m helpers predict)")
    src.add_argument("--gt-keypoints-noise", type=float, metavar="PX",
                     help="controlled run: the scene's own scene_kpts.json plus Gaussian noise of PX pixels")
    p.add_argument("--keypoints", type=Path, default=None,
                   help="3D model keypoints (default data_samples/models/obj_<id>_keypoints.json)")
    p.add_argument("--mesh", type=Path, default=None, help="model mesh for --icp (default data_samples/models)")
    p.add_argument("--method", choices=("pnp", "horn", "both"), default="pnp")
    p.add_argument("--reject", choices=("eigen", "sklearn", "none"), default="eigen",
                   help="Horn's outlier rejection (default: principal eigenvector)")
    p.add_argument("--icp", action="store_true", help="refine each pose by ICP on the depth image")
    p.add_argument("--color", action="store_true",
                   help="then turn each pose about the object's long axis to match the mesh's colors to the image "
                   "(needs a colored --mesh; with --icp, ICP runs again after it)")
    p.add_argument("--obj-id", type=int, default=1)
    p.add_argument("--scene-id", type=int, default=None, help="BOP scene id in the CSV (default: folder name or 0)")
    p.add_argument("--min-conf", type=float, default=0.0, help="ignore keypoints with a lower confidence")
    p.add_argument("--px-noise", type=float, default=1.0,
                   help="Horn: the keypoints' expected pixel error, sets the rejection's per-point scale")
    p.add_argument("--ransac-px", type=float, default=6.0, help="PnP: RANSAC inlier threshold, px")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="results CSV (with --method both: _pnp/_horn suffixes)")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)

    scene = io.BopScene(args.scene)
    methods = ["pnp", "horn"] if args.method == "both" else [args.method]
    if "horn" in methods and not (scene.root / "depth").is_dir():
        raise ValueError(f"scene {scene.root} has no depth/ folder: --method {args.method} needs depth images "
                         "(Horn's method lifts the keypoints with them); use --method pnp")
    kp_path = args.keypoints or DATA_SAMPLES / "models" / f"obj_{args.obj_id:06d}_keypoints.json"
    model_kp = io.read_keypoints(kp_path, obj_id=args.obj_id).points
    model_points, color = None, None
    if args.icp or args.color:
        mesh_path = args.mesh or DATA_SAMPLES / "models" / f"obj_{args.obj_id:06d}.ply"
        mesh = io.read_mesh(mesh_path)
        model_points = surface_points(mesh, 3000, seed=args.seed) if args.icp else None
        if args.color:
            try:
                color = colored_surface(mesh, seed=args.seed)
            except ValueError as e:
                raise ValueError(f"{mesh_path}: {e}") from None
    outs = {m: (args.out.with_name(f"{args.out.stem}_{m}{args.out.suffix}") if len(methods) > 1 else args.out)
            for m in methods}
    for o in outs.values():
        if o.exists() and not args.overwrite:
            raise FileExistsError(f"{o} exists; pass --overwrite to replace it")
    preds = (io.read_scene_kpts(args.keypoints_from) if args.keypoints_from is not None
             else noisy_gt_keypoints(scene, args.gt_keypoints_noise, np.random.default_rng(args.seed)))
    scene_id = args.scene_id if args.scene_id is not None else int(scene.root.name) if scene.root.name.isdigit() else 0
    reject = None if args.reject == "none" else args.reject
    for m in methods:
        kw = {"keypoint_noise_px": args.px_noise} if m == "horn" else {"reprojection_error_px": args.ransac_px}
        results = estimate_scene(scene, preds, model_kp, m, icp=args.icp, model_points=model_points, reject=reject,
                                 obj_id=args.obj_id, seed=args.seed, min_conf=args.min_conf, color=color, **kw)
        rows = [{"scene_id": scene_id, "im_id": fid, "obj_id": args.obj_id, "score": r.n_inliers / len(model_kp),
                 "T_cam_obj": r.T_cam_obj, "time": r.info.get("time_s", -1.0) + r.info.get("icp_time_s", 0.0)}
                for fid, r in results.items() if r.ok]
        path = write_bop_results(outs[m], rows, overwrite=args.overwrite)
        print(f"{m}: {len(rows)}/{len(results)} frames with a pose -> {path}")
        reasons = Counter(r.reason for r in results.values() if not r.ok)
        if reasons:
            print(f"  {sum(reasons.values())} failures: " + "; ".join(f"{c} x {r}" for r, c in sorted(reasons.items())))
    return 0


def main_evaluate(argv: list[str] | None = None) -> int:
    """``python -m helpers evaluate RESULTS.csv SCENE``: the paper's Tables I and II of a results CSV."""
    p = argparse.ArgumentParser(prog="python -m helpers evaluate", description="Score a BOP19 results CSV against "
                                "a scene's ground truth; print the paper's Tables I and II.")
    p.add_argument("results", type=Path, help="BOP19 results CSV (python -m helpers estimate)")
    p.add_argument("scene", type=Path, help="BOP scene folder with scene_gt.json")
    p.add_argument("--mesh", type=Path, default=None, help="model mesh (default data_samples/models/obj_<id>.ply)")
    p.add_argument("--obj-id", type=int, default=1)
    p.add_argument("--json", type=Path, default=None, help="also write the summary and per-frame errors as JSON")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)

    scene = io.BopScene(args.scene)
    mesh_path = args.mesh or DATA_SAMPLES / "models" / f"obj_{args.obj_id:06d}.ply"
    pts = metrics.model_points(io.read_mesh(mesh_path))
    info_path = mesh_path.parent / "models_info.json"
    info = io.read_models_info(info_path).get(args.obj_id, {}) if info_path.is_file() else {}
    diameter = float(info.get("diameter") or metrics.model_diameter(pts))
    errors = metrics.evaluate_scene(metrics.read_bop_results(args.results), scene, pts, args.obj_id)
    summary = metrics.summarize(errors, diameter)
    print(metrics.format_tables({f"{scene.root.name} ({args.results.stem})": summary}))
    failed = [e.im_id for e in errors if not e.ok]
    if failed:
        print(f"frames without a pose ({len(failed)}): {failed[:20]}{' ...' if len(failed) > 20 else ''}")
    if args.json is not None:
        io.write_json(args.json, {"summary": summary, "frames": [asdict(e) for e in errors]}, overwrite=args.overwrite)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
