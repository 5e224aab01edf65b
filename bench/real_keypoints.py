"""Real frames: the keypoint network trained on labels made from clicks on LM-O, scored on frames it never saw.

    python bench/real_keypoints.py [--steps 2600] [--split 250] [--out /tmp/real_keypoints]

The workbook's own pipeline on ``../shared/data/lmo_scene2_dev`` (obj 10; obj 6 stands in for the marker, as in
notebook 03): 5 frames x 6 keypoints of simulated clicks (2 px noise) among the frames <= ``--split`` ->
``labeling.label_scene_full`` -> labels of every frame (frames the report flags are dropped) -> 300 composites on the
scikit-image photos -> the shipped hourglass configuration trained from scratch for ``--steps`` steps on the
frames <= ``--split`` and the composites. It is then scored, on crops around the ground-truth boxes, against
LM-O's own ground-truth keypoints (the model keypoints projected with LM-O's poses) on

* ``train``: the training frames (labels from the clicks),
* ``test_in``: the frames after ``--split`` up to 387, the object where it was labelled (never trained on),
* ``test_moved``: the frames after 387, where the scene was rearranged (the object moved: new views and context).

LM-O has no masks of the other objects, so a keypoint hidden by another object still counts as visible; the
PCK over frames whose object is at least 80 % visible (LM-O's ``visib_fract``) is printed beside. Not part of
``run_all.py``: it trains a network (about 20 minutes on one core). Skips with a message where the data is absent.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from helpers import labeling
from helpers.core import io
from helpers.core.config import SHARED_DATA
from helpers.networks.augment import AugmentedKeypointDataset
from helpers.networks.cli import SAMPLE_PRESET
from helpers.networks.data import read_labelled_frames
from helpers.networks.detector import crop_image, crop_to_frame, image_to_tensor, square_crop
from helpers.networks.hourglass import HourglassConfig, heatmap_to_crop
from helpers.networks.network_tools import fuse_conv_bn
from helpers.networks.subpixel import decode_heatmaps_subpixel
from helpers.networks.training import TrainConfig, train_model
from helpers.real_frames import subset_scene

LMO = SHARED_DATA / "lmo_scene2_dev"
OBJ, MARKER_OBJ, MOVED_AFTER = 10, 6, 387


def make_labels(out: Path, split: int) -> dict:
    scene = labeling.scene_with_object_as_marker(LMO, MARKER_OBJ, out / "scene", keep_obj_ids=[OBJ], overwrite=True)
    kp = io.read_keypoints(LMO / "keypoints_lmo.json", obj_id=OBJ)
    mesh = io.read_mesh(LMO / "models" / f"obj_{OBJ:06d}.ply")
    cands = [f for f in scene.frame_ids if 3 <= f <= split]
    frames, ks = labeling.choose_click_frames(scene, kp, mesh, candidates=cands)
    clicks = labeling.simulate_clicks(scene, kp, frames, ks, noise_px=2.0, seed=0)
    lab = labeling.label_scene_full(scene, clicks, kp, mesh)
    rep = labeling.label_report(lab, scene, mesh, marker_sigma_deg=0.0, marker_sigma_mm=0.0, n_mc=10)
    labeling.write_labels_full(lab, scene, out / "labels", mesh, report=rep, overwrite=True, drop_flagged=True)
    err = labeling.label_errors(lab, scene)
    sel = err["frame_ids"] <= MOVED_AFTER
    print(f"clicks in frames {frames}, keypoints {ks}; label error against LM-O's poses (frames <= {MOVED_AFTER}): "
          f"median {np.median(err['px'][sel]):.2f} px, p95 {np.percentile(err['px'][sel], 95):.2f} px")
    # the reference: LM-O's own poses, written as labels of every frame that has one
    gt = labeling.ground_truth_labels(lab, scene, mesh)
    labeling.write_labels_full(gt, scene, out / "gt", mesh, overwrite=True)
    sets = {"train": subset_scene(out / "labels", out / "train", lambda f: f <= split),
            "test_in": subset_scene(out / "gt", out / "test_in", lambda f: split < f <= MOVED_AFTER),
            "test_moved": subset_scene(out / "gt", out / "test_moved", lambda f: f > MOVED_AFTER)}
    # the training frames are scored against LM-O's poses too
    trained = {int(k) for k in io.read_scene_kpts(sets["train"] / "scene_kpts.json")}
    sets["train_vs_gt"] = subset_scene(out / "gt", out / "train_vs_gt", lambda f: f in trained)
    return sets


def score(hg, scene: Path, visib: dict) -> str:
    hc = hg.config
    e_all, e_vis = [], []
    for it in read_labelled_frames([scene], obj_id=OBJ):
        A = square_crop(it.bbox, hc.in_size, hc.margin)
        with torch.no_grad():
            hms = hg(image_to_tensor(crop_image(io.read_image(it.rgb_path), A, hc.in_size))[None])[0]
        xyc = decode_heatmaps_subpixel(hms[-1], blur_sigma=1.0)
        uv = crop_to_frame(heatmap_to_crop(xyc[:, :2], hc.stride), A)
        v = it.keypoints[:, 2] > 0
        e = list(np.linalg.norm(uv[v] - it.keypoints[v, :2], axis=1))
        e_all += e
        if visib.get(it.frame_id, 0.0) >= 0.8:
            e_vis += e
    a, b = np.array(e_all), np.array(e_vis)
    vis_part = f"PCK@5px {np.mean(b <= 5):.3f} ({b.size} keypoints)" if b.size else "none"
    return (f"PCK@5px {np.mean(a <= 5):.3f}, PCK@10px {np.mean(a <= 10):.3f}, median {np.median(a):.2f} px "
            f"({a.size} keypoints) | object >= 80 % visible: {vis_part}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2600)
    ap.add_argument("--split", type=int, default=250, help="last frame id of the training part")
    ap.add_argument("--out", type=Path, default=Path("/tmp/real_keypoints"))
    args = ap.parse_args()
    if not (LMO / "scene_gt.json").is_file():
        print(f"skipped: the real LM-O frames {LMO} are absent")
        return
    sets = make_labels(args.out, args.split)
    comp = args.out / "composites"
    import subprocess
    import sys

    subprocess.run([sys.executable, "-m", "helpers", "composite", str(sets["train"]), "--backgrounds", "skimage",
                    "--n", "300", "--seed", "0", "--out", str(comp), "--overwrite"], check=True, capture_output=True)
    real = read_labelled_frames([sets["train"]], obj_id=OBJ)
    dr = read_labelled_frames([comp], obj_id=OBJ)
    p = SAMPLE_PRESET["hourglass"]
    hc = HourglassConfig(n_keypoints=real[0].keypoints.shape[0], obj_id=OBJ)
    ds = AugmentedKeypointDataset(real + dr, hc, seed=0)
    print(f"training on {len(real)} labelled frames + {len(dr)} composites, {args.steps} steps")
    t0 = time.perf_counter()
    res = train_model("hourglass", ds, TrainConfig(**dict(p["train"], steps=args.steps, val_every=10**9)),
                      out_dir=args.out / "checkpoint", overwrite=True, progress=False)
    print(f"trained in {time.perf_counter() - t0:.0f} s")
    hg = fuse_conv_bn(res["model"].eval())
    info = json.loads((LMO / "scene_gt_info.json").read_text())
    gt = json.loads((LMO / "scene_gt.json").read_text())
    visib = {int(k): rows[0]["visib_fract"] for k, v in info.items()
             if (rows := [i for g, i in zip(gt[k], v) if g["obj_id"] == OBJ])}
    for name in ("train", "train_vs_gt", "test_in", "test_moved"):
        print(f"  {name:<11} {score(hg, sets[name], visib)}")


if __name__ == "__main__":
    main()
