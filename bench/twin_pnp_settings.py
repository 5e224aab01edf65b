"""PnP's settings for a twin pair, chosen on the tuning videos and reported on the test videos.

    python bench/twin_pnp_settings.py --tuning DIR --test DIR [--out FILE]

``DIR``: the ``--out`` folders of ``bench/twin_generalisation.py --set tuning`` and of its test run for one pair of
networks (``videos/<name>`` and the predictions in ``scores/<name>/keypoints.json``; nothing is predicted again).
Each setting of ``--min-conf`` (keypoints the network is less sure of are left out) x
``--ransac-px`` (RANSAC's inlier threshold) runs ``python -m helpers estimate --method pnp`` on every tuning video.
The highest pooled ADD-0.1d wins; ties go to the smaller median translation error, then to the defaults (0, 6 px).
Then the test videos are scored with the defaults and with the chosen setting: the test videos choose nothing.

Writes ``<out>`` (default ``<test>/pnp_settings.json``) and prints a table of the sweep.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from helpers import pipeline
from helpers.core import io
from helpers.core.config import DATA_SAMPLES
from helpers.pose import add_scores, metrics

MODELS = DATA_SAMPLES / "models"
MIN_CONF = (0.0, 0.3, 0.5, 0.6, 0.7, 0.75, 0.8)
RANSAC_PX = (2.0, 3.0, 4.0, 6.0, 8.0, 12.0)
DEFAULT = (0.0, 6.0)


def scored_videos(folder: Path, stem: str) -> tuple[str, list[str]]:
    """The checkpoints and video names of a twin_generalisation run in ``folder`` (its ``<stem>.json``)."""
    path = folder / f"{stem}.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run bench/twin_generalisation.py --out {folder} first")
    run = json.loads(path.read_text())
    names = [n for n in run["videos"] if (folder / "scores" / n / "keypoints.json").is_file()]
    if len(names) != len(run["videos"]):
        raise FileNotFoundError(f"{folder}: predictions missing for "
                                f"{sorted(set(run['videos']) - set(names))}")
    return run["checkpoints"], names


def pnp_scores(folder: Path, names: list[str], min_conf: float, ransac_px: float, points, diameter) -> dict:
    """PnP with these settings on every video of ``folder``: pooled ADD-0.1d, the median translation error (m) and
    the frames without a pose."""
    scores = []
    for name in names:
        csv = folder / "scores" / name / "pnp_sweep.csv"
        pipeline.estimate([str(folder / "videos" / name), "--keypoints-from",
                           str(folder / "scores" / name / "keypoints.json"),
                           "--keypoints", str(MODELS / "obj_000001_keypoints.json"), "--method", "pnp",
                           "--min-conf", str(min_conf), "--ransac-px", str(ransac_px), "--out", str(csv),
                           "--overwrite"])
        scores += add_scores.scene_scores(metrics.read_bop_results(csv), io.BopScene(folder / "videos" / name),
                                          points)
    s = add_scores.summarize_scores(scores, diameter)
    return {"add": s["add_rate"], "median_t_m": s["median_t"], "n_failed": s["n_failed"], "n_frames": s["n_frames"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tuning", type=Path, required=True, help="twin_generalisation.py --set tuning --out folder")
    ap.add_argument("--test", type=Path, required=True, help="twin_generalisation.py --out folder, same pair")
    ap.add_argument("--out", type=Path, help="results JSON (default <test>/pnp_settings.json)")
    a = ap.parse_args(argv)
    ck_tune, tune = scored_videos(a.tuning, "twin_generalisation_tuning")
    ck_test, test = scored_videos(a.test, "twin_generalisation")
    if Path(ck_tune).resolve() != Path(ck_test).resolve():
        raise ValueError(f"the tuning run scored {ck_tune} but the test run {ck_test}: one pair for both")
    points = add_scores.model_points(io.read_mesh(MODELS / "obj_000001.ply"))
    diameter = add_scores.model_diameter(points)
    tried = {}
    for c in MIN_CONF:
        for px in RANSAC_PX:
            tried[(c, px)] = s = pnp_scores(a.tuning, tune, c, px, points, diameter)
            print(f"min-conf {c} ransac {px} px: tuning ADD-0.1d {100 * s['add']:.1f} %, median t "
                  f"{1000 * s['median_t_m']:.1f} mm, {s['n_failed']} frames without a pose", flush=True)
    chosen = max(tried, key=lambda k: (tried[k]["add"], -tried[k]["median_t_m"], k == DEFAULT))
    report = {"checkpoints": ck_tune, "chosen": {"min_conf": chosen[0], "ransac_px": chosen[1]},
              "tuning": {f"{c}_{px}": v for (c, px), v in tried.items()},
              "test": {"default": pnp_scores(a.test, test, *DEFAULT, points, diameter),
                       "chosen": pnp_scores(a.test, test, *chosen, points, diameter)}}
    out = a.out or a.test / "pnp_settings.json"
    io.write_json(out, report, overwrite=True)
    print("\n| --min-conf | " + " | ".join(f"{px:g} px" for px in RANSAC_PX) + " |")
    print("|---|" + "---|" * len(RANSAC_PX))
    for c in MIN_CONF:
        print(f"| {c:g} | " + " | ".join(f"{100 * tried[(c, px)]['add']:.1f} %" for px in RANSAC_PX) + " |")
    d, ch = report["test"]["default"], report["test"]["chosen"]
    print(f"\nchosen on tuning: --min-conf {chosen[0]:g} --ransac-px {chosen[1]:g} "
          f"(tuning {100 * tried[chosen]['add']:.1f} % against {100 * tried[DEFAULT]['add']:.1f} % by default); "
          f"test ADD-0.1d {100 * ch['add']:.1f} % against {100 * d['add']:.1f} % by default "
          f"({ch['n_failed']} / {d['n_failed']} of {d['n_frames']} frames without a pose) -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
