"""The demo's report: ``report.md`` with every stage's figures and tables, and one figure per stage.

Reads what ``helpers.demo`` measured (a dict per stage) and the files the stages wrote under the output folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .core import config, geometry, io

__all__ = ["TARGETS", "target_table", "write_report", "make_figures"]


def _md_table(header: list[str], rows: list[list]) -> str:
    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


#: the test videos' targets: m, deg, rate, deg (largest turn about the long axis), PCK points below the tuning's
TARGETS = {"method": "HORN+ICP+COL", "mean_t": 0.01, "mean_abs_rpy": 2.0, "add_rate": 0.98, "turn_deg": 20.0,
           "pck_points": 5.0}


def _keypoints_and_turns(res: dict) -> list[str]:
    """Report lines: PCK@5px of the shipped networks per video, the largest turn about the long axis per row."""
    pck = [[k, round(100 * v, 1)] for k, v in res["pck5"].items()]
    turns = [[k, *v.values()] for k, v in res["long_axis"].items()]
    return ["### Keypoints: PCK@5px of the shipped networks (all predicted keypoints of the labelled visible ones)",
            "", _md_table(["video", "PCK@5px (%)"], pck), "", "### Largest turn about the tool's long axis", "",
            _md_table(["video method", "max turn (deg)", "frames > 20 deg", "frames with a pose"], turns), ""]


def target_table(test: dict, tuning: dict | None) -> str:
    """Per test video: the shipped method's figures against :data:`TARGETS`, met or not, and PnP's beside them."""
    m, ref, f = TARGETS["method"], (tuning or {}).get("pck5", {}).get("all", float("nan")), lambda v: f"{v:.1f}"
    pooled = 100 * (test["pck5"]["all"] - ref) >= -TARGETS["pck_points"]
    rows = [["all (pooled)", f"{100 * test['pck5']['all']:.1f} (tuning {100 * ref:.1f})", *[""] * 4,
             "met" if pooled else "NOT met", *[""] * 3]]
    for video, pck in test["pck5"].items():
        if video == "all":
            continue
        s, p = test["summaries"][f"{video} {m}"], test["summaries"][f"{video} PNP"]
        turn, p_turn = test["long_axis"][f"{video} {m}"]["max_deg"], test["long_axis"][f"{video} PNP"]["max_deg"]
        met = (s["mean_t"] < TARGETS["mean_t"] and max(s["mean_abs_rpy"]) < TARGETS["mean_abs_rpy"]
               and s["add_rate"] >= TARGETS["add_rate"] and turn <= TARGETS["turn_deg"])
        rows.append([video, f(100 * pck), f"{100 * s['mean_t']:.2f}", " / ".join(f"{v:.2f}" for v in s["mean_abs_rpy"]),
                     f(100 * s["add_rate"]), f(turn), "met" if met else "NOT met", f"{100 * p['mean_t']:.2f}",
                     f(100 * p["add_rate"]), f(p_turn)])
    header = ["video", "PCK@5px (%)", f"{m} mean t (cm)", "mean abs R / P / Y (deg)", "ADD-0.1d (%)",
              "max long-axis turn (deg)", "targets", "PNP mean t (cm)", "PNP ADD-0.1d (%)", "PNP max turn (deg)"]
    return (f"Targets ({m}): mean position < 1 cm, every mean |RPY| < 2 deg, ADD-0.1d >= 98 %, no frame turned more "
            "than 20 deg about the long axis; pooled PCK@5px at most 5 points below the tuning videos'.\n\n"
            + _md_table(header, rows))


def write_report(out: Path, results: dict, timings: list, figures: list[tuple[str, str]], stages: list[str]) -> Path:
    """Write ``out/report.md``: stage timings, per-stage figures and the measured tables (``stages``: every stage
    name, so that those not run are listed)."""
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
        lines += ["## Tuning videos", "", "Checkpoints and every tuned setting (the color turn's included) were chosen "
                  "on these videos.", "", "### Tables I and II: pose error on the validation videos, beside the "
                  "paper's", "", "```", results["evaluate"]["tables"], "```", "", *_keypoints_and_turns(
                      results["evaluate"])]
    if results.get("test"):
        t = results["test"]
        lines += ["## Held-out test videos", "", "One video per capture setting, with seeds and table/surround "
                  "textures used for nothing else (never in training, compositing or tuning); nothing was chosen on "
                  "them.", "", "### Against the targets", "", target_table(t, results.get("evaluate")), "",
                  "### Tables I and II: pose error on the test videos", "", "```", t["tables"], "```", "",
                  *_keypoints_and_turns(t)]
    for title, rel in figures:
        lines += [f"### {title}", "", f"![{title}]({rel})", ""]
    if [n for n in stages if n not in results]:
        lines += ["## Stages not run", "", ", ".join(n for n in stages if n not in results), ""]
    return io.atomic_write_text(out / "report.md", "\n".join(lines), overwrite=True)


def make_figures(cfg, out: Path, results: dict, estimates: dict[str, str]) -> list[tuple[str, str]]:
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
            ax.set(xlabel="calibration view", ylabel="RMS reprojection error (px)")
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
        ax.set(title=f"camera centres in the marker frame ({video.name})", xlabel="x (m)", ylabel="y (m)",
               zlabel="z (m)")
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
            ax.set(yscale="log", xlabel="step", title=kind)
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
            poses = {estimates[m]: rows[m][f]["T_cam_obj"] if f in rows[m] else None for m in shown}
            fig = viz.draw_pose_outlines(val.rgb(f), cam.K, mesh.vertices, poses, T_gt=val.gt[f][0].T_cam_obj,
                                         dist=cam.dist)
            title = f"Estimated poses, {val.root.name} frame {f}: each estimate's model outline (dashed) over the truth"
            save(fig, "06_poses", title)
    return figs
