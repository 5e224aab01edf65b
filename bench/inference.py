"""Inference speed of detector + hourglass on one CPU: ms per stage, frames/s, FLOPs against the CPU's peak.

Run: ``python bench/inference.py [--checkpoint data_samples/checkpoints] [--threads 2] [--frames 100]``.
Times the networks as loaded (eval mode) and as the pipeline runs them (``networks.for_inference``: Conv+BN
folded, channels-last weights), alternately, and prints the ratio.
Any checkpoint folder's pair (e.g. ``data_samples/checkpoints/lmo_obj8_heldout``: the pretrained
EfficientNet-Lite0 detector and keypoint network). Uses the shipped checkpoints when present (otherwise
untrained networks of the shipped configuration: the speed is the same) and twin validation frames when rendered
(otherwise a random 640 x 480 frame).

Peak: this machine's 2 AMD EPYC (Zen 1) cores at 2.0 GHz, each 2 x 128-bit FMA pipes = 16 FP32 FLOP/cycle,
i.e. 2 x 2.0e9 x 16 = 64 GFLOP/s. Pass --peak-gflops for another CPU.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from helpers.core import io
from helpers.core.config import DATA_SAMPLES, GENERATED
from helpers.networks.checkpoint import detector_network_file, keypoint_network_file, load_models
from helpers.networks.detector import (
    CenterNet,
    DetectorConfig,
    crop_image,
    crop_to_frame,
    decode_detection,
    detector_input,
    image_to_tensor,
    square_crop,
)
from helpers.networks.hourglass import (
    HourglassConfig,
    StackedHourglass,
    heatmap_to_crop,
)
from helpers.networks.network_tools import count_flops, for_inference
from helpers.networks.subpixel import decode_heatmaps_subpixel
from helpers.networks.zoom import window_input, zoom_window

STAGES = ["resize", "detector", "decode box", "detector pass 2", "crop", "hourglass", "decode keypoints"]


def stage_times(det, hg, frames: list[np.ndarray], n_frames: int) -> dict[str, float]:
    """Median ms per stage of the pipeline's prediction (detector, its second pass, keypoint network) over
    ``n_frames`` frames, after 5 warm-up frames."""
    dc, hc = det.config, hg.config
    H, W = frames[0].shape[:2]
    times = {s: [] for s in STAGES}
    with torch.no_grad():
        for i in range(n_frames + 5):
            img = frames[i % len(frames)]
            t = [time.perf_counter()]
            small, scale = detector_input(img, dc)
            x = image_to_tensor(small)[None]
            t.append(time.perf_counter())
            out = det(x)
            t.append(time.perf_counter())
            box = decode_detection(out, dc, scale)[0]["bbox"]
            t.append(time.perf_counter())
            if dc.zoom > 0:  # the second pass over the window around the first box (networks.zoom.detect_zoomed)
                win = zoom_window(box, dc, dc.zoom, (W, H))
                small2, scale2 = window_input(img, win, dc)
                b2 = decode_detection(det(image_to_tensor(small2)[None]), dc, scale2)[0]["bbox"]
                box = [b2[0] + win[0], b2[1] + win[1], b2[2], b2[3]]
            t.append(time.perf_counter())
            A = square_crop(box, hc.in_size, hc.margin)
            xc = image_to_tensor(crop_image(img, A, hc.in_size))[None]
            t.append(time.perf_counter())
            hm = hg(xc)[0, -1]
            t.append(time.perf_counter())
            xyc = decode_heatmaps_subpixel(hm, blur_sigma=1.0)
            crop_to_frame(heatmap_to_crop(xyc[:, :2], hc.stride), A)
            t.append(time.perf_counter())
            if i >= 5:  # warm-up frames excluded
                for s, a0, a1 in zip(STAGES, t[:-1], t[1:], strict=True):
                    times[s].append((a1 - a0) * 1000)
    return {s: float(np.median(v)) for s, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=DATA_SAMPLES / "checkpoints")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--peak-gflops", type=float, default=64.0)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)

    def networks():
        if detector_network_file(a.checkpoint).is_file() and keypoint_network_file(a.checkpoint).is_file():
            det, hg = load_models(a.checkpoint)
            return det.eval(), hg.eval(), str(a.checkpoint)
        # the shipped networks have the default configurations
        return (CenterNet(DetectorConfig()).eval(), StackedHourglass(HourglassConfig()).eval(),
                "untrained networks of the shipped configuration")

    det0, hg0, source = networks()  # the baseline: the networks as loaded, in eval mode
    det, hg, _ = networks()
    det, hg = for_inference(det), for_inference(hg)  # what the pipeline runs (networks.inference)
    dc, hc = det.config, hg.config
    val = GENERATED / "val_bg1" / "rgb"
    paths = sorted(val.glob("*.png"))[: a.frames] if val.is_dir() else []
    frames = [io.read_image(p) for p in paths] or [np.random.default_rng(0).integers(0, 255, (480, 640, 3), np.uint8)]
    H, W = frames[0].shape[:2]
    f_det = count_flops(det, torch.rand(1, 3, dc.in_h, dc.in_w))
    f_hg = count_flops(hg, torch.rand(1, 3, hc.in_size, hc.in_size))
    # alternate the two twice so that a machine's load changing in the run touches both alike
    runs = {"as loaded": [], "for_inference": []}
    for _ in range(2):
        runs["as loaded"].append(stage_times(det0, hg0, frames, a.frames))
        runs["for_inference"].append(stage_times(det, hg, frames, a.frames))
    med = {k: {s: float(np.median([r[s] for r in v])) for s in STAGES} for k, v in runs.items()}
    total = {k: sum(m.values()) for k, m in med.items()}
    print(f"models: {source}; frames {W}x{H} ({len(frames)} distinct), {a.threads} torch threads")
    print(f"  {'stage (ms)':<17} {'as loaded':>10} {'for_inference':>14}")
    for s in STAGES:
        print(f"  {s:<17} {med['as loaded'][s]:10.2f} {med['for_inference'][s]:14.2f}")
    print(f"  {'total':<17} {total['as loaded']:10.2f} {total['for_inference']:14.2f}  -> "
          f"{1000 / total['as loaded']:.1f} / {1000 / total['for_inference']:.1f} frames/s "
          f"(x{total['as loaded'] / total['for_inference']:.2f}; median per stage)")
    m = med["for_inference"]
    for name, fl, ms in (("detector", f_det, m["detector"]), ("hourglass", f_hg, m["hourglass"])):
        g = fl / ms / 1e6
        print(f"  {name}: {fl / 1e9:.3f} GFLOP/forward, {g:.1f} GFLOP/s achieved = {100 * g / a.peak_gflops:.0f} % "
              f"of the {a.peak_gflops:.0f} GFLOP/s peak")
    print(f"  target >= 20 frames/s (for_inference): {'met' if 1000 / total['for_inference'] >= 20 else 'NOT met'}")


if __name__ == "__main__":
    main()
