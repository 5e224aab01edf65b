"""Benchmark of helpers.compositing: composites per second on one core, against a naive float32 version.

    python bench/composite.py [--n 1000] [--repeats 3]

Measures, at 256x256 and at 640x480:
  * fast: ``EffectsCompositor`` (object region only, uint8, OpenCV) with backgrounds already in its pool;
  * naive: the same draws done the obvious way (warp to the full frame, float32 blend and jitter, NumPy noise);
  * stream: fast, with backgrounds decoded from scikit-image's photos on the fly (one new photo every 4 images);
  * write: ``write_composite_scene`` to a temporary folder (PNG encoding included);
the label exactness (``affine_label_error``: each keypoint against where ``cv2.warpAffine`` moves a spot drawn at
its source position); and the traced memory (tracemalloc) of ``write_composite_scene`` at two N, to show it stays
flat. Rates are given per CPU second of this process (what one core does, also on a shared machine: OpenCV and
BLAS are pinned to one thread) and per wall-clock second. Cut-outs come from the twin's ``train_a`` scene when
rendered, otherwise from a synthetic object.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from helpers import compositing as C  # noqa: E402
from helpers.core import config  # noqa: E402

cv2.setNumThreads(1)


def synthetic_cutouts(n: int = 6, seed: int = 0) -> list[C.CutOut]:
    """Object crops of about 180 x 140 px (an object in a 640x480 frame) with 20 keypoints."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        h, w = int(rng.integers(120, 170)), int(rng.integers(160, 220))
        rgb = cv2.resize(rng.integers(0, 256, (8, 8, 3), dtype=np.uint8), (w, h), interpolation=cv2.INTER_CUBIC)
        alpha = np.zeros((h, w), np.uint8)
        cv2.ellipse(alpha, (w // 2, h // 2), (w // 2 - 3, h // 2 - 3), 0, 0, 360, 255, -1)
        ys, xs = np.nonzero(alpha)
        j = rng.choice(len(xs), 20, replace=False)
        kp = np.c_[xs[j], ys[j], np.ones(20)].astype(np.float64)
        pts = cv2.findNonZero(alpha)
        out.append(C.CutOut(rgb=rgb, alpha=alpha, keypoints=kp, outline=cv2.convexHull(pts).reshape(-1, 2) * 1.0,
                            origin=np.zeros(2), K=np.eye(3), source={"scene": "synthetic", "frame": i}))
    return out


def load_cutouts():
    src = config.GENERATED / "train_a"
    if (config.GENERATED / ".complete").is_file() and src.is_dir():
        return C.cutouts_from_scenes([src], max_cutouts=12), f"twin {src}"
    return synthetic_cutouts(), "synthetic object"


def naive_composite(comp: C.EffectsCompositor, i: int) -> np.ndarray:
    """The same random draws as ``comp(i)``, done naively: full-frame warps and float32 arithmetic."""
    cfg = comp.config
    W, H = cfg.size
    rng = np.random.default_rng([comp.seed, i])
    _, bg = comp.pool.draw(i, rng)
    oy, ox = int(rng.integers(0, bg.shape[0] - H + 1)), int(rng.integers(0, bg.shape[1] - W + 1))
    Mb = C.color_matrix(**cfg.bg_jitter.sample(rng)).astype(np.float32)
    canvas = bg[oy:oy + H, ox:ox + W].astype(np.float32) @ Mb[:, :3].T + Mb[:, 3]
    if rng.random() < 0.5:
        canvas = canvas[:, ::-1]
    k = int(rng.integers(len(comp.cutouts)))
    co = comp.cutouts[k]
    A, _ = comp.draw_affine(k, rng)
    fg = cv2.warpAffine(co.rgb, A, (W, H), flags=cv2.INTER_LINEAR).astype(np.float32)
    a = cv2.warpAffine(co.alpha, A, (W, H), flags=cv2.INTER_LINEAR).astype(np.float32) / 255.0
    Mo = C.color_matrix(**cfg.obj_jitter.sample(rng)).astype(np.float32)
    fg = fg @ Mo[:, :3].T + Mo[:, 3]
    if rng.random() < cfg.p_edge_blend:
        a = cv2.GaussianBlur(a, (0, 0), float(rng.uniform(*cfg.edge_sigma)))
    out = a[..., None] * fg + (1.0 - a[..., None]) * canvas
    if rng.random() < cfg.p_blur:
        out = cv2.GaussianBlur(out, (0, 0), float(rng.uniform(*cfg.blur_sigma)))
    if rng.random() < cfg.p_noise:
        out = out + rng.normal(0.0, float(rng.uniform(*cfg.noise_sigma)), out.shape).astype(np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)


def rate(fn, n: int, repeats: int) -> tuple[float, float]:
    """Best of ``repeats`` runs of n calls fn(i) (i increasing across runs): calls per CPU second of this
    process (what one core does, even on a shared machine) and per wall-clock second."""
    best_cpu = best_wall = 0.0
    fn(0)
    i0 = 1
    for _ in range(repeats):
        c, t = time.process_time(), time.perf_counter()
        for i in range(i0, i0 + n):
            fn(i)
        best_cpu = max(best_cpu, n / max(time.process_time() - c, 1e-9))
        best_wall = max(best_wall, n / (time.perf_counter() - t))
        i0 += n
    return best_cpu, best_wall


def pool_of(size, seed=0):
    return C.BackgroundPool(C.skimage_backgrounds(size, seed=seed), slots=8, reuse=10**9)


def traced_write(cutouts, size, n: int) -> tuple[float, float]:
    """Peak traced memory (MiB) of writing ``n`` composites (photos streamed from disk, compositor included), and
    what is still allocated once the compositor is gone."""
    import gc

    import skimage.data  # noqa: F401  (imported before tracing: a module import is no cost of N)

    out = tempfile.mkdtemp(prefix="bench_composite_")
    try:
        gc.collect()
        tracemalloc.start()
        comp = C.EffectsCompositor(cutouts, C.BackgroundPool(C.skimage_backgrounds(size, seed=0)),
                                   C.EffectsConfig(size=size), seed=0)
        C.write_composite_scene(os.path.join(out, "dr"), comp, n)
        del comp
        gc.collect()
        cur, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    finally:
        shutil.rmtree(out)
    return cur / 2**20, peak / 2**20


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=1000, help="composites per timing run at 256x256 (a third at 640x480)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--mem-n", type=int, nargs=2, default=(200, 800))
    a = p.parse_args(argv)
    cutouts, where = load_cutouts()
    print(f"cut-outs: {len(cutouts)} from the {where}; one core (cv2 threads {cv2.getNumThreads()})")
    print("rates in composites per second: CPU time of this process / wall clock (load average now "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"{'size':>9} {'fast':>11} {'naive':>11} {'ratio':>6} {'stream':>11} {'write':>9}")
    for size, n in (((256, 256), a.n), ((640, 480), max(50, a.n // 3))):
        cfg = C.EffectsConfig(size=size)
        fast = rate(C.EffectsCompositor(cutouts, pool_of(size), cfg, seed=1), n, a.repeats)
        naive = rate(lambda i, c=C.EffectsCompositor(cutouts, pool_of(size), cfg, seed=1): naive_composite(c, i),
                     max(20, n // 4), a.repeats)
        stream_comp = C.EffectsCompositor(cutouts, C.BackgroundPool(C.skimage_backgrounds(size, seed=2)), cfg, seed=1)
        stream = rate(stream_comp, n, 1)
        tmp = tempfile.mkdtemp(prefix="bench_composite_")
        try:
            nw = max(20, n // 10)
            c0, t0 = time.process_time(), time.perf_counter()
            comp = C.EffectsCompositor(cutouts, pool_of(size), cfg, seed=1)
            C.write_composite_scene(os.path.join(tmp, "dr"), comp, nw)
            write = (nw / (time.process_time() - c0), nw / (time.perf_counter() - t0))
        finally:
            shutil.rmtree(tmp)
        f2 = "{:5.0f}/{:<5.0f}".format
        print(f"{size[0]:>4}x{size[1]:<4} {f2(*fast)} {f2(*naive)} {fast[0] / naive[0]:5.1f}x {f2(*stream)} "
              f"{f2(*write)}")
    # label exactness: each composite's keypoints against where cv2.warpAffine moves a spot drawn at the source
    comp = C.EffectsCompositor(cutouts, pool_of((640, 480)), C.EffectsConfig(size=(640, 480)), seed=3)
    errs = []
    for i in range(50):
        c = comp(i)
        src = cutouts[c.record["cutout"]].keypoints[:, :2]
        if c.record["flip"]:
            src = src[np.asarray(comp.config.flip_perm)]
        errs.append(C.affine_label_error(src, c.affine, (640, 480)))
    e = np.concatenate(errs)
    e = e[np.isfinite(e)]
    print(f"labels: keypoint vs warped source spot over {len(e)} keypoints of 50 composites: median {np.median(e):.4f}"
          f" px, max {e.max():.4f} px (tests/test_compositing.py checks colored dots < 0.5 px)")
    n1, n2 = a.mem_n
    for n in (n1, n2):
        cur, peak = traced_write(cutouts, (256, 256), n)
        print(f"write_composite_scene N={n:<5} 256x256: traced peak {peak:6.2f} MiB, left allocated {cur:5.2f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
