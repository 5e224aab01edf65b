"""The main job: the whole pipeline, stage by stage, on the samples or on your own data, with a report.

``python -m helpers demo`` (what ``make demo`` runs) calibrates, recovers the marker poses, labels every frame
from the committed clicks, composites, loads the shipped networks (or trains them with ``--train``), estimates
poses on the validation videos with PnP and with Horn, and evaluates them. Every intermediate file is written
in the workbook's formats under ``--out`` (default ``results/``), with ``report.md`` and the figures beside them.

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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .core import config, geometry, io

__all__ = ["StageInputError", "DemoConfig", "run_demo", "main"]

OUT_MARKER = ".workbook_demo"
PAPER_TABLES = {
    "mean": {"BG1": (0.03, (-2.275, -3.266, 0.944)), "BG2": (0.027, (-3.357, 9.561, 1.53))},
    "peak": {"BG1": (0.036, (8.723, 10.364, 5.206)), "BG2": (0.033, (7.084, 11.057, 3.437))},
}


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
    clicks: list[Path] = field(default_factory=list)
    mesh: Path | None = None
    keypoints: Path | None = None
    validation: list[Path] = field(default_factory=list)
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


def _prepare_out(out: Path) -> None:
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


class _Timer:
    def __init__(self):
        self.rows: list[tuple[str, float, str]] = []

    def stage(self, name: str):
        timer = self

        class _Ctx:
            def __enter__(self):
                self.t0 = time.perf_counter()
                print(f"[{name}] ...", flush=True)
                self.note = ""
                return self

            def __exit__(self, exc_type, exc, tb):
                dt = time.perf_counter() - self.t0
                status = "failed" if exc_type else "done"
                timer.rows.append((name, dt, self.note if not exc_type else f"{status}: {exc}"))
                print(f"[{name}] {status} in {dt:.1f} s {self.note}", flush=True)
                return False

        return _Ctx()


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


# --------------------------------------------------------------------------- the stages


def _defaults(cfg: DemoConfig) -> DemoConfig:
    gen = config.GENERATED
    models = config.DATA_SAMPLES / "models"
    if cfg.samples:
        cfg.calibration = cfg.calibration or gen / "calibration"
        cfg.videos = cfg.videos or [gen / n for n in ("train_a", "train_b", "train_c")]
        cfg.clicks = cfg.clicks or [config.DATA_SAMPLES / "clicks" / f"{Path(v).name}.json" for v in cfg.videos]
        cfg.validation = cfg.validation or [gen / "val_bg1", gen / "val_bg2"]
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
    for video, clicks in zip(cfg.videos, cfg.clicks):
        poses = _require("label", out / "poses" / Path(video).name / "scene_camera.json",
                         "python -m helpers marker-poses SCENE --intrinsics intrinsics.yml --out DIR")
        clicks = _require("label", clicks, "the notebook 03 click tool (or write the click file by hand)")
        dst = _fresh(out / "labels" / Path(video).name)
        _run_cli("label", [poses.parent, "--clicks", clicks, "--keypoints", cfg.keypoints, "--mesh", cfg.mesh,
                           "--out", dst])
        summary[Path(video).name] = _label_errors(Path(video), dst) if cfg.samples else {}
    return summary


def _label_errors(video: Path, labels: Path) -> dict:
    """Label error against the twin's exact labels: px over every frame and keypoint, and T_marker_obj."""
    gt_k = io.read_scene_kpts(video / "scene_kpts.json")
    est_k = io.read_scene_kpts(labels / "scene_kpts.json")
    errs = []
    for fid, rows in est_k.items():
        if fid in gt_k:
            errs.append(np.linalg.norm(rows[0]["keypoints"][:, :2] - gt_k[fid][0]["keypoints"][:, :2], axis=1))
    e = np.concatenate(errs) if errs else np.zeros(0)
    row = {"frames": len(errs), "median_px": _pct(e, 50), "p95_px": _pct(e, 95), "max_px": float(e.max(initial=0))}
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
    ck = _require("networks", Path(cfg.checkpoints) / "hourglass.pt", "make checkpoints (or python -m helpers demo "
                  "--train)")
    _require("networks", Path(cfg.checkpoints) / "detector.pt", "make checkpoints")
    return {"checkpoints": str(ck.parent)}


#: the estimate files of each validation video (suffix of estimates_<video>_<suffix>.csv) and their table rows
ESTIMATES = {"pnp": "PNP", "horn": "HORN", "icp_pnp": "PNP+ICP", "icp_horn": "HORN+ICP",
             "color_pnp": "PNP+ICP+COL", "color_horn": "HORN+ICP+COL"}


def stage_estimate(cfg: DemoConfig, out: Path) -> dict:
    summary = {}
    for val in cfg.validation:
        val = _require("estimate", val, "python -m helpers samples (or a validation video with depth)")
        # the networks run once per video; their keypoints then feed PnP and Horn, without and with ICP, and with
        # ICP + the color turn about the long axis (+ ICP again)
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


def stage_evaluate(cfg: DemoConfig, out: Path) -> dict:
    from .pose import metrics

    mesh = io.read_mesh(cfg.mesh)
    points = metrics.model_points(mesh)
    diameter = metrics.model_diameter(points)
    summaries = {}
    for val in cfg.validation:
        scene = io.BopScene(val)
        if scene.gt is None:
            continue
        for method, label in ESTIMATES.items():
            csv = _require("evaluate", out / f"estimates_{Path(val).name}_{method}.csv", "python -m helpers estimate")
            errors = metrics.evaluate_scene(metrics.read_bop_results(csv), scene, points)
            name = "BG1" if "bg1" in Path(val).name.lower() else "BG2" if "bg2" in Path(val).name.lower() \
                else Path(val).name
            summaries[f"{name} {label}"] = metrics.summarize(errors, diameter)
    return {"summaries": summaries, "tables": metrics.format_tables(summaries)}


STAGES = [
    ("calibrate", stage_calibrate),
    ("marker-poses", stage_marker_poses),
    ("label", stage_label),
    ("composite", stage_composite),
    ("networks", stage_networks),
    ("estimate", stage_estimate),
    ("evaluate", stage_evaluate),
]


# --------------------------------------------------------------------------- report


def _md_table(header: list[str], rows: list[list]) -> str:
    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def write_report(out: Path, results: dict, timings: list, figures: list[tuple[str, str]]) -> Path:
    """Write ``out/report.md``: stage timings, per-stage figures and the measured tables."""
    lines = ["# Pose-estimation workbook: demo report", "",
             f"Mode: {'quick' if config.QUICK else 'full'}. Every number below was measured by this run.", "",
             "## Stage timings", "", _md_table(["stage", "seconds", "note"], [[n, round(t, 1), s] for n, t, s in
                                                                               timings]), ""]
    if "calibrate" in results:
        c = results["calibrate"]
        lines += ["## Calibration", "", _md_table(list(c), [list(c.values())]), ""]
    if "marker-poses" in results:
        rows = [[k, *v.values()] for k, v in results["marker-poses"].items()]
        header = ["video", *next(iter(results["marker-poses"].values())).keys()]
        lines += ["## Marker poses against ground truth", "", _md_table(header, rows), ""]
    if results.get("label"):
        rows = [[k, *v.values()] for k, v in results["label"].items() if v]
        if rows:
            header = ["video", *next(v for v in results["label"].values() if v).keys()]
            lines += ["## Label error (all frames, all 20 keypoints, against the twin's exact labels)", "",
                      _md_table(header, rows), ""]
    if "evaluate" in results:
        lines += ["## Tables I and II: pose error on the validation videos, beside the paper's", "", "```",
                  results["evaluate"]["tables"], "```", ""]
    for title, rel in figures:
        lines += [f"### {title}", "", f"![{title}]({rel})", ""]
    missing = [n for n, _ in STAGES if n not in results]
    if missing:
        lines += ["## Stages not run", "", ", ".join(missing), ""]
    return io.atomic_write_text(out / "report.md", "\n".join(lines), overwrite=True)


def make_figures(cfg: DemoConfig, out: Path, results: dict) -> list[tuple[str, str]]:
    """One figure per stage that ran, drawn from the files on disk; returns (title, relative path) pairs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import viz

    figs = []
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)

    def save(fig, name, title):
        path = fig_dir / f"{name}.png"
        fig.savefig(path, dpi=90, bbox_inches="tight")
        plt.close(fig)
        figs.append((title, f"figures/{name}.png"))

    intr_path = out / "intrinsics.yml"
    if "calibrate" in results and intr_path.is_file():
        intr = io.read_intrinsics(intr_path)
        errs = np.asarray(intr.extra.get("per_view_reprojection_errors", []), float).reshape(-1)
        if errs.size:
            fig, ax = plt.subplots(figsize=(6, 2.6))
            ax.bar(np.arange(errs.size), errs)
            ax.axhline(intr.rms or 0, color="k", ls="--", label=f"overall RMS {intr.rms:.3f} px")
            ax.set_xlabel("calibration view")
            ax.set_ylabel("RMS reprojection error (px)")
            ax.legend()
            save(fig, "01_calibration", "Calibration: per-view reprojection error")
    if "marker-poses" in results and cfg.videos:
        video = Path(cfg.videos[0])
        cams = io.read_scene_camera(out / "poses" / video.name / "scene_camera.json")
        fig = plt.figure(figsize=(5, 4))
        ax = fig.add_subplot(projection="3d")
        c = np.array([geometry.invert_T(cam.T_cam_marker)[:3, 3] for cam in cams.values() if cam.T_cam_marker
                      is not None])
        if len(c):
            ax.plot(c[:, 0], c[:, 1], c[:, 2], ".-")
        ax.set_title(f"camera centres in the marker frame ({video.name})")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        save(fig, "02_trajectory", "Marker poses: the camera trajectory")
    if "label" in results and cfg.videos:
        scene = io.BopScene(out / "labels" / Path(cfg.videos[0]).name)
        fids = scene.frame_ids[:: max(1, len(scene.frame_ids) // 4)][:4]
        fig, axes = viz.image_grid([scene.rgb(f) for f in fids], [f"frame {f}" for f in fids], cols=4)
        for ax, f in zip(axes, fids):
            k = scene.kpts[f][0]["keypoints"]
            viz.draw_keypoints(ax, k[:, :2], visible=k[:, 2], size=12)
            viz.draw_bbox(ax, scene.gt_info[f][0]["bbox_obj"])
        save(fig, "03_labels", "Labels propagated from the clicks (keypoints and boxes)")
    if "composite" in results and (out / "composites" / "scene_kpts.json").is_file():
        scene = io.BopScene(out / "composites")
        fids = scene.frame_ids[:4]
        fig, axes = viz.image_grid([scene.rgb(f) for f in fids], [f"composite {f}" for f in fids], cols=4)
        for ax, f in zip(axes, fids):
            k = scene.kpts[f][0]["keypoints"]
            viz.draw_keypoints(ax, k[:, :2], visible=k[:, 2], size=12)
        save(fig, "04_composites", "Domain randomization: composites with their labels")
    curves = [(Path(cfg.checkpoints) / f"{k}_curves.csv", k) for k in ("detector", "hourglass")]
    curves = [(p, k) for p, k in curves if p.is_file()]
    if curves:
        fig, axes = plt.subplots(1, len(curves), figsize=(5 * len(curves), 3), squeeze=False)
        for ax, (p, kind) in zip(axes[0], curves):
            data = np.genfromtxt(p, delimiter=",", names=True)
            ax.plot(data["step"], data["train_loss"], label="train loss")
            ax.plot(data["step"], data["val_loss"], label="validation loss")
            ax.set_yscale("log")
            ax.set_xlabel("step")
            ax.set_title(kind)
            ax.legend()
        save(fig, "05_training", "Networks: training and validation loss of the shipped checkpoints")
    if "estimate" in results and cfg.validation:
        from .pose import metrics

        val = io.BopScene(cfg.validation[0])
        shown = ("pnp", "horn", "icp_horn", "color_horn")
        rows = {m: {r["im_id"]: r for r in metrics.read_bop_results(out / f"estimates_{val.root.name}_{m}.csv")}
                for m in shown}
        fids = [f for f in val.frame_ids if f in rows["horn"] and val.gt and f in val.gt]
        if fids:
            f = fids[len(fids) // 2]
            mesh = io.read_mesh(cfg.mesh)
            cam = val.cameras[f]
            poses = {ESTIMATES[m]: rows[m][f]["T_cam_obj"] if f in rows[m] else None for m in shown}
            fig = viz.draw_pose_outlines(val.rgb(f), cam.K, mesh.vertices, poses, T_gt=val.gt[f][0].T_cam_obj,
                                         dist=cam.dist)
            fig.suptitle(f"{val.root.name} frame {f}: each estimate's model outline (dashed) over the truth's")
            save(fig, "06_poses", "Estimated poses: the model's outline per method, on a crop around the object")
    return figs


# --------------------------------------------------------------------------- entry points


def run_demo(cfg: DemoConfig) -> dict:
    """Run every stage in order; a missing stage input stops the run with a StageInputError."""
    cfg = _defaults(cfg)
    out = Path(cfg.out)
    _prepare_out(out)
    if cfg.samples:
        from .twin import ensure_samples

        ensure_samples()
    timer = _Timer()
    results: dict = {}
    try:
        from tqdm.auto import tqdm
    except ImportError:  # tqdm is a dependency; progress is optional all the same
        def tqdm(x, **_):
            return x

    for name, func in tqdm(STAGES, desc="demo", unit="stage"):
        with timer.stage(name) as st:
            results[name] = func(cfg, out)
            st.note = ""
    figures = make_figures(cfg, out, results)
    report = write_report(out, results, timer.rows, figures)
    io.write_json(out / "demo_summary.json", json.loads(json.dumps(
        {k: v for k, v in results.items() if k != "evaluate"}, default=str)), overwrite=True)
    print()
    if results.get("label"):
        print("Label error against the exact labels:")
        for k, v in results["label"].items():
            print(f"  {k}: " + ", ".join(f"{a} {b:.3g}" if isinstance(b, float) else f"{a} {b}" for a, b in v.items()))
    if "evaluate" in results:
        print(results["evaluate"]["tables"])
    print(f"\nreport: {report}")
    return results


def main(argv: list[str] | None = None) -> int:
    """``python -m helpers demo [--out DIR] [--train] [--calibration DIR --videos DIR... --clicks FILE... ...]``."""
    ap = argparse.ArgumentParser(prog="python -m helpers demo", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=config.RESULTS, help="output folder (default results/)")
    ap.add_argument("--train", action="store_true", help="train the networks instead of loading the shipped ones")
    ap.add_argument("--calibration", type=Path, help="folder of checkerboard images (your own data)")
    ap.add_argument("--videos", type=Path, nargs="+", default=[], help="capture videos (BOP scene folders)")
    ap.add_argument("--clicks", type=Path, nargs="+", default=[], help="one click file per video")
    ap.add_argument("--mesh", type=Path, help="object mesh, PLY/OBJ in mm")
    ap.add_argument("--keypoints", type=Path, help="3D keypoints file (JSON or MeshLab .pp), mm")
    ap.add_argument("--validation", type=Path, nargs="+", default=[], help="validation videos with depth")
    ap.add_argument("--checkpoints", type=Path, help="folder with detector.pt and hourglass.pt")
    ap.add_argument("--pattern", default="9x6", help="checkerboard inner corners, COLSxROWS (default 9x6)")
    ap.add_argument("--square-mm", type=float, default=25.0, help="checkerboard square side in mm (default 25)")
    ap.add_argument("--n-composites", type=int, default=0, help="number of composites (default 60 quick / 600)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    own = bool(a.calibration or a.videos or a.validation)
    if own and not (a.calibration and a.videos and a.clicks and a.mesh and a.keypoints):
        raise ValueError("your own data needs --calibration, --videos, --clicks, --mesh and --keypoints "
                         "(and --validation for the pose tables)")
    cfg = DemoConfig(out=a.out, calibration=a.calibration, videos=a.videos, clicks=a.clicks, mesh=a.mesh,
                     keypoints=a.keypoints, validation=a.validation, checkpoints=a.checkpoints, pattern=a.pattern,
                     square_mm=a.square_mm, train=a.train, n_composites=a.n_composites, seed=a.seed,
                     samples=not own)
    try:
        run_demo(cfg)
    except StageInputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0
