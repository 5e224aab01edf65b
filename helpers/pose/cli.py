"""``python -m helpers estimate`` (``main``): a scene's poses from keypoints (predicted, ``--keypoints-from``, or
the scene's labels plus noise, ``--gt-keypoints-noise``) as a BOP19 results CSV; ``python -m helpers evaluate``
(``main_evaluate``): such a CSV scored against the scene's ground truth. The work is done in ``estimate`` and
``add_scores``; this module is the command line only.

The model files (``--keypoints``, ``--mesh``) default to ``obj_<id>_keypoints.json`` and ``obj_<id>.ply`` in the
``models`` folder that the caller passes (the workbook's command line passes its samples'); without one they
must be given.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..core import io
from . import add_scores, metrics
from .color_turn import colored_surface
from .estimate import estimate_scene, noisy_gt_keypoints, write_bop_results
from .refinement import surface_points
from .visible_pnp import as_ray_caster

__all__ = ["main", "main_evaluate"]


def _model_file(p: argparse.ArgumentParser, given: Path | None, models: Path | None, name: str, flag: str) -> Path:
    """``given``, else ``name`` in the ``models`` folder; neither: the command line's error."""
    if given is not None:
        return given
    if models is None:
        p.error(f"{flag} is required (no default models folder)")
    return Path(models) / name


def _default(models: Path | None, name: str) -> str:
    return f"default {Path(models) / name}" if models is not None else "required"


def main(argv: list[str] | None = None, models: Path | None = None) -> int:
    """``python -m helpers estimate``; ``models``: the folder the model files default to (None: give them)."""
    p = argparse.ArgumentParser(prog="python -m helpers estimate",
                                description="Object poses from 2D keypoints (PnP-RANSAC or Horn) -> BOP19 CSV.")
    p.add_argument("scene", type=Path, help="BOP scene folder (rgb/, depth/, scene_camera.json)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--keypoints-from", type=Path,
                     help="predicted keypoints, scene_kpts.json format with confidences (python -m helpers predict)")
    src.add_argument("--gt-keypoints-noise", type=float, metavar="PX",
                     help="controlled run: the scene's own scene_kpts.json plus Gaussian noise of PX pixels")
    p.add_argument("--keypoints", type=Path, default=None,
                   help=f"3D model keypoints ({_default(models, 'obj_<id>_keypoints.json')})")
    p.add_argument("--mesh", type=Path, default=None,
                   help=f"model mesh for --icp ({_default(models, 'obj_<id>.ply')})")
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
    p.add_argument("--visible-only", action="store_true",
                   help="use the keypoints that the first pose leaves unhidden by the --mesh (self-occlusion; "
                   "beyond the paper): PnP refines that pose on them (helpers.pose.visible_pnp), Horn solves "
                   "again on them (helpers.pose.visible_horn)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="results CSV (with --method both: _pnp/_horn suffixes)")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)

    scene = io.BopScene(args.scene)
    methods = ["pnp", "horn"] if args.method == "both" else [args.method]
    if "horn" in methods and not (scene.root / "depth").is_dir():
        raise ValueError(f"scene {scene.root} has no depth/ folder: --method {args.method} needs depth images "
                         "(Horn's method lifts the keypoints with them); use --method pnp")
    kp_path = _model_file(p, args.keypoints, models, f"obj_{args.obj_id:06d}_keypoints.json", "--keypoints")
    model_kp = io.read_keypoints(kp_path, obj_id=args.obj_id).points
    model_points, color = None, None
    caster = None
    if args.icp or args.color or args.visible_only:
        mesh_path = _model_file(p, args.mesh, models, f"obj_{args.obj_id:06d}.ply", "--mesh")
        mesh = io.read_mesh(mesh_path)
        caster = as_ray_caster(mesh) if args.visible_only else None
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
        kw = ({"keypoint_noise_px": args.px_noise} if m == "horn" else {"reprojection_error_px": args.ransac_px})
        results = estimate_scene(scene, preds, model_kp, method=m, icp=args.icp, model_points=model_points,
                                 reject=reject, obj_id=args.obj_id, seed=args.seed, min_conf=args.min_conf,
                                 color=color, visible=caster, **kw)
        rows = [{"scene_id": scene_id, "im_id": fid, "obj_id": args.obj_id, "score": r.n_inliers / len(model_kp),
                 "T_cam_obj": r.T_cam_obj, "time": r.info.get("time_s", -1.0) + r.info.get("icp_time_s", 0.0)}
                for fid, r in results.items() if r.ok]
        path = write_bop_results(outs[m], rows, overwrite=args.overwrite)
        print(f"{m}: {len(rows)}/{len(results)} frames with a pose -> {path}")
        reasons = Counter(r.reason for r in results.values() if not r.ok)
        if reasons:
            print(f"  {sum(reasons.values())} failures: " + "; ".join(f"{c} x {r}" for r, c in sorted(reasons.items())))
    return 0


def main_evaluate(argv: list[str] | None = None, models: Path | None = None) -> int:
    """``python -m helpers evaluate RESULTS.csv SCENE``: the paper's Tables I and II of a results CSV, and the
    scores beyond them (``add_scores``); ``models``: the folder the mesh defaults to (None: give ``--mesh``)."""
    p = argparse.ArgumentParser(prog="python -m helpers evaluate", description="Score a BOP19 results CSV against "
                                "a scene's ground truth; print the paper's Tables I and II.")
    p.add_argument("results", type=Path, help="BOP19 results CSV (python -m helpers estimate)")
    p.add_argument("scene", type=Path, help="BOP scene folder with scene_gt.json")
    p.add_argument("--mesh", type=Path, default=None, help=f"model mesh ({_default(models, 'obj_<id>.ply')})")
    p.add_argument("--obj-id", type=int, default=1)
    p.add_argument("--json", type=Path, default=None, help="also write the summary and per-frame errors as JSON")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)

    scene = io.BopScene(args.scene)
    mesh_path = _model_file(p, args.mesh, models, f"obj_{args.obj_id:06d}.ply", "--mesh")
    pts = add_scores.model_points(io.read_mesh(mesh_path))
    info_path = mesh_path.parent / "models_info.json"
    info = io.read_models_info(info_path).get(args.obj_id, {}) if info_path.is_file() else {}
    diameter = float(info.get("diameter") or add_scores.model_diameter(pts))
    errors = add_scores.scene_scores(metrics.read_bop_results(args.results), scene, pts, obj_id=args.obj_id)
    summary = add_scores.summarize_scores(errors, diameter)
    print(add_scores.score_tables({f"{scene.root.name} ({args.results.stem})": summary}))
    failed = [e.im_id for e in errors if not e.ok]
    if failed:
        print(f"frames without a pose ({len(failed)}): {failed[:20]}{' ...' if len(failed) > 20 else ''}")
    if args.json is not None:
        io.write_json(args.json, {"summary": summary, "frames": [asdict(e) for e in errors]}, overwrite=args.overwrite)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
