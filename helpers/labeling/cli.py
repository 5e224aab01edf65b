"""``python -m helpers label``: clicks -> ``T_marker_obj`` -> labels, the report and the masks of a video."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..core import io
from .full_labels import LABEL_FILES, label_scene_full, write_labels_full
from .label_report import label_report
from .segments import label_segments, parse_frame_range, segments_report, write_segment_labels
from .visibility import as_caster

__all__ = ["main"]


def _find_mesh(kp_path: Path, scene_root: Path, obj_id: int) -> Path | None:
    name = f"obj_{obj_id:06d}.ply"
    places = (kp_path.parent, kp_path.parent / "models", scene_root.parent / "models", scene_root / "models")
    return next((d / name for d in places if (d / name).is_file()), None)


def main(argv: list[str] | None = None) -> int:
    """``python -m helpers label SCENE --clicks C [C2 ...] [--segments A-B [C-D ...]] --keypoints KP [--mesh M]
    --out OUT [--overwrite]``: one click file labels every frame; several label the video in segments, one
    frame range per click file (:mod:`.segments`)."""
    ap = argparse.ArgumentParser(prog="python -m helpers label",
                                 description="clicks -> T_marker_obj -> labels for every frame of SCENE (a BOP "
                                             "scene whose scene_camera.json holds T_cam_marker)")
    ap.add_argument("scene", type=Path, help="BOP scene folder (scene_camera.json with cam_R_w2c/cam_t_w2c, rgb/)")
    ap.add_argument("--clicks", type=Path, nargs="+", required=True,
                    help="click file (JSON: frame -> keypoint -> [u, v]); several with --segments, one per segment")
    ap.add_argument("--segments", nargs="+", default=None, metavar="FIRST-LAST",
                    help="label in segments (the object rearranged within the video): one frame-id range per click "
                         "file, both ends included, e.g. --segments 0-386 387-611; each segment gets its own "
                         "T_marker_obj from its own clicks and labels only its frames")
    ap.add_argument("--keypoints", type=Path, required=True, help="model keypoints (JSON in mm, or MeshLab .pp)")
    ap.add_argument("--mesh", type=Path, default=None, help="model mesh in mm (default: obj_XXXXXX.ply beside the "
                                                           "keypoints or in models/)")
    ap.add_argument("--obj-id", type=int, default=None, help="object id (default: the click file's)")
    ap.add_argument("--out", type=Path, required=True, help="output folder (a BOP scene of labels)")
    ap.add_argument("--sigma-px", type=float, default=2.0, help="click noise, px (default 2)")
    ap.add_argument("--marker-sigma-deg", type=float, default=0.1, help="marker rotation error per axis, deg")
    ap.add_argument("--marker-sigma-mm", type=float, default=1.0, help="marker translation error per axis, mm")
    ap.add_argument("--mc-samples", type=int, default=100, help="Monte-Carlo samples for the report")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-occlusion", action="store_true", help="skip the visibility tests")
    ap.add_argument("--no-appearance", action="store_true", help="skip the image check for a moved object")
    ap.add_argument("--drop-flagged", action="store_true", help="leave frames the report flags out of the labels")
    ap.add_argument("--overwrite", action="store_true", help="replace existing labels in OUT")
    a = ap.parse_args(argv)
    if a.segments is None and len(a.clicks) > 1:
        raise ValueError(f"{len(a.clicks)} click files need --segments, one frame range FIRST-LAST per click file")
    ranges = [parse_frame_range(r) for r in a.segments] if a.segments is not None else None
    scene = io.BopScene(a.scene)
    clicks_all = [io.read_clicks(c) for c in a.clicks]
    clicks = clicks_all[0]
    obj_id = a.obj_id if a.obj_id is not None else clicks.obj_id
    kp = io.read_keypoints(a.keypoints, obj_id=obj_id)
    mesh_path = a.mesh if a.mesh is not None else _find_mesh(a.keypoints, a.scene, kp.obj_id)
    mesh = io.read_mesh(mesh_path) if mesh_path is not None else None
    out = Path(a.out)
    existing = [n for n in LABEL_FILES if (out / n).exists()]
    if existing and not a.overwrite:
        raise FileExistsError(f"{out} already holds labels ({', '.join(existing)}); pass --overwrite to replace them")
    caster = as_caster(mesh)  # one for labelling and writing
    label_kw = dict(sigma_px=a.sigma_px, occlusion=not a.no_occlusion)
    report_kw = dict(sigma_px=a.sigma_px, marker_sigma_deg=a.marker_sigma_deg, marker_sigma_mm=a.marker_sigma_mm,
                     n_mc=a.mc_samples, seed=a.seed, check_appearance=not a.no_appearance)
    write_kw = dict(names=kp.names, overwrite=a.overwrite, drop_flagged=a.drop_flagged)
    if ranges is None:
        labels = label_scene_full(scene, clicks, kp, caster, **label_kw)
        report = label_report(labels, scene, mesh, **report_kw)
        write_labels_full(labels, scene, out, caster, report=report, **write_kw)
        print(f"labelled {len(labels.frame_ids)} frames of {scene.root} -> {out}")
        _print_report(labels, report)
        return 0
    seg = label_segments(scene, clicks_all, ranges, kp, caster, names=[str(c) for c in a.clicks], **label_kw)
    report = segments_report(seg, scene, mesh, **report_kw)
    write_segment_labels(seg, scene, out, caster, report=report, **write_kw)
    print(f"labelled {len(seg.frame_ids)} frames of {scene.root} in {len(ranges)} segments -> {out}")
    for (first, last), part, rep, path in zip(ranges, seg.parts, report["segments"], a.clicks):
        print(f"  segment {first}-{last} ({path}): {len(part.frame_ids)} frames")
        _print_report(part, rep, indent="    ")
    if seg.outside:
        print(f"  not labelled, in no segment: {len(seg.outside)} frames {seg.outside}")
    return 0


def _print_report(labels, report: dict, indent: str = "  ") -> None:
    fl = report["flagged"]
    print(f"{indent}T_marker_obj from {len(labels.triangulation.points)} keypoints, {labels.clicks.n_clicks()} clicks; "
          f"click residual median {report['clicks']['label_px_median']:.2f} px; predicted label sigma median "
          f"{report['uncertainty']['sigma_px_median']:.2f} px")
    print(f"{indent}flagged: no pose {len(fl['no_camera_pose'])}, marker unreliable {len(fl['marker_unreliable'])}, "
          f"object moved {len(fl['object_moved'])}, inconsistent clicked frames {fl['clicked_frame_inconsistent']}")
    print(f"{indent}next frame worth annotating: {report['next_frame']['frame']}")
