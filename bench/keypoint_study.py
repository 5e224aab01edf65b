"""Real frames: which keypoint network and which keypoints, chosen on the tuning arrangement, reported on the test one.

    python bench/keypoint_study.py train NAME --net efficientnet [--surface 32] [--steps 2000] [--no-pretrained]
    python bench/keypoint_study.py noise [--surface 32]      # PnP from exact keypoints + noise, the test frames
    python bench/keypoint_study.py pnp NAME                  # PnP's confidence floor and RANSAC threshold
    python bench/keypoint_study.py detector NAME --net efficientnet_detector [--composites] [--steps 1000]
    python bench/keypoint_study.py folds NAME --surface 32 --composites [--lookalikes] [--renders DIR]  # leave one out
    python bench/keypoint_study.py table                     # every variant scored so far

Works on the folder of ``python -m helpers real --mixes none`` (``--work``, default results/real_frames: labels
from simulated clicks, roles of the arrangements). ``train`` trains one keypoint network on the real training
frames (batch 16, the best checkpoint by PCK@5px on the tuning arrangement), beside a detector variant's
(``--detector-from``, default det_shipped: the paper's CenterNet that ``lmo_obj8_heldout`` shipped before,
trained on the same frames; ``detector det_shipped --net detector --steps 3000`` trains one as it was), and
scores it with ``helpers.real_frames.evaluate`` (predict + PnP -> ADD-0.1d) on the tuning and the test arrangement; the
figures go to ``<work>/study/NAME/scores.json``. Nothing is chosen on the test arrangement: ``table`` marks
the best variant by its tuning scores. ``noise`` gives ADD-0.1d of PnP-RANSAC fed the exact keypoints plus
Gaussian noise of 1-7 px: what precision a keypoint set needs. ``pnp`` chooses PnP's ``--min-conf`` (keypoints
the network is less sure of are left out) and ``--ransac-px`` for a trained variant on the tuning arrangement
(ADD-0.1d, then the median error of the pose) and scores that choice on the test one. ``detector`` trains one
detector (the paper's CenterNet, or CenterNet's head on ImageNet-pretrained EfficientNet-Lite0; real frames, or
half real and half composites) and scores it beside the keypoint network of a variant (``--keypoints-from``,
default eff32). Not part of
``run_all.py``: a variant trains for about half an hour on one core. Skips with a message where the real
frames are absent.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import time
from pathlib import Path

import numpy as np

from helpers import pipeline, real_frames
from helpers.core import io
from helpers.networks.checkpoint import detector_network_file
from helpers.networks.cli import main as train

WORK = Path("results/real_frames")
NOISE_PX = (1.0, 2.0, 3.0, 5.0, 7.0)


def scenes_of(work: Path, surface: int | None) -> tuple[dict, Path]:
    scenes = real_frames.prepared_scenes(work)
    if not surface:
        return scenes, real_frames.LMO / "keypoints_lmo.json"
    kp_file, roles = work / f"keypoints_surface{surface}.json", ("train", "tune", "test", "all")
    if kp_file.is_file() and all((work / f"surface{surface}" / r / "scene_kpts.json").is_file() for r in roles):
        return {**scenes, **{r: work / f"surface{surface}" / r for r in roles}}, kp_file
    return real_frames.surface_keypoint_scenes(work, scenes, surface)


def cmd_train(a) -> None:
    scenes, kp_file = scenes_of(a.work, a.surface)
    out = a.work / "study" / a.name
    out.mkdir(parents=True, exist_ok=True)
    # the detector beside it: a detector variant's (default det_shipped, the paper's CenterNet that
    # lmo_obj8_heldout shipped before, so that every keypoint variant is scored beside the same boxes)
    det = detector_network_file(a.work / "study" / a.detector_from)
    if not det.is_file():
        raise FileNotFoundError(f"{det} does not exist: train that detector variant first (python "
                                f"bench/keypoint_study.py detector {a.detector_from} --net detector --steps 3000) or "
                                "name another with --detector-from")
    shutil.copy2(det, out / det.name)
    argv = ["--kind", a.net, "--train", str(scenes["train"]), "--val", str(scenes["tune"]), "--obj-id",
            str(real_frames.OBJ_ID), "--keypoints", str(kp_file), "--steps", str(a.steps), "--val-every", "250",
            "--batch-size", "16", "--threads", "1", "--out", str(out), "--overwrite"]
    argv += ["--no-pretrained"] if a.no_pretrained else []
    argv += ["--in-size", str(a.in_size)] if a.in_size else []
    if a.composites:  # half of the training set from composites (python -m helpers composite) or renders of them
        argv += other_sources(a.work, a.composites)
    t0 = time.perf_counter()
    steps = a.steps
    if steps:
        train(argv)
    wall = time.perf_counter() - t0
    if not steps and (out / f"{a.net}_curves.csv").is_file():  # networks trained before: their curves say how long
        last = list(csv.DictReader((out / f"{a.net}_curves.csv").open()))[-1]
        steps, wall = int(last["step"]), float(last["time_s"])
    score(out, scenes, kp_file, {"net": a.net, "surface": a.surface, "steps": steps, "pretrained":
                                 not a.no_pretrained, "in_size": a.in_size or 128, "train_s": round(wall),
                                 "composites": a.composites})


def cmd_detector(a) -> None:
    """Train a detector on the real training frames (or half composites), score it beside a keypoint variant."""
    kp_variant = a.work / "study" / a.keypoints_from
    kp_setting = json.loads((kp_variant / "scores.json").read_text())["setting"]
    scenes, kp_file = scenes_of(a.work, kp_setting["surface"])
    out = a.work / "study" / a.name
    out.mkdir(parents=True, exist_ok=True)
    kp_net = f"{kp_setting['net']}.pt"
    shutil.copy2(kp_variant / kp_net, out / kp_net)
    own = real_frames.prepared_scenes(a.work)  # the click labels: a detector needs their boxes, not keypoints
    argv = ["--kind", a.net, "--train", str(own["train"]), "--val", str(own["tune"]), "--obj-id",
            str(real_frames.OBJ_ID), "--steps", str(a.steps), "--val-every", "250", "--batch-size", "16",
            "--threads", "1", "--out", str(out), "--overwrite", "--seed", str(a.seed)]
    if a.composites:  # half of the training set from the real frames, as the real-frame mixes draw it
        argv += other_sources(a.work, [Path(scenes["composites"]).relative_to(a.work) if c == "composites"
                                       else c for c in a.composites])
    argv += ["--no-pretrained"] if a.no_pretrained else []
    t0 = time.perf_counter()
    if a.steps:
        train(argv)
    wall = time.perf_counter() - t0
    steps = a.steps
    if not steps:
        last = list(csv.DictReader((out / f"{a.net}_curves.csv").open()))[-1]
        steps, wall = int(last["step"]), float(last["time_s"])
    score(out, scenes, kp_file, {**kp_setting, "detector": a.net, "detector_seed": a.seed, "detector_steps": steps,
                                 "detector_train_s": round(wall), "detector_composites": a.composites,
                                 "keypoints_from": a.keypoints_from})


def other_sources(work: Path, names) -> list[str]:
    """The training CLI's arguments for half of the training set from the scene folders ``names`` (of ``work``;
    a folder of ``python -m helpers renders`` stands for its render_NN videos), the other half real frames."""
    folders = []
    for name in names:
        f = work / name
        if not (f / "scene_kpts.json").is_file():
            videos = sorted(v for v in f.glob("render_*") if (v / "scene_kpts.json").is_file())
            if not videos:
                raise FileNotFoundError(f"{f} holds no labelled scene (scene_kpts.json) and no render_NN videos")
            folders += videos
        else:
            folders.append(f)
    n = sum(len(io.read_scene_kpts(f / "scene_kpts.json")) for f in folders)
    return ["--composites", *map(str, folders), "--dr-fraction", "0.5", "--n-total", str(2 * n)]


def score(out: Path, scenes: dict, kp_file: Path, setting: dict) -> dict:
    res = {"setting": setting}
    for role in ("tune", "test"):
        res[role] = real_frames.evaluate(out, scenes[role], out / f"{role}_pnp.csv", keypoints_file=kp_file)
    io.write_json(out / "scores.json", res, overwrite=True)
    print(json.dumps(res, indent=1))
    return res


def cmd_noise(a) -> None:
    scenes, kp_file = scenes_of(a.work, a.surface)
    from helpers.pose.add_scores import model_points, scene_scores, summarize_scores
    from helpers.pose.metrics import read_bop_results

    data = real_frames.LMO
    pts = model_points(io.read_mesh(data / "models" / f"obj_{real_frames.OBJ_ID:06d}.ply"))
    diameter = io.read_models_info(data / "models" / "models_info.json")[real_frames.OBJ_ID]["diameter"]
    out, rows = a.work / "study" / f"noise_{a.surface or 'semantic'}", {}
    for px in NOISE_PX:
        rates = []
        for seed in range(a.seeds):
            csv = out / f"pnp_{px}px_seed{seed}.csv"
            pipeline.estimate([str(scenes["test"]), "--gt-keypoints-noise", str(px), "--keypoints", str(kp_file),
                               "--obj-id", str(real_frames.OBJ_ID), "--method", "pnp", "--seed", str(seed),
                               "--out", str(csv), "--overwrite"])
            s = summarize_scores(scene_scores(read_bop_results(csv), io.BopScene(scenes["test"]), pts,
                                              obj_id=real_frames.OBJ_ID), diameter)
            rates.append(s["add_rate"])
        rows[px] = float(np.mean(rates))
    io.write_json(out / "add_by_noise.json", rows, overwrite=True)
    print(f"keypoints {kp_file.name}: ADD-0.1d of PnP from exact keypoints + noise ({a.seeds} seeds): " +
          ", ".join(f"{px:g} px {100 * r:.0f} %" for px, r in rows.items()))


MIN_CONF = (0.0, 0.1, 0.2, 0.3, 0.5)
RANSAC_PX = (4.0, 6.0, 8.0, 12.0)


def cmd_pnp(a) -> None:
    out = a.work / "study" / a.name
    setting = json.loads((out / "scores.json").read_text())["setting"]
    scenes, kp_file = scenes_of(a.work, setting["surface"])
    tried = {}
    for c in MIN_CONF:
        for px in RANSAC_PX:
            args = ("--min-conf", str(c), "--ransac-px", str(px))
            s = real_frames.evaluate(out, scenes["tune"], out / "pnp_sweep.csv", keypoints_file=kp_file, pnp_args=args)
            tried[(c, px)] = s
            print(f"min-conf {c} ransac {px} px: tuning ADD-0.1d {100 * s['add']:.1f} %, "
                  f"median t {s['median_t_cm']:.1f} cm")
    c, px = max(tried, key=lambda k: (tried[k]["add"], -tried[k]["median_t_cm"], k == (0.0, 6.0)))
    args = ("--min-conf", str(c), "--ransac-px", str(px))
    test = real_frames.evaluate(out, scenes["test"], out / "test_pnp_chosen.csv", keypoints_file=kp_file, pnp_args=args)
    res = {"chosen": {"min_conf": c, "ransac_px": px}, "tune": tried[(c, px)], "test": test,
           "sweep": {f"{k[0]}_{k[1]}": v["add"] for k, v in tried.items()}}
    io.write_json(out / "pnp_scores.json", res, overwrite=True)
    print(f"chosen on tuning: --min-conf {c} --ransac-px {px}; test ADD-0.1d {100 * test['add']:.1f} % "
          f"(default settings: {100 * json.loads((out / 'scores.json').read_text())['test']['add']:.1f} %)")


def named(sources) -> str:
    """A variant's other training sources as the table names them (one folder, or a list of them)."""
    return sources if isinstance(sources, str) else " + ".join(map(str, sources))


#: leave-one-arrangement-out folds: the labelled dev arrangements (never the test one) with at least this many
#: labelled frames are held out in turn; the smaller ones always train
FOLD_MIN_FRAMES = 9


def fold_arrangements(work: Path) -> tuple[list[list[int]], list[list[int]]]:
    """(the arrangements held out in turn, every labelled non-test arrangement) of ``work/plan.json``."""
    plan = json.loads((work / "plan.json").read_text())
    test = plan["roles"]["test"]
    labelled = [r["frames"] for r in plan["labelled"] if r["frames"] != test]
    return [r["frames"] for r in plan["labelled"] if r["frames"] != test and r["n_labelled"] >= FOLD_MIN_FRAMES], \
        labelled


def true_box_scores(checkpoint: Path, scene: Path, kp_file: Path) -> dict:
    """The keypoint network alone on a held-out arrangement's click labels ``scene``: cropping at the labelled box,
    the error of every keypoint (hidden ones included) and ADD-0.1d of PnP-RANSAC from them (default settings), and
    of the PnP pose refined on the keypoints it leaves unhidden (``add_visible_pnp``: estimate
    --visible-only)."""
    from helpers.networks.checkpoint import load_models
    from helpers.networks.data import read_labelled_frames
    from helpers.networks.inference import predict_frame_refined
    from helpers.pose.add_scores import add_error, model_points
    from helpers.pose.estimate import estimate_pose
    from helpers.pose.visible_pnp import as_ray_caster

    data = real_frames.LMO
    kp = io.read_keypoints(kp_file, obj_id=real_frames.OBJ_ID)
    mesh = io.read_mesh(data / "models" / f"obj_{real_frames.OBJ_ID:06d}.ply")
    pts, caster = model_points(mesh), as_ray_caster(mesh)
    diameter = io.read_models_info(data / "models" / "models_info.json")[real_frames.OBJ_ID]["diameter"]  # m
    det, net = load_models(checkpoint)
    bop = io.BopScene(scene)
    errs, ok, ok_visible = [], [], []
    for it in read_labelled_frames([scene], obj_id=real_frames.OBJ_ID):
        pred = predict_frame_refined(io.read_image(it.rgb_path), det, net, bbox=it.bbox)["keypoints"]
        errs.append(np.linalg.norm(pred[:, :2] - it.keypoints[:, :2], axis=1))
        cam = bop.cameras[it.frame_id]
        T_gt = next(g.T_cam_obj for g in bop.gt[it.frame_id] if g.obj_id == real_frames.OBJ_ID)
        for hits, visible in ((ok, None), (ok_visible, caster)):
            res = estimate_pose(pred[:, :2], cam.K, kp.points, "pnp", dist=cam.dist, conf=pred[:, 2], seed=it.frame_id,
                                visible=visible)
            hits.append(res.ok and add_error(res.T_cam_obj, T_gt, pts) < 0.1 * diameter)
    e = np.concatenate(errs)
    return {"n_frames": len(ok), "add": float(np.mean(ok)), "add_visible_pnp": float(np.mean(ok_visible)),
            "pck10_all": float(np.mean(e <= 10)),
            "median_px_all": float(np.median(e)), "errors_px": [round(float(x), 2) for x in e]}


def cmd_folds(a) -> None:
    """Leave one arrangement out: train the keypoint variant on every other labelled dev arrangement (plus half
    composites of those frames, and any --renders), score it at the true box on the one left out."""
    from helpers.compositing.cli import main as composite

    scenes, kp_file = scenes_of(a.work, a.surface)
    held, labelled = fold_arrangements(a.work)
    # unused at the true box, but load_models wants a detector beside the keypoint network: the study's, or the
    # shipped held-out one
    study_det = a.work / "study" / "det_eff_comp"
    det = detector_network_file(study_det if study_det.is_dir() else real_frames.SHIPPED_HELD_OUT)
    mesh = real_frames.LMO / "models" / f"obj_{real_frames.OBJ_ID:06d}.ply"
    results = {}
    for r in held:
        tag = f"{r[0]}-{r[1]}"
        scores_file = a.work / "study" / a.name / f"fold_{tag}" / "fold_scores.json"
        if a.only and tag not in a.only:  # another process trains it: take its scores when they are there
            if scores_file.is_file():
                results[tag] = json.loads(scores_file.read_text())
            continue
        fold = a.work / "folds" / f"{a.surface or 'semantic'}_{tag}"
        keep = [x for x in labelled if x != r]
        train_scene, held_scene = fold / "train", fold / "held"
        if not (held_scene / "scene_kpts.json").is_file():  # made once, shared by every variant's folds
            real_frames.subset_scene(scenes["all"], train_scene, real_frames._in(keep))
            real_frames.subset_scene(scenes["all"], held_scene, real_frames._in([r]))
        comps = fold / ("composites_lookalikes" if a.lookalikes else "composites")
        if a.composites and not (comps / "scene_kpts.json").is_file():  # composites of this fold's frames only
            composite([str(train_scene), "--backgrounds", "skimage", "--n", "600", "--seed", "0", "--out", str(comps),
                       "--mesh", str(mesh), "--overwrite", *(["--lookalikes"] if a.lookalikes else [])])
        out = a.work / "study" / a.name / f"fold_{tag}"
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy2(det, out / det.name)
        argv = ["--kind", a.net, "--train", str(train_scene), "--obj-id", str(real_frames.OBJ_ID), "--keypoints",
                str(kp_file), "--steps", str(a.steps), "--batch-size", "16", "--threads", "1", "--seed", str(a.seed),
                "--out", str(out), "--overwrite", *(["--in-size", str(a.in_size)] if a.in_size else [])]
        sources = ([str(comps.relative_to(a.work))] if a.composites else []) + list(a.renders or [])
        argv += other_sources(a.work, sources) if sources else []
        if a.steps:
            train(argv)
        results[tag] = true_box_scores(out, held_scene, kp_file)
        io.write_json(scores_file, results[tag], overwrite=True)
        print(tag, results[tag])
    missing = [f"{r[0]}-{r[1]}" for r in held if f"{r[0]}-{r[1]}" not in results]
    if missing:
        print(f"folds {missing} have no scores yet: run them (--only) before pooling")
        return
    errors = np.concatenate([v["errors_px"] for v in results.values()])  # every keypoint of every held-out frame
    frames = [v["n_frames"] for v in results.values()]
    pooled = {"add": float(np.average([v["add"] for v in results.values()], weights=frames)),
              "add_visible_pnp": float(np.average([v.get("add_visible_pnp", np.nan) for v in results.values()],
                                                  weights=frames)),
              "pck10_all": float(np.mean(errors <= 10)), "median_px_all": float(np.median(errors))}
    steps = a.steps
    if not steps:  # --steps 0 scores the folds' networks again: their curves say how long they trained
        curves = a.work / "study" / a.name / f"fold_{next(iter(results))}" / f"{a.net}_curves.csv"
        steps = int(list(csv.DictReader(curves.open()))[-1]["step"]) if curves.is_file() else 0
    res = {"setting": {"net": a.net, "surface": a.surface, "steps": steps, "composites": a.composites,
                       "lookalikes": a.lookalikes, "renders": a.renders, "seed": a.seed,
                       "in_size": a.in_size or 128}, "folds": results, "pooled": pooled}
    io.write_json(a.work / "study" / a.name / "folds.json", res, overwrite=True)
    print(json.dumps(res, indent=1))


def cmd_table(a) -> None:
    found = sorted((a.work / "study").glob("*/scores.json"))
    if not found:
        print(f"no scores under {a.work / 'study'}")
        return
    runs = {p.parent.name: json.loads(p.read_text()) for p in found}
    kp_runs = {n: r for n, r in runs.items() if "detector" not in r["setting"]}
    det_runs = {n: r for n, r in runs.items() if "detector" in r["setting"]}
    best = max(kp_runs, key=lambda n: (runs[n]["tune"]["add"], runs[n]["tune"]["pck10_all"]))
    print("| variant | net | keypoints | steps | train s | tuning ADD / PCK@10 all / median all px | test ADD-0.1d | "
          "test PCK@10px all | test median px all | test PCK@10 visible | test IoU>=0.5 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, r in kp_runs.items():
        s, t, u = r["setting"], r["test"], r["tune"]
        kp = f"surface {s['surface']}" if s["surface"] else "semantic 11"
        net = s["net"] + ("" if s["net"] == "hourglass" or s["pretrained"] else " (random init)")
        net += f" + {named(s['composites'])}" if s.get("composites") else ""
        tuning = f"{100 * u['add']:.1f} / {100 * u['pck10_all']:.1f} / {u['median_px_all']:.1f}"
        print(f"| {name}{' (chosen)' if name == best else ''} | {net} | {kp} | {s['steps']} | {s['train_s']} | "
              f"{tuning} | {100 * t['add']:.1f} | {100 * t['pck10_all']:.1f} | {t['median_px_all']:.1f} | "
              f"{100 * t['pck10']:.1f} | {100 * t['iou50']:.1f} |")
    folds = {p.parent.name: json.loads(p.read_text()) for p in sorted((a.work / "study").glob("*/folds.json"))}
    if folds:  # leave one arrangement out, at the labelled box: chosen by pooled PCK@10px, then ADD-0.1d
        best = max(folds, key=lambda n: (folds[n]["pooled"]["pck10_all"], folds[n]["pooled"]["add"]))
        tags = list(next(iter(folds.values()))["folds"])
        print("\n| folds variant | other half | " + " | ".join(f"{t}: ADD / PCK@10 all / median px" for t in tags) +
              " | pooled ADD / PCK@10 all / median px |")
        print("|---|---|" + "---|" * (len(tags) + 1))
        for name, r in folds.items():
            cells = [f"{100 * f['add']:.1f} / {100 * f['pck10_all']:.1f} / {f['median_px_all']:.1f}"
                     for f in (r["folds"][t] for t in tags)]
            p = r["pooled"]
            comp = "look-alike composites" if r["setting"].get("lookalikes") else "composites"
            other = " + ".join(([comp] if r["setting"]["composites"] else []) + (r["setting"]["renders"] or []))
            print(f"| {name}{' (chosen)' if name == best else ''} | {other or 'none'} | " + " | ".join(cells) +
                  f" | {100 * p['add']:.1f} / {100 * p['pck10_all']:.1f} / {p['median_px_all']:.1f} |")
    if not det_runs:
        return
    # detectors: chosen by the tuning arrangement's IoU >= 0.5 rate, then ADD-0.1d, then PCK@10px
    best = max(det_runs, key=lambda n: (runs[n]["tune"]["iou50"], runs[n]["tune"]["add"], runs[n]["tune"]["pck10_all"]))
    print("\n| detector variant | detector | data | steps | train s | keypoints of | "
          "tuning IoU>=0.5 / ADD / PCK@10 all | "
          "test IoU>=0.5 | test ADD-0.1d | test PCK@10px all | test median px all |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, r in det_runs.items():
        s, t, u = r["setting"], r["test"], r["tune"]
        data = f"real + {named(s['detector_composites'])}, half real" if s["detector_composites"] else "real"
        tuning = f"{100 * u['iou50']:.1f} / {100 * u['add']:.1f} / {100 * u['pck10_all']:.1f}"
        print(f"| {name}{' (chosen)' if name == best else ''} | {s['detector']} | {data} | {s['detector_steps']} | "
              f"{s['detector_train_s']} | {s['keypoints_from']} | {tuning} | {100 * t['iou50']:.1f} | "
              f"{100 * t['add']:.1f} | {100 * t['pck10_all']:.1f} | {t['median_px_all']:.1f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, default=WORK)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("name")
    t.add_argument("--net", choices=["hourglass", "efficientnet"], default="efficientnet")
    t.add_argument("--surface", type=int, help="N surface keypoints (default: LM-O's 11 semantic ones)")
    t.add_argument("--steps", type=int, default=1000, help="0: score the networks already in the folder")
    t.add_argument("--no-pretrained", action="store_true")
    t.add_argument("--in-size", type=int)
    t.add_argument("--detector-from", default="det_shipped", help="the detector variant to score beside")
    t.add_argument("--composites", nargs="+", help="folders of --work with composites of the same keypoints "
                   "(e.g. composites_surface32) or renders of them (python -m helpers renders --out): half of the "
                   "training set")
    n = sub.add_parser("noise")
    n.add_argument("--surface", type=int)
    n.add_argument("--seeds", type=int, default=3)
    q = sub.add_parser("pnp")
    q.add_argument("name")
    d = sub.add_parser("detector")
    d.add_argument("name")
    d.add_argument("--net", choices=["detector", "efficientnet_detector"], default="efficientnet_detector")
    d.add_argument("--composites", nargs="*", help="half of the training set from composites: those of the "
                   "real-frames command (no value), or these folders of --work (e.g. composites_lookalike, made by "
                   "python -m helpers composite ... --lookalikes, or renders)")
    d.add_argument("--steps", type=int, default=1000, help="0: score the detector already in the folder")
    d.add_argument("--no-pretrained", action="store_true")
    d.add_argument("--keypoints-from", default="eff32", help="the variant whose keypoint network goes beside it")
    d.add_argument("--seed", type=int, default=0, help="the training's seed (batches, augmentation, head init)")
    f = sub.add_parser("folds")
    f.add_argument("name")
    f.add_argument("--net", choices=["hourglass", "efficientnet"], default="efficientnet")
    f.add_argument("--surface", type=int)
    f.add_argument("--steps", type=int, default=1000, help="0: score the networks already in the folders")
    f.add_argument("--composites", action="store_true", help="half of the training set from 600 composites of the "
                   "fold's training frames (with --renders)")
    f.add_argument("--lookalikes", action="store_true", help="with --composites: look-alike composites (`composite "
                   "--lookalikes`: pieces of the object's own pixels beside it)")
    f.add_argument("--only", nargs="+", help="train and score only these folds (e.g. 3-96), to run folds in "
                   "parallel processes; the others' scores are pooled when present")
    f.add_argument("--in-size", type=int, help="the keypoint network's square crop side, px (default 128)")
    f.add_argument("--seed", type=int, default=0, help="the training's seed (batches, augmentation, head init)")
    f.add_argument("--renders", nargs="+", help="folders of --work with renders of the same keypoints: half of the "
                   "training set (with the composites)")
    sub.add_parser("table")
    a = ap.parse_args(argv)
    if a.cmd == "detector" and a.composites == []:
        a.composites = ["composites"]
    if not (real_frames.LMO / "scene_gt.json").is_file():
        print(f"skipped: the real frames {real_frames.LMO} are absent")
        return 0
    if not (a.work / "plan.json").is_file():
        raise FileNotFoundError(f"{a.work / 'plan.json'} does not exist: run python -m helpers real --out {a.work} "
                                "--mixes none first")
    {"train": cmd_train, "noise": cmd_noise, "pnp": cmd_pnp, "detector": cmd_detector, "folds": cmd_folds,
     "table": cmd_table}[a.cmd](a)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
