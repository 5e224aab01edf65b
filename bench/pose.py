"""Speed of the pose solvers for 20 keypoints: PnP-RANSAC vs back-projection + spectral rejection + Horn, and ICP.

Run: ``python bench/pose.py [--frames 20] [--repeat 20] [--outliers 0.2] [--noise 1.0]``.
Uses the twin validation frames (data_samples/generated/<mode>/val_bg1) when rendered, with their exact keypoint
labels plus noise and outliers; otherwise synthetic ray-cast frames of a tool-sized box. Prints, per solver, the
median over frames of the best of ``--repeat`` runs, the figure against the target (``pose_horn_checked``, what
the pipeline runs, with spectral rejection <= 5 ms per frame, plain numpy), its ratio to EPnP-RANSAC measured in
the same run, and the costs of ICP and of the color turn (``pose.refine_roll_color``) on their own lines (neither
is part of the target). The rows named "horn" run ``pose_horn_checked``; "paper's pose_horn" runs the paper's
method alone (pixel depth, one rejection, Horn). Reading the depth PNG is not timed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import helpers.pose as pose
from helpers.core import geometry as g
from helpers.core import io
from helpers.core.config import DATA_SAMPLES, GENERATED

#: The target for pose_horn_checked with spectral rejection, ms per frame of 20 keypoints.
TARGET_MS = 5.0
K_SYN = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])


def synthetic_frames(n: int, rng):
    import trimesh

    ext = np.array([0.29, 0.11, 0.07])
    box = trimesh.creation.box(extents=ext)
    kp, _ = trimesh.sample.sample_surface(box, 20, seed=1)
    frames = []
    for _ in range(n):
        T = g.make_T(g.R_from_rpy(*rng.uniform(-np.pi, np.pi, 3)), [0.0, 0.0, rng.uniform(0.5, 0.8)])
        m = box.copy()
        m.apply_transform(T)
        vv, uu = np.mgrid[0:480, 0:640]
        uv = np.c_[uu.ravel(), vv.ravel()].astype(float)
        o, d = g.pixel_rays(uv, K_SYN)
        loc, idx, _ = m.ray.intersects_location(o, d, multiple_hits=False)
        D = np.full(480 * 640, 1.5, dtype=np.float32)
        D[idx] = loc[:, 2]
        frames.append((g.project_points(g.transform_points(T, kp), K_SYN), D.reshape(480, 640), K_SYN, None, None))
    return np.asarray(kp), pose.surface_points(box, 3000), None, frames


def twin_frames(n: int):
    scene = io.BopScene(GENERATED / "val_bg1")
    kp = io.read_keypoints(DATA_SAMPLES / "models" / "obj_000001_keypoints.json").points
    mesh = io.read_mesh(DATA_SAMPLES / "models" / "obj_000001.ply")
    frames = []
    for fid in scene.frame_ids[:n]:
        cam = scene.cameras[fid]
        frames.append((scene.kpts[fid][0]["keypoints"][:, :2], scene.depth(fid), cam.K, cam.dist, scene.rgb(fid)))
    return kp, pose.surface_points(mesh, 3000), pose.colored_surface(mesh, 3000), frames


def timed(fn, repeat: int) -> float:
    """Best of ``repeat`` runs (s): on a shared machine the minimum is the solver's own cost, the rest is
    other processes."""
    fn()  # warm-up
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.min(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--noise", type=float, default=1.0, help="keypoint noise, px")
    ap.add_argument("--outliers", type=float, default=0.2, help="fraction of keypoints moved 15-80 px")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    if (GENERATED / ".complete").is_file() and (GENERATED / "val_bg1").is_dir():
        kp, model_pts, color, frames = twin_frames(args.frames)
        source = f"twin {GENERATED / 'val_bg1'}"
    else:
        kp, model_pts, color, frames = synthetic_frames(args.frames, rng)
        source = "synthetic box (no rendered samples)"
    frames = [(pose.perturb_keypoints(uv, rng, args.noise, args.outliers)[0], D, K, dist, img)
              for uv, D, K, dist, img in frames]
    print(f"{len(frames)} frames, {len(kp)} keypoints, {args.noise} px noise, {args.outliers:.0%} outliers; {source}")
    # The solvers are ~100 small numpy calls each: this machine's cost of one such call puts the figures in scale.
    a = np.zeros((20, 3))
    op_us = 1e6 * min(timed(lambda: a + 1.0, 1) for _ in range(2000))
    print(f"  (one small numpy operation costs {op_us:.2f} us on this machine now)")
    solvers = {
        "pnp (EPnP RANSAC + LM)": lambda f: pose.pose_pnp(f[0], kp, f[2], f[3]),
        "pnp (SQPnP RANSAC + LM)": lambda f: pose.pose_pnp(f[0], kp, f[2], f[3], method="sqpnp"),
        "horn + eigenvector rejection": lambda f: pose.pose_horn_checked(f[0], f[1], f[2], kp, f[3]),
        "horn + sklearn SpectralClustering": lambda f: pose.pose_horn_checked(f[0], f[1], f[2], kp, f[3],
                                                                              reject="sklearn"),
        "horn without rejection": lambda f: pose.pose_horn_checked(f[0], f[1], f[2], kp, f[3], reject=None),
        "horn + eigen, closed form (no refine)": lambda f: pose.pose_horn_checked(f[0], f[1], f[2], kp, f[3],
                                                                                  refine=False),
        "paper's pose_horn (pixel depth, eigen)": lambda f: pose.pose_horn(f[0], f[1], f[2], kp, f[3]),
        "back-projection only (Eq. 1-2)": lambda f: pose.lift_keypoints(f[0], pose.keypoint_depths(f[0], f[1])[0],
                                                                        f[2], f[3]),
        "paper's back-projection (pixel depth)": lambda f: pose.backproject_keypoints(f[0], f[1], f[2], f[3]),
    }
    ms = {}
    for name, fn in solvers.items():
        reps = max(3, args.repeat // 5) if "sklearn" in name else args.repeat
        ms[name] = 1000 * np.median([timed(lambda f=f, fn=fn: fn(f), reps) for f in frames])
        flag = ""
        if name == "horn + eigenvector rejection":
            flag = f"  target <= {TARGET_MS:g} ms: {'met' if ms[name] <= TARGET_MS else 'missed'}"
        print(f"  {name:<36} {ms[name]:7.3f} ms/frame{flag}")
    ratio = ms["pnp (EPnP RANSAC + LM)"] / ms["horn + eigenvector rejection"]
    print(f"  PnP / Horn time ratio: {ratio:.2f} (EPnP {ms['pnp (EPnP RANSAC + LM)']:.3f} ms vs Horn+eigen "
          f"{ms['horn + eigenvector rejection']:.3f} ms)")
    icp_ms = []
    for f in frames:
        res = pose.pose_horn_checked(f[0], f[1], f[2], kp, f[3])
        if not res.ok:
            continue
        t0 = time.perf_counter()
        scene_pts = pose.depth_points_near(f[1], f[2], res.T_cam_obj, model_pts, f[3])
        pose.refine_icp(res.T_cam_obj, model_pts, scene_pts)
        icp_ms.append(1000 * (time.perf_counter() - t0))
    if icp_ms:
        print(f"  ICP (separately: crop + trimesh icp, 3000 model points, <= 2000 scene points): "
              f"median {np.median(icp_ms):.1f} ms/frame, max {np.max(icp_ms):.1f} ms")
    if color is None:
        print("  color turn: not timed (the synthetic box has no colors)")
        return
    col_ms = []
    for f in frames:
        res = pose.pose_horn_checked(f[0], f[1], f[2], kp, f[3])
        if res.ok:
            col_ms.append(1000 * timed(lambda f=f, T=res.T_cam_obj: pose.refine_roll_color(T, color, f[4], f[2], f[1],
                                                                                            f[3]), 3))
    print(f"  color turn (separately: 61 turns x 3000 colored points, one ICP not included): "
          f"median {np.median(col_ms):.1f} ms/frame")


if __name__ == "__main__":
    main()
