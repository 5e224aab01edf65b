"""``python -m helpers real``: the whole pipeline on real frames, scored on an arrangement it never saw.

The real data is ``../shared/data/lmo_scene2_dev`` (BOP LM-O, CC BY-SA 4.0): a Kinect moving round a cluttered
table, every object with ground truth. Object 6 stands in for the marker (its pose gives ``T_cam_marker``), and
the object is obj 8 (the driller, a hand tool like the paper's). The table was rearranged while filming: each
arrangement is one capture of the paper, labelled from its own clicks.

1. **Arrangements and clicks.** :func:`~helpers.labeling.object_arrangements` splits the video where the object
   moved relative to the marker; each arrangement with at least :data:`MIN_FRAMES` frames gets simulated clicks
   (the true projection plus 2 px noise; 5 frames x 6 keypoints where the views allow, else fewer) and is
   labelled as one segment (:func:`~helpers.labeling.label_segments`).
2. **Roles.** The last arrangement is the test set (scored against LM-O's own poses, used for nothing else), one
   more is the tuning set (checkpoints and the choice of training sources are made on its click labels), the
   rest are training frames.
3. **Training sources.** The training frames, cut-and-paste composites of them on photos, and renders of the
   scanned mesh among the scene's other meshes, with a consumer camera's effects
   (:func:`~helpers.twin.render_training_views` with ``distractors`` and ``camera_effects``). ``--mixes``
   trains one detector + hourglass per mix of sources (``real``, ``composites`` = real + composites,
   ``renders`` = real + composites + renders, ``lookalikes`` = real + composites with look-alikes of the
   object's pixels under it; half of each training set from the real frames, or, with ``_all``, every frame of
   each source as it comes). ``--detector-mix`` gives the detector a mix of its own (e.g. composites and renders
   beside keypoints learnt from the real frames and composites).
4. **Scoring.** Each mix's networks run on the test frames (``python -m helpers estimate --checkpoint ...
   --method pnp``: LM-O's dev frames have no depth) -> BOP19 CSV -> ADD-0.1d against LM-O's poses, beside
   PCK@10px and the detector's IoU on frames where the object is at least half visible.
5. ``--final MIX`` (or ``best``: the best mix on the tuning arrangement) trains once more on every labelled
   arrangement; ``--ship`` copies those networks to data_samples/checkpoints/lmo_obj8 and the same mix's
   held-out networks (training arrangements only) to lmo_obj8_heldout.

Quick mode (``WORKBOOK_QUICK=1``) makes a few composites and renders and trains a few steps: the same code on
less data, for CI.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from . import labeling, pipeline
from .core import io
from .core.config import DATA_SAMPLES, QUICK, RESULTS, SHARED_DATA

__all__ = ["LMO", "OBJ_ID", "MARKER_OBJ_ID", "MIN_FRAMES", "MIXES", "SHIPPED", "SHIPPED_HELD_OUT",
           "TRAIN_SETTINGS", "subset_scene", "prepared_scenes", "surface_keypoint_scenes",
           "prepare", "train_mix", "evaluate", "format_scores", "main"]

LMO = SHARED_DATA / "lmo_scene2_dev"
OBJ_ID, MARKER_OBJ_ID = 8, 6
#: an arrangement with fewer frames (marker and object both posed) is left unlabelled
MIN_FRAMES = 5
#: training sources of each mix. The mixes with "_all" train on every frame of each source as it comes (the real
#: frames are then a few % of the data); the others draw half of the training set from the real frames
#: (``--dr-fraction 0.5``, each real frame repeated with fresh augmentation).
MIXES = {"real": ("real",), "composites": ("real", "composites"), "renders": ("real", "composites", "renders"),
         "composites_all": ("real", "composites"), "renders_all": ("real", "composites", "renders"),
         "lookalikes": ("real", "lookalikes")}
#: the share of the training set drawn from the real frames in a mix of several sources (None: as they come)
REAL_SHARE = {"composites": 0.5, "renders": 0.5, "lookalikes": 0.5}
#: the shipped networks trained on every arrangement of the dev frames
SHIPPED = DATA_SAMPLES / "checkpoints" / "lmo_obj8"
#: the same mix trained on the training arrangements only: the networks scored on the test arrangement
SHIPPED_HELD_OUT = DATA_SAMPLES / "checkpoints" / "lmo_obj8_heldout"
#: per network: steps, batch and validation of `python -m helpers train` (defaults for everything else); the two
#: networks train at once in two processes (--jobs 2), within 30 minutes on a 2-core CPU
TRAIN_SETTINGS = {"steps": 3000, "batch_size": 16, "val_every": 250, "quick_steps": 4}
#: what is made for training: composites, rendered videos x frames (quick mode: a few of each); 2,000 renders
#: take about 3.5 min on one core
DATA_SIZES = {"composites": 600, "render_videos": 50, "render_frames": 40}
QUICK_SIZES = {"composites": 12, "render_videos": 1, "render_frames": 4}


def subset_scene(src: Path, dst: Path, keep) -> Path:
    """A labelled scene folder with the frames ``keep(fid)`` of ``src``: label files filtered, images linked."""
    dst = Path(dst)
    shutil.rmtree(dst, ignore_errors=True)
    dst.mkdir(parents=True)
    for name in ("scene_camera.json", "scene_gt.json", "scene_gt_info.json", "scene_kpts.json"):
        if (Path(src) / name).is_file():
            rows = io.read_json(Path(src) / name)
            io.write_json(dst / name, {k: v for k, v in rows.items() if keep(int(k))}, indent=None)
    for sub in ("rgb", "depth", "mask", "mask_visib", "mask_hull"):  # links to the kept frames' files only
        folder = Path(src) / sub
        if folder.is_dir():
            (dst / sub).mkdir()
            for f in folder.iterdir():
                if keep(int(f.name[:6])):
                    (dst / sub / f.name).symlink_to(f.resolve())
    return dst


def _in(ranges):
    return lambda fid: any(a <= fid <= b for a, b in ranges)


def _click_plan(scene, kp, mesh, candidates, obj_id):
    """The paper's 5 frames x 6 keypoints where the views allow it, else the nearest smaller plan: as an
    annotator would, fewer keypoints first (each still seen in every clicked frame), then fewer frames."""
    plans = [(f, k) for f in (5, 4, 3, 2) for k in (6, 5, 4) if f <= len(candidates)]
    for n_frames, n_keypoints in plans:
        try:
            return labeling.choose_click_frames(scene, kp, mesh, n_frames=n_frames, n_keypoints=n_keypoints,
                                                candidates=candidates, obj_id=obj_id)
        except ValueError as e:
            reason = e
    raise ValueError(f"frames {candidates[0]}-{candidates[-1]}: no plan of 2-5 frames x 4-6 keypoints: {reason}")


def prepare(out, data=LMO, obj_id: int = OBJ_ID, marker_obj_id: int = MARKER_OBJ_ID, tune: int = 2,
            noise_px: float = 2.0, quick: bool = QUICK, seed: int = 0) -> dict:
    """Labels from simulated clicks, the roles of the arrangements, composites and renders, under ``out``.

    ``tune``: index (among the labelled arrangements) of the tuning arrangement; the last one is the test set.
    Returns {"plan": the arrangements, roles, clicks and label errors (also written to ``out/plan.json``),
    "scenes": {role or source: folder}}.
    """
    from . import twin

    out, data = Path(out), Path(data)
    if not (data / "scene_gt.json").is_file():
        raise FileNotFoundError(f"{data / 'scene_gt.json'} does not exist: the real frames are absent")
    scene = labeling.scene_with_object_as_marker(data, marker_obj_id, out / "scene", keep_obj_ids=[obj_id],
                                                 overwrite=True)
    kp = io.read_keypoints(data / "keypoints_lmo.json", obj_id=obj_id)
    mesh_path = data / "models" / f"obj_{obj_id:06d}.ply"
    mesh = io.read_mesh(mesh_path)

    def posed(r):
        return [f for f in scene.frame_ids if r[0] <= f <= r[1] and scene.cameras[f].T_cam_marker is not None
                and labeling.ground_truth_pose(scene, f, obj_id) is not None]

    every = labeling.object_arrangements(scene, obj_id)
    ranges = [r for r in every if len(posed(r)) >= MIN_FRAMES]
    if len(ranges) < 3:
        raise ValueError(f"{data}: {len(ranges)} arrangements of object {obj_id} with >= {MIN_FRAMES} frames; "
                         "a training, a tuning and a test arrangement are needed")
    if not 0 <= tune < len(ranges) - 1:
        raise ValueError(f"tune must index one of the first {len(ranges) - 1} labelled arrangements; got {tune}")
    clicks = []
    for i, r in enumerate(ranges):
        frames, ks = _click_plan(scene, kp, mesh, posed(r), obj_id)
        clicks.append(labeling.simulate_clicks(scene, kp, frames, ks, noise_px=noise_px, seed=seed + i,
                                               obj_id=obj_id))
        io.write_clicks(out / "clicks" / f"arrangement_{i}.json", clicks[-1], overwrite=True)
    seg = labeling.label_segments(scene, clicks, ranges, kp, mesh)
    rep = labeling.segments_report(seg, scene, mesh, marker_sigma_deg=0.0, marker_sigma_mm=0.0, n_mc=10)
    labeling.write_segment_labels(seg, scene, out / "labels", mesh, report=rep, overwrite=True, drop_flagged=True)
    gt = [labeling.ground_truth_labels(part, scene, mesh) for part in seg.parts]
    labeling.write_segment_labels(labeling.SegmentedLabels(ranges=seg.ranges, parts=gt, outside=seg.outside),
                                  scene, out / "gt", mesh, overwrite=True)
    test, tuning = ranges[-1], ranges[tune]
    train = [r for r in ranges if r not in (test, tuning)]
    scenes = {"train": subset_scene(out / "labels", out / "train", _in(train)),
              "tune": subset_scene(out / "labels", out / "tune", _in([tuning])),
              "test": subset_scene(out / "gt", out / "test", _in([test])),
              "all": out / "labels"}
    errors = []
    for r, part in zip(ranges, seg.parts):
        e = labeling.label_errors(part, scene)["px"]
        errors.append({"frames": [int(r[0]), int(r[1])], "n_labelled": int(len(part.frame_ids)),
                       "clicked_frames": sorted(int(f) for f in part.clicks.frames),
                       "median_px": round(float(np.median(e)), 2), "p95_px": round(float(np.percentile(e, 95)), 2)})
    sizes = QUICK_SIZES if quick else DATA_SIZES
    scenes.update(_composites(scenes["train"], out, mesh_path, sizes["composites"], seed))
    obj = twin.load_object(mesh_path, data / "keypoints_lmo.json", obj_id=obj_id)
    scenes["renders"] = _clutter_renders(out / "renders", obj, data, sizes, seed)
    plan = {"data": str(data), "obj_id": obj_id, "marker_obj_id": marker_obj_id, "noise_px": noise_px,
            "arrangements": [list(map(int, r)) for r in every], "labelled": errors,
            "roles": {"train": [list(map(int, r)) for r in train], "tune": list(map(int, tuning)),
                      "test": list(map(int, test))},
            "sizes": sizes}
    io.write_json(out / "plan.json", plan, overwrite=True)
    return {"plan": plan, "scenes": scenes}


def _composites(train: Path, out: Path, mesh_path: Path, n: int, seed: int, reuse: bool = False) -> dict:
    """``n`` composites of the ``train`` frames on photos, without and with look-alikes (pieces of the object's
    pixels under it): {"composites": out/composites, "lookalikes": out/composites_lookalike}. ``reuse``: keep
    folders that are already complete."""
    from .compositing.cli import main as composite

    made = {}
    for role, folder, extra in (("composites", "composites", []),
                                ("lookalikes", "composites_lookalike", ["--lookalikes"])):
        made[role] = Path(out) / folder
        if not (reuse and (made[role] / "scene_kpts.json").is_file()):
            composite([str(train), "--backgrounds", "skimage", "--n", str(n), "--seed", str(seed), "--out",
                       str(made[role]), "--mesh", str(mesh_path), *extra, "--overwrite"])
    return made


def _clutter_renders(out: Path, obj, data: Path, sizes: dict, seed: int) -> list[Path]:
    """Renders of ``obj`` among the scene's other meshes (``data/models``), with a consumer camera's effects."""
    from . import twin

    return twin.render_training_views(out, obj, sizes["render_videos"], sizes["render_frames"], seed=seed,
                                      distractors=Path(data) / "models", camera_effects=True, overwrite=True)


def prepared_scenes(out) -> dict:
    """The scene folders :func:`prepare` wrote under ``out``: {"train", "tune", "test", "composites", "lookalikes"
    (composites with look-alikes), "all" (every labelled arrangement): folder, "renders": [folders]}."""
    out = Path(out)
    scenes = {k: out / k for k in ("train", "tune", "test", "composites")}
    scenes["lookalikes"] = out / "composites_lookalike"
    scenes["all"] = out / "labels"
    scenes["renders"] = sorted(p for p in (out / "renders").glob("render_*") if p.is_dir())
    return scenes


def surface_keypoint_scenes(out, scenes: dict, n: int, data=LMO, obj_id: int = OBJ_ID, seed: int = 0,
                            overwrite: bool = True, quick: bool = QUICK) -> tuple[dict, Path]:
    """The labelled scenes of :func:`prepare` relabelled with ``n`` surface keypoints of the mesh (farthest-point
    samples, :func:`~helpers.twin.surface_keypoints`) instead of LM-O's semantic ones.

    Writes ``out/keypoints_surface<n>.json`` (mm), ``out/surface<n>/{train,tune,test,all}``, composites of the
    relabelled training frames without and with look-alikes, ``out/surface<n>/composites`` and
    ``composites_lookalike`` (as :func:`prepare` makes them: the same seed), and the renders again with these
    keypoints, ``out/surface<n>/renders`` (the same views); returns (the scenes dict with those seven replaced, the
    keypoints file), so every mix trains on these keypoints. ``overwrite=False`` reuses what is already there.
    """
    from . import twin

    out = Path(out)
    mesh = io.read_mesh(Path(data) / "models" / f"obj_{obj_id:06d}.ply")
    points, _ = twin.surface_keypoints(mesh, n, seed=seed)
    kp = io.Keypoints(points, [f"surface_{i}" for i in range(n)], obj_id)
    kp_file = out / f"keypoints_surface{n}.json"
    if overwrite or not kp_file.is_file():
        io.write_keypoints(kp_file, kp, overwrite=overwrite)
    new = dict(scenes)
    for role in ("train", "tune", "test", "all"):
        new[role] = out / f"surface{n}" / role
        if overwrite or not (new[role] / "scene_kpts.json").is_file():
            labeling.relabel_keypoints(scenes[role], new[role], kp, mesh, overwrite=overwrite)
    new.update(_composites(new["train"], out / f"surface{n}", Path(data) / "models" / f"obj_{obj_id:06d}.ply",
                           (QUICK_SIZES if quick else DATA_SIZES)["composites"], seed, reuse=not overwrite))
    renders = out / f"surface{n}" / "renders"
    if overwrite or not (renders / "models").is_dir():
        obj = twin.load_object(Path(data) / "models" / f"obj_{obj_id:06d}.ply", kp_file, obj_id=obj_id)
        _clutter_renders(renders, obj, Path(data), QUICK_SIZES if quick else DATA_SIZES, seed)
    new["renders"] = sorted(p for p in renders.glob("render_*") if p.is_dir())
    return new, kp_file


def _source_args(scenes: dict, mix: str) -> list[str]:
    """The training CLI's ``--composites`` (and the real share) of the other sources of ``MIXES[mix]``."""
    sources = MIXES[mix]
    extra = ([scenes["composites"]] if "composites" in sources else []) + \
        ([scenes["lookalikes"]] if "lookalikes" in sources else []) + \
        (list(scenes["renders"]) if "renders" in sources else [])
    if not extra:
        return []
    argv = ["--composites", *map(str, extra)]
    if REAL_SHARE.get(mix) is not None:
        n_other = sum(len(io.read_scene_kpts(Path(e) / "scene_kpts.json")) for e in extra)
        argv += ["--dr-fraction", str(1.0 - REAL_SHARE[mix]), "--n-total", str(2 * n_other)]
    return argv


def train_mix(scenes: dict, mix: str, out, obj_id: int = OBJ_ID, final: bool = False, quick: bool = QUICK,
              overwrite: bool = False, keypoint_net: str = "hourglass", keypoints_file=None,
              steps: int | None = None, detector_net: str = "detector", detector_mix: str | None = None,
              detector_scenes: dict | None = None, in_size: int | None = None) -> Path:
    """Train detector + hourglass on the sources of ``MIXES[mix]``; returns the checkpoint folder ``out``.

    ``final``: train on every labelled arrangement (no tuning set; the last step's weights) instead of the
    training arrangements (the checkpoint with the best tuning score). ``keypoint_net``: "hourglass" (the
    paper's) or "efficientnet" (ImageNet-pretrained, :mod:`helpers.networks.pretrained`); ``detector_net``:
    "detector" (the paper's) or "efficientnet_detector" (ImageNet-pretrained); ``detector_mix``: the detector's
    own mix (default ``mix``), trained on ``detector_scenes`` (default ``scenes``: e.g. the click labels while the
    keypoint network learns other keypoints); ``keypoints_file``: the 3D keypoints the labels project, recorded in
    the checkpoint; ``steps``: instead of TRAIN_SETTINGS'; ``in_size``: the keypoint network's crop side (px; None:
    its default).
    """
    from .networks.cli import main as train

    for m in (mix, detector_mix):
        if m is not None and m not in MIXES:
            raise ValueError(f"unknown mix {m!r}; choose one of {sorted(MIXES)}")
    steps = TRAIN_SETTINGS["quick_steps"] if quick else steps or TRAIN_SETTINGS["steps"]

    def argv_for(kind: str, sc: dict, m: str) -> list[str]:
        argv = ["--kind", kind, "--detector-net", detector_net, "--keypoint-net", keypoint_net,
                "--train", str(sc["all" if final else "train"]), "--obj-id", str(obj_id),
                *(["--keypoints", str(keypoints_file)] if keypoints_file and kind != detector_net else []),
                "--out", str(out), "--batch-size", str(TRAIN_SETTINGS["batch_size"]), *_source_args(sc, m),
                "--steps", str(steps), "--val-every", str(steps if final or quick else TRAIN_SETTINGS["val_every"])]
        argv += [] if final else ["--val", str(sc["tune"])]
        argv += ["--in-size", str(in_size)] if in_size and kind != detector_net else []
        return argv + (["--overwrite"] if overwrite else [])

    t0 = time.perf_counter()
    if detector_mix in (None, mix) and detector_scenes is None:
        rc = train([*argv_for("both", scenes, mix), "--jobs", "1" if quick else "2"])
    else:  # each network on its own sources: two trainings, at once unless quick
        jobs = [argv_for(detector_net, detector_scenes or scenes, detector_mix or mix),
                argv_for(keypoint_net, scenes, mix)]
        if quick:
            rc = max(train(j) for j in jobs)
        else:
            procs = [subprocess.Popen([sys.executable, "-m", "helpers.networks.cli", *j, "--threads", "1"])
                     for j in jobs]
            rc = max(p.wait() for p in procs)
    if rc:
        raise RuntimeError(f"training the {mix} mix failed (exit code {rc})")
    print(f"{mix}: trained in {time.perf_counter() - t0:.0f} s -> {out}")
    return Path(out)


def evaluate(checkpoint, scene, out_csv, data=LMO, obj_id: int = OBJ_ID, min_visible: float = 0.5,
             keypoints_file=None, pnp_args: tuple[str, ...] = ()) -> dict:
    """Predict + PnP on ``scene`` (``python -m helpers estimate --checkpoint``), then score it.

    Returns ADD-0.1d over every frame of ``scene`` with ground truth (``add``, a frame without a pose counts as a
    miss) and, on frames where the object is at least ``min_visible`` visible: ``add_visible``, ``pck10``
    (keypoints within 10 px of the ground-truth projections, over self-visible keypoints), ``iou50`` (frames
    whose detected box overlaps the true box by IoU >= 0.5) and ``pck10_true_box`` (the hourglass cropping at the
    true box: the keypoints alone), ``median_px_all`` / ``pck10_all`` (every predicted keypoint, hidden ones
    included, at the detector's box), with the counts. ``keypoints_file``: the 3D keypoints the network predicts
    (default: those its checkpoint records, else LM-O's semantic ones); ``pnp_args``: more flags of
    ``estimate`` (e.g. ``("--min-conf", "0.2", "--ransac-px", "8")``). A checkpoint that predicts other keypoints
    than the scene's labels (e.g. surface keypoints) is scored against the scene relabelled with its own, from each
    frame's pose (:func:`~helpers.labeling.relabel_keypoints`, beside ``out_csv``).
    """
    from .networks.checkpoint import load_models
    from .networks.data import read_labelled_frames
    from .networks.evaluation import evaluate_scene as keypoint_errors
    from .networks.inference import predict_frame_refined
    from .pose.add_scores import model_points, scene_scores, summarize_scores
    from .pose.metrics import read_bop_results

    data, out_csv = Path(data), Path(out_csv)
    own = pipeline.checkpoint_keypoints(checkpoint, keypoints_file)
    labels = next(iter(io.read_scene_kpts(Path(scene) / "scene_kpts.json").values()))[0]["keypoints"]
    if own is not None and len(own.points) != len(labels):
        mesh = io.read_mesh(data / "models" / f"obj_{obj_id:06d}.ply")
        scene = labeling.relabel_keypoints(scene, out_csv.parent / f"{Path(scene).name}_{len(own.points)}_keypoints",
                                           own, mesh, overwrite=True)
    kp_path = keypoints_file or (None if pipeline.checkpoint_keypoints(checkpoint) else data / "keypoints_lmo.json")
    rc = pipeline.estimate([str(scene), "--checkpoint", str(checkpoint), "--method", "pnp", "--obj-id", str(obj_id),
                            *(["--keypoints", str(kp_path)] if kp_path else []), "--out", str(out_csv), "--overwrite",
                            *pnp_args])
    if rc:
        raise RuntimeError(f"estimate failed on {scene} (exit code {rc})")
    preds = {f: r[0] for f, r in io.read_scene_kpts(pipeline.predictions_path(out_csv)).items() if r}
    gt, info = io.read_scene_gt(data / "scene_gt.json"), io.read_scene_gt_info(data / "scene_gt_info.json")
    visib = {f: i["visib_fract"] for f, rows in gt.items() for g, i in zip(rows, info[f]) if g.obj_id == obj_id}
    items = [it for it in read_labelled_frames([scene], obj_id=obj_id)
             if it.frame_id in preds and visib.get(it.frame_id, 0.0) >= min_visible]
    half = {it.frame_id for it in items}
    scored = keypoint_errors(scene, {f: preds[f] for f in half}, obj_id=obj_id)  # self-visible keypoints, px
    errs, iou = scored["errors"], scored["iou"]
    errs_all = np.concatenate([np.linalg.norm(np.asarray(preds[it.frame_id]["keypoints"])[:, :2] - it.keypoints[:, :2],
                                              axis=1) for it in items])  # hidden keypoints included
    det, hg = load_models(checkpoint)
    errs_true_box = []  # the hourglass cropping at the true box: the keypoints alone
    for it in items:
        v = it.keypoints[:, 2] > 0
        uv = predict_frame_refined(io.read_image(it.rgb_path), det, hg, bbox=it.bbox)["keypoints"][:, :2]
        errs_true_box.append(np.linalg.norm(uv[v] - it.keypoints[v, :2], axis=1))
    errs_true_box = np.concatenate(errs_true_box)
    bop = io.BopScene(scene)
    pts = model_points(io.read_mesh(data / "models" / f"obj_{obj_id:06d}.ply"))
    diameter = io.read_models_info(data / "models" / "models_info.json")[obj_id]["diameter"]
    rows = read_bop_results(out_csv)
    every = summarize_scores(scene_scores(rows, bop, pts, obj_id=obj_id), diameter)
    visible = summarize_scores(scene_scores(rows, bop, pts, obj_id=obj_id, frame_ids=sorted(half)), diameter)
    return {"n_frames": every["n_frames"], "add": every["add_rate"], "n_visible": visible["n_frames"],
            "add_visible": visible["add_rate"], "pck10": float(np.mean(errs <= 10.0)),
            "pck5": float(np.mean(errs <= 5.0)), "median_px": float(np.median(errs)), "n_keypoints": int(errs.size),
            "median_px_all": float(np.median(errs_all)), "pck10_all": float(np.mean(errs_all <= 10.0)),
            "iou50": float(np.mean(iou >= 0.5)), "pck10_true_box": float(np.mean(errs_true_box <= 10.0)),
            "median_t_cm": 100 * every["median_t"], "median_r_deg": every["median_r"], "n_failed": every["n_failed"]}


def format_scores(scores: dict[str, dict]) -> str:
    """A table of :func:`evaluate`'s figures, one row per network (mix)."""
    head = (f"{'networks':<24} {'ADD-0.1d':>9} {'(>=1/2 vis)':>11} {'PCK@10px':>9} {'PCK@5px':>8} {'IoU>=0.5':>9} "
            f"{'PCK@10 true box':>15} {'median t':>9} {'median R':>9}")
    lines = [head]
    for name, s in scores.items():
        lines.append(f"{name:<24} {100 * s['add']:>8.1f}% {100 * s['add_visible']:>10.1f}% {100 * s['pck10']:>8.1f}% "
                     f"{100 * s['pck5']:>7.1f}% {100 * s['iou50']:>8.1f}% {100 * s['pck10_true_box']:>14.1f}% "
                     f"{s['median_t_cm']:>7.2f}cm {s['median_r_deg']:>7.2f}deg")
    n = next(iter(scores.values()))
    lines.append(f"({n['n_frames']} frames, {n['n_visible']} at least half visible, {n['n_keypoints']} keypoints)")
    return "\n".join(lines)


def _ship(ckpt: Path, dst: Path) -> None:
    dst.mkdir(parents=True, exist_ok=True)
    kinds = ("detector", "efficientnet_detector", "hourglass", "efficientnet")
    for old in (dst / f"{k}{ext}" for k in kinds for ext in (".pt", "_curves.csv")):
        if old.is_file() and not (ckpt / old.name).is_file():  # a network of another kind is replaced, not kept
            old.unlink()
    for name in (f"{k}{ext}" for k in kinds for ext in (".pt", "_curves.csv")):
        if (ckpt / name).is_file():
            shutil.copy2(ckpt / name, dst / name)
    print(f"shipped {ckpt} -> {dst}")


def main(argv: list[str] | None = None) -> int:
    """``python -m helpers real [--out DIR] [--mixes real,composites,renders] [--final MIX] [--ship]``."""
    ap = argparse.ArgumentParser(prog="python -m helpers real", description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=LMO, help=f"BOP scene with ground truth (default {LMO})")
    ap.add_argument("--out", type=Path, default=RESULTS / "real_frames", help="work folder (default results/)")
    ap.add_argument("--mixes", default="real,composites,renders",
                    help=f"comma-separated training mixes to train and score ({', '.join(MIXES)}), or 'none'")
    ap.add_argument("--final", choices=[*sorted(MIXES), "best"],
                    help="then train this mix on every labelled arrangement; best: the mix with the best tuning "
                    "scores (ADD-0.1d, then PCK@10px) among --mixes")
    ap.add_argument("--ship", action="store_true",
                    help=f"with --final: copy its networks to {SHIPPED} and, when --mixes trained it, its held-out "
                    f"networks to {SHIPPED_HELD_OUT} (replacing them)")
    ap.add_argument("--score", type=Path, nargs="*", default=[],
                    help="also score these checkpoint folders on the test arrangement (e.g. the shipped ones)")
    ap.add_argument("--skip-prepare", action="store_true", help="reuse the labels and sources already in --out")
    ap.add_argument("--tune", type=int, default=2, help="index of the tuning arrangement (default 2)")
    ap.add_argument("--overwrite", action="store_true",
                    help="retrain networks already in --out/networks (default: score them as they are)")
    ap.add_argument("--keypoint-net", choices=["hourglass", "efficientnet"], default="hourglass",
                    help="the keypoint network: the paper's hourglass or ImageNet-pretrained EfficientNet-Lite0")
    ap.add_argument("--detector-net", choices=["detector", "efficientnet_detector"], default="detector",
                    help="the detector: the paper's small CenterNet or CenterNet's head on ImageNet-pretrained "
                    "EfficientNet-Lite0")
    ap.add_argument("--detector-mix", choices=sorted(MIXES),
                    help="the detector's own training mix (default: each mix of --mixes / --final, as the keypoints')")
    ap.add_argument("--steps", type=int, help=f"training steps of each network (default {TRAIN_SETTINGS['steps']})")
    ap.add_argument("--surface-keypoints", type=int, metavar="N",
                    help="train on N farthest-point surface keypoints of the mesh instead of LM-O's 11 semantic ones "
                    "(every source of every mix is relabelled)")
    ap.add_argument("--in-size", type=int, help="the keypoint network's square crop side, px (default 128)")
    ap.add_argument("--visible-only", action="store_true",
                    help="score with the PnP pose refined on the keypoints that it leaves unhidden by the "
                    "mesh (estimate --visible-only; beyond the paper)")
    a = ap.parse_args(argv)
    mixes = [] if a.mixes == "none" else [m.strip() for m in a.mixes.split(",") if m.strip()]
    bad = [m for m in mixes if m not in MIXES]
    if bad:
        raise ValueError(f"unknown mix {bad[0]!r}; choose from {', '.join(MIXES)}")
    if a.ship and not a.final:
        raise ValueError("--ship copies the --final networks: give --final MIX")
    if a.surface_keypoints is not None and a.surface_keypoints < 4:
        raise ValueError(f"--surface-keypoints must be at least 4 (PnP needs four); got {a.surface_keypoints}")
    if a.in_size is not None:  # refused here, before anything is written, naming the value
        from .networks.checkpoint import MODELS

        MODELS[a.keypoint_net][1](n_keypoints=4, in_size=a.in_size)
    if a.final == "best" and len(mixes) < 2:
        raise ValueError("--final best chooses among the --mixes trained in this run: give two or more")
    if not (Path(a.data) / "scene_gt.json").is_file():
        print(f"skipped: the real frames {a.data} are absent")
        return 0
    t0 = time.perf_counter()
    if a.skip_prepare:
        plan = io.read_json(a.out / "plan.json")
        scenes = prepared_scenes(a.out)
    else:
        prep = prepare(a.out, a.data, tune=a.tune)
        plan, scenes = prep["plan"], prep["scenes"]
    for row in plan["labelled"]:
        print(f"arrangement {row['frames'][0]}-{row['frames'][1]}: {row['n_labelled']} frames labelled from clicks "
              f"in {row['clicked_frames']}; label error median {row['median_px']} px, p95 {row['p95_px']} px")
    print(f"roles: train {plan['roles']['train']}, tune {plan['roles']['tune']}, test {plan['roles']['test']}")
    kp_file, own_scenes = None, None
    if a.surface_keypoints:
        own_scenes = scenes  # the click labels: the detector learns their boxes, from any mix
        scenes, kp_file = surface_keypoint_scenes(a.out, scenes, a.surface_keypoints, a.data,
                                                  overwrite=not a.skip_prepare)
    pnp_args = ("--visible-only", "--mesh", str(a.data / "models" / f"obj_{OBJ_ID:06d}.ply")) if a.visible_only else ()
    train_kw = {"keypoint_net": a.keypoint_net, "keypoints_file": kp_file, "detector_net": a.detector_net,
                "steps": a.steps, "detector_mix": a.detector_mix,
                "detector_scenes": own_scenes if a.detector_mix else None, "in_size": a.in_size}
    scores, tuning = {}, {}
    for mix in mixes:
        ckpt = a.out / "networks" / mix
        if not a.overwrite and all((ckpt / f"{k}.pt").is_file() for k in (a.detector_net, a.keypoint_net)):
            print(f"{mix}: reusing the networks in {ckpt} (--overwrite retrains them)")
        else:
            train_mix(scenes, mix, ckpt, overwrite=a.overwrite, **train_kw)
        tuning[mix] = evaluate(ckpt, scenes["tune"], ckpt / "tune_pnp.csv", a.data, keypoints_file=kp_file,
                               pnp_args=pnp_args)
        scores[mix] = evaluate(ckpt, scenes["test"], ckpt / "test_pnp.csv", a.data, keypoints_file=kp_file,
                               pnp_args=pnp_args)
    if tuning:
        print("tuning arrangement (click labels; the mixes are compared here):\n" + format_scores(tuning))
    final = a.final
    if final == "best":
        final = max(tuning, key=lambda m: (tuning[m]["add"], tuning[m]["pck10"]))
        print(f"chosen on the tuning arrangement: {final}")
    if final:
        ckpt = train_mix(scenes, final, a.out / "networks" / f"final_{final}", final=True, overwrite=a.overwrite,
                         **train_kw)
        if a.ship:
            _ship(ckpt, SHIPPED)
            if final in mixes:
                _ship(a.out / "networks" / final, SHIPPED_HELD_OUT)
    for folder in a.score:
        name = Path(folder).name
        scores[name] = evaluate(folder, scenes["test"], a.out / f"test_{name}_pnp.csv", a.data, pnp_args=pnp_args)
    if scores:
        text = "test arrangement (LM-O's poses; never trained or tuned on):\n" + format_scores(scores)
        print(text)
        name = "_".join(mixes + ([f"final_{final}"] if final else []) + ([f"{len(a.score)}_scored"] if a.score else [])
                        + (["visible"] if a.visible_only else []))
        io.write_json(a.out / f"scores_{name}.json", {"tuning": tuning, "test": scores, "plan": plan}, overwrite=True)
    print(f"done in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
