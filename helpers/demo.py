"""The main job: the whole pipeline, stage by stage, on the samples or on your own data, with a report.

``python -m helpers demo`` (what ``make demo`` runs) calibrates, recovers the marker poses, labels every frame
from the committed clicks, composites, loads the shipped networks (or trains them with ``--train``), estimates
poses with PnP and with Horn, and evaluates them: on the tuning videos (``--validation``: checkpoints and every
tuned setting were chosen on them) and, apart, on held-out test videos (``--test``: seeds and background textures
used for nothing else, so their figures say how the pipeline does on a scene it has never seen). Every
intermediate file is written in the workbook's formats under ``--out`` (default ``results/``), with ``report.md``
and the figures beside them.

This module orchestrates the stages through their command lines and files, so it imports the stage modules
only when a stage runs; it is the one module that is not meant to be copied on its own.
"""

from __future__ import annotations

import argparse
import importlib
import json
import shutil
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .core import config, geometry, io
from .report import make_figures, target_table, write_report

__all__ = ["StageInputError", "DemoConfig", "prepare_out", "run_demo", "main"]

OUT_MARKER = ".workbook_demo"


class StageInputError(FileNotFoundError):
    """A stage's input is missing: names the stage, the expected file and the command that makes it."""

    def __init__(self, stage: str, path: Path, command: str):
        super().__init__(f"stage '{stage}' needs {path}, which does not exist; make it with: {command}")
        self.stage, self.path, self.command = stage, Path(path), command


@dataclass
class DemoConfig:
    """Inputs of a demo run. Defaults are the samples in data_samples/ for the current mode."""

    out: Path = field(default_factory=lambda: config.RESULTS)
    calibration: Path | None = None
    videos: list[Path] = field(default_factory=list)
    clicks: list[Path] = field(default_factory=list)  # per video: a click file, or "a.json,b.json" per segment
    segments: list[str] = field(default_factory=list)  # per video: "-" (whole video) or "0-386,387-611"
    mesh: Path | None = None
    keypoints: Path | None = None
    validation: list[Path] = field(default_factory=list)
    test: list[Path] = field(default_factory=list)
    checkpoints: Path | None = None
    pattern: str = "9x6"
    square_mm: float = 25.0
    train: bool = False
    n_composites: int = 0
    seed: int = 0
    samples: bool = True


# --------------------------------------------------------------------------- helpers


def _require(stage: str, path: Path, command: str) -> Path:
    path = Path(path)
    if not path.exists():
        raise StageInputError(stage, path, command)
    return path


def _run_cli(step: str, args: list[str]) -> None:
    """Run ``python -m helpers <step> args`` in this process; a non-zero exit becomes a RuntimeError."""
    from .__main__ import COMMANDS

    module_name, func_name, _ = COMMANDS[step]
    module = importlib.import_module(module_name)
    args = [str(a) for a in args]
    rc = int(getattr(module, func_name)(args) or 0)
    if rc != 0:
        raise RuntimeError(f"stage '{step}' failed (exit {rc}): python -m helpers {step} {' '.join(args)}")


def prepare_out(out: Path) -> None:
    """``out`` must be empty, new, or a folder an earlier demo wrote (marked); user data is never touched."""
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not (out / OUT_MARKER).is_file():
        raise ValueError(f"--out {out} is not empty and was not written by the demo; choose another folder")
    out.mkdir(parents=True, exist_ok=True)
    (out / OUT_MARKER).write_text("written by python -m helpers demo; its contents are replaced on re-runs\n")


def _fresh(path: Path) -> Path:
    """Remove a demo-owned output (file or folder) inside the marked out folder, so a re-run starts clean."""
    path = Path(path)
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)
    return path


@contextmanager
def _timed(rows: list[tuple[str, float, str]], name: str):
    """Time one stage: appends (name, seconds, note) to ``rows`` and prints its start and end."""
    t0, status = time.perf_counter(), "done"
    print(f"[{name}] ...", flush=True)
    try:
        yield
    except BaseException as exc:
        status = f"failed: {exc}"
        raise
    finally:
        rows.append((name, time.perf_counter() - t0, "" if status == "done" else status))
        print(f"[{name}] {status} in {time.perf_counter() - t0:.1f} s", flush=True)


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


# --------------------------------------------------------------------------- the stages


def _defaults(cfg: DemoConfig) -> DemoConfig:
    gen, models = config.GENERATED, config.DATA_SAMPLES / "models"
    if cfg.samples:
        cfg.calibration = cfg.calibration or gen / "calibration"
        cfg.videos = cfg.videos or [gen / n for n in ("train_a", "train_b", "train_c")]
        cfg.clicks = cfg.clicks or [config.DATA_SAMPLES / "clicks" / f"{Path(v).name}.json" for v in cfg.videos]
        cfg.validation = cfg.validation or [gen / "val_bg1", gen / "val_bg2"]
        cfg.test = cfg.test or [gen / n for n in TEST_VIDEOS]
    cfg.mesh = cfg.mesh or models / "obj_000001.ply"
    cfg.keypoints = cfg.keypoints or models / "obj_000001_keypoints.json"
    cfg.checkpoints = cfg.checkpoints or config.DATA_SAMPLES / "checkpoints"
    if cfg.n_composites <= 0:
        cfg.n_composites = 60 if config.QUICK else 600
    if len(cfg.clicks) != len(cfg.videos):
        raise ValueError(f"give one --clicks file per --videos folder; got {len(cfg.clicks)} for {len(cfg.videos)}")
    return cfg


def stage_calibrate(cfg: DemoConfig, out: Path) -> dict:
    calib_dir = _require("calibrate", cfg.calibration, "python -m helpers samples (or film checkerboard images)")
    target = _fresh(out / "intrinsics.yml")
    _run_cli("calibrate", [calib_dir, "--pattern", cfg.pattern, "--square-mm", cfg.square_mm, "--fix-aspect",
                           "--out", target])
    intr = io.read_intrinsics(target)
    summary = {"rms_px": intr.rms, "fx": float(intr.K[0, 0]), "fy": float(intr.K[1, 1]),
               "cx": float(intr.K[0, 2]), "cy": float(intr.K[1, 2])}
    truth = Path(calib_dir) / "intrinsics_gt.yml"
    if truth.is_file():
        gt = io.read_intrinsics(truth)
        summary["fx_error_pct"] = float(100 * abs(intr.K[0, 0] / gt.K[0, 0] - 1))
        summary["cx_error_px"] = float(abs(intr.K[0, 2] - gt.K[0, 2]))
        summary["cy_error_px"] = float(abs(intr.K[1, 2] - gt.K[1, 2]))
    return summary


def stage_marker_poses(cfg: DemoConfig, out: Path) -> dict:
    intr = _require("marker-poses", out / "intrinsics.yml", "python -m helpers calibrate ...")
    summary = {}
    for video in cfg.videos:
        video = _require("marker-poses", video, "python -m helpers samples (or film a capture video)")
        dst = _fresh(out / "poses" / video.name)
        args = [video, "--intrinsics", intr, "--out", dst]
        if not (video / "marker.json").is_file():
            args += ["--pattern", cfg.pattern, "--square-mm", cfg.square_mm]
        _run_cli("marker-poses", args)
        est = io.read_scene_camera(dst / "scene_camera.json")
        row = {"frames": len(est), "with_pose": sum(c.T_cam_marker is not None for c in est.values())}
        gt_scene = io.read_scene_camera(video / "scene_camera.json")
        t_err, r_err = [], []
        for fid, cam in est.items():
            gt = gt_scene.get(fid)
            if cam.T_cam_marker is None or gt is None or gt.T_cam_marker is None or not cfg.samples:
                continue
            t_err.append(np.linalg.norm(cam.T_cam_marker[:3, 3] - gt.T_cam_marker[:3, 3]))
            r_err.append(geometry.rotation_error_deg(cam.T_cam_marker[:3, :3], gt.T_cam_marker[:3, :3]))
        if t_err:
            row.update(median_mm=1000 * float(np.median(t_err)), median_deg=float(np.median(r_err)),
                       max_mm=1000 * float(np.max(t_err)), max_deg=float(np.max(r_err)))
        summary[video.name] = row
    return summary


def stage_label(cfg: DemoConfig, out: Path) -> dict:
    summary = {}
    segments = cfg.segments or ["-"] * len(cfg.videos)
    for video, clicks, ranges in zip(cfg.videos, cfg.clicks, segments):
        poses = _require("label", out / "poses" / Path(video).name / "scene_camera.json",
                         "python -m helpers marker-poses SCENE --intrinsics intrinsics.yml --out DIR")
        click_files = [_require("label", Path(c), "the notebook 03 click tool (or write the click file by hand)")
                       for c in str(clicks).split(",")]
        dst = _fresh(out / "labels" / Path(video).name)
        args = [poses.parent, "--clicks", *click_files]
        if ranges != "-":  # one click file and one frame range per segment of the video
            args += ["--segments", *ranges.split(",")]
        _run_cli("label", [*args, "--keypoints", cfg.keypoints, "--mesh", cfg.mesh, "--out", dst])
        summary[Path(video).name] = _label_errors(Path(video), dst) if cfg.samples else {}
    return summary


def _label_errors(video: Path, labels: Path) -> dict:
    """Label error against the twin's exact labels: px over every frame and keypoint, and T_marker_obj."""
    from .labeling import label_errors

    err = label_errors(labels, video)
    e = err["px"].ravel()
    row = {"frames": len(err["frame_ids"]), "median_px": _pct(e, 50), "p95_px": _pct(e, 95),
           "max_px": float(e.max(initial=0))}
    twin_gt = video / "twin_gt.json"
    if twin_gt.is_file():
        T_true = np.asarray(json.loads(twin_gt.read_text())["T_marker_obj"], dtype=float)
        cams = io.read_scene_camera(labels / "scene_camera.json")
        gt = io.read_scene_gt(labels / "scene_gt.json")
        fid = next(f for f in gt if cams.get(f) is not None and cams[f].T_cam_marker is not None)
        T_est = geometry.invert_T(cams[fid].T_cam_marker) @ gt[fid][0].T_cam_obj
        row["pose_mm"] = 1000 * float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
        row["pose_deg"] = geometry.rotation_error_deg(T_est[:3, :3], T_true[:3, :3])
    return row


def stage_composite(cfg: DemoConfig, out: Path) -> dict:
    labelled = [out / "labels" / Path(v).name for v in cfg.videos]
    for p in labelled:
        _require("composite", p / "scene_kpts.json", "python -m helpers label SCENE --clicks ... --out DIR")
    dst = _fresh(out / "composites")
    _run_cli("composite", [*labelled, "--backgrounds", "skimage", "--n", cfg.n_composites, "--seed", cfg.seed,
                           "--out", dst])
    return {"composites": len(list((dst / "rgb").glob("*.png"))) if (dst / "rgb").is_dir() else 0}


def stage_networks(cfg: DemoConfig, out: Path) -> dict:
    if cfg.train:
        dst = _fresh(out / "checkpoints")
        labelled = [out / "labels" / Path(v).name for v in cfg.videos]
        _run_cli("train", ["--kind", "both", "--train", *labelled, "--composites", out / "composites",
                           "--val", *cfg.validation, "--out", dst])
        cfg.checkpoints = dst
    from .networks import detector_network_file, keypoint_network_file

    # the folder's one keypoint network and one detector: the paper's (hourglass.pt, detector.pt) or their
    # pretrained kinds (data_samples/checkpoints/pretrained)
    ck = _require("networks", keypoint_network_file(cfg.checkpoints), "make checkpoints (or python -m helpers demo "
                  "--train)")
    _require("networks", detector_network_file(cfg.checkpoints), "make checkpoints")
    return {"checkpoints": str(ck.parent)}


#: the held-out test videos of the samples: one per capture setting, never used for training or tuning
TEST_VIDEOS = ("test_flat", "test_side", "test_standing", "test_bg1", "test_bg2")
#: the estimate files of each validation video (suffix of estimates_<video>_<suffix>.csv) and their table rows
ESTIMATES = {"pnp": "PNP", "horn": "HORN", "icp_pnp": "PNP+ICP", "icp_horn": "HORN+ICP",
             "color_pnp": "PNP+ICP+COL", "color_horn": "HORN+ICP+COL"}


def stage_estimate(cfg: DemoConfig, out: Path, videos: list[Path] | None = None) -> dict:
    summary = {}
    for val in cfg.validation if videos is None else videos:
        val = _require("estimate", val, "python -m helpers samples (or a validation video with depth)")
        # the networks run once per video; their keypoints feed PnP and Horn, alone, +ICP, +ICP+the color turn
        predictions = _fresh(out / f"keypoints_{val.name}.json")
        _run_cli("predict", [val, "--checkpoint", cfg.checkpoints, "--out", predictions])
        for method in ESTIMATES:
            _fresh(out / f"estimates_{val.name}_{method}.csv")
        for suffix, extra in (("", []), ("_icp", ["--icp"]), ("_color", ["--icp", "--color"])):
            _run_cli("estimate", [val, "--keypoints-from", predictions, "--keypoints", cfg.keypoints,
                                  "--mesh", cfg.mesh, "--method", "both", *extra,
                                  "--out", out / f"estimates_{val.name}{suffix}.csv"])
        for method in ESTIMATES:
            summary[f"{val.name}/{method}"] = str(_require("estimate", out / f"estimates_{val.name}_{method}.csv",
                                                           "python -m helpers estimate ... --method both"))
    return summary


def long_axis_turn_deg(R_gt, R_est, axis) -> float:
    """|turn| (deg) about ``axis`` (3,) of the error rotation ``R_gt.T @ R_est`` (3, 3): the twist of its
    swing-twist decomposition, ``2 atan2(q_xyz . axis, q_w)`` of its quaternion, in [0, 180]."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R_gt).T @ np.asarray(R_est)).as_quat()
    return abs(float(np.degrees(2 * np.arctan2(np.dot([x, y, z], axis), w)) + 180) % 360 - 180)


def _evaluate_videos(cfg: DemoConfig, out: Path, videos: list[Path], paper_names: bool = False) -> dict:
    """Tables I/II of every estimate file of ``videos`` (rows "<video> <method>"; BG1 / BG2 for a video so named,
    with ``paper_names``), the shipped networks' PCK@5px per video (and pooled, ``"all"``), and per row the largest
    turn about the long axis (``pose.long_axis``, deg), the frames turned more than 20 deg and the frames with a
    pose."""
    from .networks.evaluation import evaluate_scene as keypoint_errors
    from .pose import add_scores, metrics
    from .pose.color_turn import long_axis

    points = add_scores.model_points(io.read_mesh(cfg.mesh))
    diameter, axis = add_scores.model_diameter(points), long_axis(points)
    summaries, turns, pck, errs = {}, {}, {}, []
    for val in videos:
        scene = io.BopScene(val)
        if scene.gt is None:
            continue
        video = scene.root.name
        kp = {f: rows[0] for f, rows in io.read_scene_kpts(out / f"keypoints_{video}.json").items()}
        errs.append(keypoint_errors(val, kp)["errors"])
        pck[video] = float(np.mean(errs[-1] <= 5.0))
        for method, label in ESTIMATES.items():
            rows = metrics.read_bop_results(_require("evaluate", out / f"estimates_{video}_{method}.csv",
                                                     "python -m helpers estimate"))
            name = next((k for k in ("BG1", "BG2") if paper_names and k.lower() in video.lower()), video) + f" {label}"
            summaries[name] = add_scores.summarize_scores(add_scores.scene_scores(rows, scene, points), diameter)
            # as metrics.scored_frames: per image the first of its best-scored rows (written last, so it stays)
            best = {r["im_id"]: r["T_cam_obj"] for r in sorted(rows, key=lambda r: -r["score"])[::-1]}
            a = np.array([long_axis_turn_deg(scene.gt[f][0].T_cam_obj[:3, :3], T[:3, :3], axis)
                          for f, T in best.items() if scene.gt.get(f)])
            turns[name] = {"max_deg": float(a.max(initial=0)), "n_over_20": int((a > 20).sum()), "n_frames": len(a)}
    pck["all"] = float(np.mean(np.concatenate(errs) <= 5.0)) if errs else float("nan")
    return {"summaries": summaries, "tables": add_scores.score_tables(summaries), "pck5": pck, "long_axis": turns}


def stage_evaluate(cfg: DemoConfig, out: Path) -> dict:
    return _evaluate_videos(cfg, out, cfg.validation, paper_names=True)


def stage_test(cfg: DemoConfig, out: Path) -> dict:
    """The held-out test videos: predicted, estimated and evaluated as the tuning videos; nothing is chosen here."""
    return {"estimate": stage_estimate(cfg, out, cfg.test), **_evaluate_videos(cfg, out, cfg.test)} \
        if cfg.test else {}


STAGES = [
    ("calibrate", stage_calibrate),
    ("marker-poses", stage_marker_poses),
    ("label", stage_label),
    ("composite", stage_composite),
    ("networks", stage_networks),
    ("estimate", stage_estimate),
    ("evaluate", stage_evaluate),
    ("test", stage_test),
]


# --------------------------------------------------------------------------- entry points


def run_demo(cfg: DemoConfig) -> dict:
    """Run every stage in order; a missing stage input stops the run with a StageInputError."""
    cfg = _defaults(cfg)
    out = Path(cfg.out)
    prepare_out(out)
    if cfg.samples:
        from .twin import ensure_samples

        ensure_samples()
    from tqdm.auto import tqdm

    results, timings = {}, []
    for name, func in tqdm(STAGES, desc="demo", unit="stage"):
        with _timed(timings, name):
            results[name] = func(cfg, out)
    figures = make_figures(cfg, out, results, ESTIMATES)
    report = write_report(out, results, timings, figures, [n for n, _ in STAGES])
    summary = {k: {a: b for a, b in v.items() if a != "tables"} for k, v in results.items()}  # figures, no tables
    io.write_json(out / "demo_summary.json", json.loads(json.dumps(summary, default=str)), overwrite=True)
    print()
    if results.get("label"):
        print("Label error against the exact labels:")
        for k, v in results["label"].items():
            print(f"  {k}: " + ", ".join(f"{a} {b:.3g}" if isinstance(b, float) else f"{a} {b}" for a, b in v.items()))
    if "evaluate" in results:
        print("Tuning videos:\n" + results["evaluate"]["tables"])
    if results.get("test"):
        print("\nHeld-out test videos:\n" + results["test"]["tables"])
        print(target_table(results["test"], results.get("evaluate")))
    print(f"\nreport: {report}")
    return results


def main(argv: list[str] | None = None) -> int:
    """``python -m helpers demo [--out DIR] [--train] [--calibration DIR --videos DIR... --clicks FILE... ...
    --validation DIR... --test DIR...]``."""
    ap = argparse.ArgumentParser(prog="python -m helpers demo", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=config.RESULTS, help="output folder (default results/)")
    ap.add_argument("--train", action="store_true", help="train the networks instead of loading the shipped ones")
    ap.add_argument("--calibration", type=Path, help="folder of checkerboard images (your own data)")
    ap.add_argument("--videos", type=Path, nargs="+", default=[], help="capture videos (BOP scene folders)")
    ap.add_argument("--clicks", nargs="+", default=[], help="per video: a click file, or one per segment "
                    "joined by commas (a.json,b.json)")
    ap.add_argument("--segments", nargs="+", default=[], help="per video: '-' (the whole video) or the segments' "
                    "frame ranges joined by commas (0-386,387-611), one per click file")
    ap.add_argument("--mesh", type=Path, help="object mesh, PLY/OBJ in mm")
    ap.add_argument("--keypoints", type=Path, help="3D keypoints file (JSON or MeshLab .pp), mm")
    ap.add_argument("--validation", type=Path, nargs="+", default=[], help="tuning videos with depth")
    ap.add_argument("--test", type=Path, nargs="+", default=[], help="held-out test videos with depth (reported "
                    "apart; nothing is chosen on them)")
    ap.add_argument("--checkpoints", type=Path, help="folder with a detector and a keypoint network: detector.pt "
                    "and hourglass.pt (the paper's, default data_samples/checkpoints) or their pretrained kinds "
                    "(data_samples/checkpoints/pretrained)")
    ap.add_argument("--pattern", default="9x6", help="checkerboard inner corners, COLSxROWS (default 9x6)")
    ap.add_argument("--square-mm", type=float, default=25.0, help="checkerboard square side in mm (default 25)")
    ap.add_argument("--n-composites", type=int, default=0, help="number of composites (default 60 quick / 600)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    own = bool(a.calibration or a.videos or a.validation or a.test)
    if own and not (a.calibration and a.videos and a.clicks and a.mesh and a.keypoints):
        raise ValueError("your own data needs --calibration, --videos, --clicks, --mesh and --keypoints "
                         "(and --validation for the pose tables)")
    if a.segments and len(a.segments) != len(a.videos):
        raise ValueError(f"give one --segments entry per --videos folder ('-' for a whole video); got "
                         f"{len(a.segments)} for {len(a.videos)}")
    try:
        run_demo(DemoConfig(**vars(a), samples=not own))
    except StageInputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0
