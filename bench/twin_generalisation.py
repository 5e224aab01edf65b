"""The twin's networks on videos nobody trained or tuned on: held-out photos, and a look-alike setting.

    python bench/twin_generalisation.py [--checkpoints data_samples/checkpoints] [--frames 20] [--out DIR]
    python bench/twin_generalisation.py --set tuning ...     # the videos that choices are made on

Renders 22 videos of the committed tool (``--frames`` each, with depth): each capture setting (flat, side,
standing, bg1, bg2) x 4 seeds on photos that no training or tuning data shows (the table and the surroundings
drawn from photos that scikit-learn, Matplotlib and scikit-image ship and the workbook uses nowhere else:
:data:`PHOTOS`), and two videos of ``test_lookalike``, whose table and surroundings are patterns in the tool's own
colours (:data:`helpers.twin.LOOKALIKE_TEXTURES`). The networks of ``--checkpoints`` predict every frame; PnP
and Horn + ICP + the colour turn estimate the poses (``python -m helpers estimate``). Per video and pooled:

* detector: the fraction of frames with IoU >= 0.5 against the visible box;
* keypoints: PCK@5px over the labelled visible keypoints;
* ADD-0.1d of PnP (RGB only; the twin's PnP figure, chosen again on 80 tuning videos, docs/results.md), of PnP
  refined on the keypoints its first pose leaves unhidden (``estimate --visible-only``), of HORN+ICP+COL, and of
  HORN+ICP+COL with Horn again on the unhidden keypoints (``--visible-only``: the twin's depth figure since the
  tuning videos chose it);
* the largest turn about the tool's long axis (deg) and the frames turned more than 20 deg.

``--set tuning``: 12 other videos for choosing between networks, on photos and look-alike textures that neither
training nor the test videos use (:data:`TUNING_PHOTOS`; ``tune_lookalike``: checks and rings in the tool's
palette): each capture setting x 2 seeds, and 2 videos of ``tune_lookalike``. (Until the BG1 and BG2 settings joined
them, 8 videos: rules written before then name those 8.)

Beside them, the tuning videos of the samples (``val_bg1``, ``val_bg2``: what a choice between networks is made
on): the detector's IoU >= 0.8 and >= 0.5 rates and PCK@5px.

Writes ``<out>/twin_generalisation.json`` and a markdown table. Nothing is chosen here: these videos only report.
``--keep-predictions`` scores the keypoints that an earlier run with the same ``--checkpoints`` and ``--out`` left
(``scores/<video>/keypoints.json``) instead of predicting again: the pose steps alone, re-scored.
Not part of ``run_all.py`` (about 10 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

import numpy as np

from helpers import pipeline
from helpers.core import io
from helpers.core.config import DATA_SAMPLES, GENERATED, RESULTS
from helpers.demo import long_axis_turn_deg
from helpers.networks.cli import main_predict
from helpers.networks.evaluation import evaluate_scene
from helpers.networks.inference import predict_scene_refined
from helpers.pose import add_scores, metrics
from helpers.pose.color_turn import long_axis
from helpers.twin.cli import main as render

SETTINGS = ("flat", "side", "standing", "bg1", "bg2")
SEEDS = (9301, 9302, 9303, 9304)
LOOKALIKE_SEEDS = (9401, 9402)  # the default two; --lookalike-videos N takes N seeds from the first on
TUNING_SETTINGS, TUNING_SEEDS, TUNING_LOOKALIKE_SEEDS = SETTINGS, (9501, 9502), (9511, 9512)
MODELS = DATA_SAMPLES / "models"


def photo_files(tuning: bool = False) -> list[Path]:
    """Photos that installed packages ship and that no training or sample video uses: the test videos' or, with
    ``tuning``, the tuning videos' (the two sets share none)."""
    import matplotlib
    import skimage.data
    import sklearn

    mpl, ski = Path(matplotlib.__file__).parent / "mpl-data" / "sample_data", Path(skimage.data.__file__).parent
    if tuning:
        found = [mpl / "Minduka_Present_Blue_Pack.png"] + [ski / n for n in ("cell.png", "microaneurysms.png",
                                                                             "page.png")]
    else:
        found = [Path(sklearn.__file__).parent / "datasets" / "images" / n for n in ("china.jpg", "flower.jpg")]
        found += [mpl / "grace_hopper.jpg"] + [ski / n for n in ("motorcycle_left.png", "color.png")]
    return [p for p in found if p.is_file()]


PHOTOS = "sklearn china, flower; matplotlib grace_hopper; skimage motorcycle_left, color"
TUNING_PHOTOS = "matplotlib Minduka_Present_Blue_Pack; skimage cell, microaneurysms, page"


def videos(tuning: bool = False, n_lookalikes: int = 2, n_photo_seeds: int | None = None
           ) -> list[tuple[str, str, int, bool]]:
    """(name, setting, seed, on the photos) of every test video or, with ``tuning``, every tuning video.

    ``n_lookalikes``: how many look-alike videos; their seeds run on from the first of :data:`LOOKALIKE_SEEDS`
    (or :data:`TUNING_LOOKALIKE_SEEDS`), so the default 2 gives the sets as they always were.
    ``n_photo_seeds``: how many seeds of each capture setting on the photos; they run on from the first of
    :data:`SEEDS` (or :data:`TUNING_SEEDS`). None: as many as those tuples hold (4 test, 2 tuning)."""
    if n_lookalikes < 0:
        raise ValueError(f"the number of look-alike videos must be >= 0; got {n_lookalikes}")
    if n_photo_seeds is not None and n_photo_seeds < 0:
        raise ValueError(f"the number of seeds per setting on the photos must be >= 0; got {n_photo_seeds}")
    first_photo = TUNING_SEEDS[0] if tuning else SEEDS[0]
    n_photo = n_photo_seeds if n_photo_seeds is not None else len(TUNING_SEEDS if tuning else SEEDS)
    photo_seeds = range(first_photo, first_photo + n_photo)
    if tuning:
        rows = [(f"tune_photos_{s}_{seed}", s, seed, True) for s in TUNING_SETTINGS for seed in photo_seeds]
        first, name, setting = TUNING_LOOKALIKE_SEEDS[0], "tune_lookalike", "tune_lookalike"
    else:
        rows = [(f"photos_{s}_{seed}", s, seed, True) for s in SETTINGS for seed in photo_seeds]
        first, name, setting = LOOKALIKE_SEEDS[0], "lookalike", "test_lookalike"
    return rows + [(f"{name}_{seed}", setting, seed, False) for seed in range(first, first + n_lookalikes)]


#: each pose estimate scored: results file stem -> ``estimate`` flags
ESTIMATES = {"pnp": ["--method", "pnp"], "pnp_visible": ["--method", "pnp", "--visible-only"],
             "horn_icp_color": ["--method", "horn", "--icp", "--color"],
             "horn_icp_color_visible": ["--method", "horn", "--icp", "--color", "--visible-only"]}


def score_video(scene: Path, work: Path, checkpoints: Path, points: np.ndarray, diameter: float,
                axis: np.ndarray, keep_predictions: bool = False) -> dict:
    pred = work / "keypoints.json"
    if not (keep_predictions and pred.is_file()):
        main_predict([str(scene), "--checkpoint", str(checkpoints), "--out", str(pred), "--overwrite"])
    kp = {f: rows[0] for f, rows in io.read_scene_kpts(pred).items()}
    kp_eval = evaluate_scene(scene, kp)
    row = {"iou50": float(np.mean(kp_eval["iou"] >= 0.5)), "iou80": float(np.mean(kp_eval["iou"] >= 0.8)),
           "iou_mean": float(np.mean(kp_eval["iou"])), "pck5": float(np.mean(kp_eval["errors"] <= 5.0)),
           "n_keypoints": int(kp_eval["errors"].size), "n_frames": int(len(kp_eval["iou"]))}
    common = [str(scene), "--keypoints-from", str(pred), "--keypoints", str(MODELS / "obj_000001_keypoints.json"),
              "--mesh", str(MODELS / "obj_000001.ply"), "--overwrite"]
    for name, flags in ESTIMATES.items():
        pipeline.estimate([*common, *flags, "--out", str(work / f"{name}.csv")])
    bop = io.BopScene(scene)
    for name in ESTIMATES:
        rows = metrics.read_bop_results(work / f"{name}.csv")
        summary = add_scores.summarize_scores(add_scores.scene_scores(rows, bop, points), diameter)
        row[f"add_{name}"] = summary["add_rate"]
        best = {r["im_id"]: r["T_cam_obj"] for r in sorted(rows, key=lambda r: -r["score"])[::-1]}
        turns = np.array([long_axis_turn_deg(bop.gt[f][0].T_cam_obj[:3, :3], T[:3, :3], axis)
                          for f, T in best.items() if bop.gt.get(f)])
        row[f"max_turn_{name}"] = float(turns.max(initial=0))
        row[f"over20_{name}"] = int((turns > 20).sum())
    return row


def table(results: dict) -> str:
    lines = ["| video | setting | IoU >= 0.5 | PCK@5px | PnP ADD-0.1d | PnP visible ADD-0.1d | HORN+ICP+COL ADD-0.1d | "
             "HORN+ICP+COL visible ADD-0.1d | max long-axis turn (deg, visible) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, r in results["videos"].items():
        lines.append(f"| {name} | {r['setting']} | {100 * r['iou50']:.0f} % | {100 * r['pck5']:.0f} % | "
                     f"{100 * r['add_pnp']:.0f} % | {100 * r['add_pnp_visible']:.0f} % | "
                     f"{100 * r['add_horn_icp_color']:.0f} % | {100 * r['add_horn_icp_color_visible']:.0f} % | "
                     f"{r['max_turn_horn_icp_color_visible']:.1f} |")
    p = results["pooled"]
    lines.append(f"| **pooled** ({p['n_videos']} videos) | | {100 * p['iou50']:.1f} % | {100 * p['pck5']:.1f} % | "
                 f"{100 * p['add_pnp']:.1f} % | {100 * p['add_pnp_visible']:.1f} % | "
                 f"{100 * p['add_horn_icp_color']:.1f} % | {100 * p['add_horn_icp_color_visible']:.1f} % | "
                 f"{p['max_turn_horn_icp_color_visible']:.1f} ({p['over20_horn_icp_color_visible']} frames > 20) |")
    for name, r in results.get("tuning", {}).items():
        lines.append(f"\nTuning {name} ({GENERATED.name} samples): IoU >= 0.8 on {100 * r['iou80']:.0f} % of frames, "
                     f">= 0.5 on {100 * r['iou50']:.0f} %, PCK@5px {100 * r['pck5']:.1f} %.")
    lines.append(f"\nVideos with HORN+ICP+COL ADD-0.1d >= 98 %: {p['n_horn_98']} of {p['n_videos']} with Horn again on "
                 f"the unhidden keypoints ({p['n_horn_98_plain']} without); with IoU >= 0.5 on >= 95 % of frames: "
                 f"{p['n_iou_95']} of {p['n_videos']}. Pooled box IoU >= 0.8 on {100 * p['iou80']:.1f} % of frames, "
                 f"mean IoU {p['iou_mean']:.3f}.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoints", type=Path, default=DATA_SAMPLES / "checkpoints")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--out", type=Path, default=RESULTS / "twin_generalisation")
    ap.add_argument("--only", help="comma-separated video names (default: all)")
    ap.add_argument("--set", choices=["test", "tuning"], default="test", help="the videos: reported, or chosen on")
    ap.add_argument("--keep-predictions", action="store_true",
                    help="score the keypoints an earlier run left in --out instead of predicting again")
    ap.add_argument("--lookalike-videos", type=int, default=2,
                    help="how many look-alike videos (default 2; more draw further seeds of the same setting)")
    ap.add_argument("--photo-seeds", type=int, default=None,
                    help="how many seeds of each capture setting on the photos (default 4 test, 2 tuning; more "
                         "draw further seeds)")
    a = ap.parse_args(argv)
    tuning = a.set == "tuning"
    sets = videos(tuning, a.lookalike_videos, a.photo_seeds)  # refuses a negative count before anything is written
    photos = photo_files(tuning)
    if len(photos) < 2:
        raise FileNotFoundError(f"fewer than 2 held-out photos found among the packages' "
                                f"({TUNING_PHOTOS if tuning else PHOTOS})")
    folder = a.out / ("tuning_photos" if tuning else "photos")
    folder.mkdir(parents=True, exist_ok=True)
    for p in photos:
        shutil.copy2(p, folder / p.name)
    points = add_scores.model_points(io.read_mesh(MODELS / "obj_000001.ply"))
    diameter, axis = add_scores.model_diameter(points), long_axis(points)
    results = {"checkpoints": str(a.checkpoints), "frames": a.frames, "photos": [p.name for p in photos], "videos": {}}
    only = set(a.only.split(",")) if a.only else None
    results["tuning"] = {}
    for name in ("val_bg1", "val_bg2"):
        if (GENERATED / name / "scene_kpts.json").is_file() and not only:
            r = evaluate_scene(GENERATED / name, predict_scene_refined(GENERATED / name, a.checkpoints))
            results["tuning"][name] = {"iou80": r["iou80"], "iou50": float(np.mean(r["iou"] >= 0.5)),
                                       "pck5": r["pck5"]}
            print(f"tuning {name}: IoU>=0.8 {100 * r['iou80']:.0f} %, PCK@5 {100 * r['pck5']:.1f} %", flush=True)
    t0 = time.perf_counter()
    for name, setting, seed, on_photos in sets:
        if only and name not in only:
            continue
        scene, work = a.out / "videos" / name, a.out / "scores" / name
        work.mkdir(parents=True, exist_ok=True)
        if not (scene / "scene_gt.json").is_file():
            render(["--out", str(scene), "--frames", str(a.frames), "--seed", str(seed), "--setting", setting,
                    *(["--backgrounds", str(folder)] if on_photos else []), "--overwrite"])
        row = {"setting": setting, "seed": seed, "photos": on_photos,
               **score_video(scene, work, a.checkpoints, points, diameter, axis, a.keep_predictions)}
        results["videos"][name] = row
        print(f"{name}: IoU>=0.5 {100 * row['iou50']:.0f} %, PCK@5 {100 * row['pck5']:.0f} %, PnP ADD "
              f"{100 * row['add_pnp']:.0f} % (visible {100 * row['add_pnp_visible']:.0f} %), "
              f"HORN+ICP+COL ADD {100 * row['add_horn_icp_color']:.0f} % "
              f"(visible {100 * row['add_horn_icp_color_visible']:.0f} %) "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    rows = list(results["videos"].values())
    n_kp = np.array([r["n_keypoints"] for r in rows])
    n_fr = np.array([r["n_frames"] for r in rows])
    results["pooled"] = {
        "n_videos": len(rows),
        "iou50": float(np.average([r["iou50"] for r in rows], weights=n_fr)),
        "iou80": float(np.average([r["iou80"] for r in rows], weights=n_fr)),
        "iou_mean": float(np.average([r["iou_mean"] for r in rows], weights=n_fr)),
        "pck5": float(np.average([r["pck5"] for r in rows], weights=n_kp)),
        "add_pnp": float(np.average([r["add_pnp"] for r in rows], weights=n_fr)),
        "add_pnp_visible": float(np.average([r["add_pnp_visible"] for r in rows], weights=n_fr)),
        "add_horn_icp_color": float(np.average([r["add_horn_icp_color"] for r in rows], weights=n_fr)),
        "add_horn_icp_color_visible": float(np.average([r["add_horn_icp_color_visible"] for r in rows], weights=n_fr)),
        "max_turn_horn_icp_color": max(r["max_turn_horn_icp_color"] for r in rows),
        "max_turn_horn_icp_color_visible": max(r["max_turn_horn_icp_color_visible"] for r in rows),
        "over20_horn_icp_color_visible": sum(r["over20_horn_icp_color_visible"] for r in rows),
        "n_horn_98": sum(r["add_horn_icp_color_visible"] >= 0.98 for r in rows),
        "n_horn_98_plain": sum(r["add_horn_icp_color"] >= 0.98 for r in rows),
        "n_iou_95": sum(r["iou50"] >= 0.95 for r in rows),
    }
    stem = "twin_generalisation_tuning" if tuning else "twin_generalisation"
    io.write_json(a.out / f"{stem}.json", results, overwrite=True)
    text = table(results)
    (a.out / f"{stem}.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
