"""Benchmark of the synthetic twin's renderer: RGB-D frames per second at 640x480 and peak memory.

Runs on one CPU core (the process is pinned to it, and OpenCV and embree see one core), renders frames of the
default scene (the procedural tool beside the board, strays, shadows) with their labels, and compares embree
with trimesh's fallback ray caster (trimesh.ray.ray_triangle.RayMeshIntersector) on the same rays.

    python bench/render.py [--frames 30] [--setting flat] [--all-cores] [--profile]

Target: >= 10 RGB-D frames/s on one core.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
import tracemalloc


def _pin_one_core() -> str:
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        return "not pinned (no sched_setaffinity)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python bench/render.py", description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=30, help="frames to render (default 30)")
    ap.add_argument("--setting", default="flat", help="twin setting (default flat)")
    ap.add_argument("--all-cores", action="store_true", help="do not pin to one core")
    ap.add_argument("--fallback-rays", type=int, default=20000, help="rays for the embree/trimesh comparison")
    ap.add_argument("--profile", action="store_true", help="print the top of a cProfile of the render loop")
    a = ap.parse_args(argv)
    if a.frames <= 0:
        raise ValueError(f"--frames must be positive; got {a.frames}")
    where = "all cores" if a.all_cores else _pin_one_core()
    if not a.all_cores:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2
    import numpy as np

    from helpers import twin
    from helpers.core.raycast import RayCaster

    if not a.all_cores:
        cv2.setNumThreads(1)

    sc = twin.make_scene(a.setting, seed=101, n_frames=100)
    ids = [int(i) for i in np.linspace(0, 99, a.frames)]
    poses = twin.camera_trajectory(sc, ids)
    twin.render_frame(sc, poses[0], ids[0])  # warm-up: pixel rays, noise bank, textures

    tracemalloc.start()
    t0 = time.perf_counter()
    c0 = time.process_time()
    if a.profile:
        import cProfile
        import pstats

        pr = cProfile.Profile()
        pr.enable()
    stages: dict = {}
    for fid, T in zip(ids, poses):
        fr = twin.render_frame(sc, T, fid, timings=stages)
        c = time.process_time()
        twin.frame_labels(sc, fr)
        stages["labels"] = stages.get("labels", 0.0) + time.process_time() - c
    if a.profile:
        pr.disable()
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux

    # embree against trimesh's fallback on the same rays (the object's pixels of one frame)
    d = twin.pixel_directions(sc.camera).astype(np.float64)
    T_mc = np.linalg.inv(poses[0])
    dm = d @ T_mc[:3, :3].T
    fr = twin.render_frame(sc, poses[0], ids[0])
    on_obj = np.flatnonzero(fr.mask.ravel())
    rng = np.random.default_rng(0)
    sel = np.sort(rng.choice(len(dm), size=min(a.fallback_rays, len(dm)), replace=False))
    sel = np.union1d(sel[: a.fallback_rays // 2], on_obj[:: max(1, len(on_obj) // (a.fallback_rays // 2))])
    rays = dm[sel]
    o = T_mc[:3, 3]
    geo = twin.scene_geometry(sc)
    obj_tris = geo["object_vertices"][geo["object_faces"]]  # (T, 3, 3) marker frame
    emb = RayCaster(obj_tris, backend="embree")
    emb.cast(o, rays[:10])  # embree builds its BVH on the first query
    t = time.perf_counter()
    te, _, _ = emb.cast(o, rays)
    t_emb = time.perf_counter() - t
    t_tri = None
    try:
        tri = RayCaster(obj_tris, backend="trimesh")
        t = time.perf_counter()
        tt, _, _ = tri.cast(o, rays)
        t_tri = time.perf_counter() - t
        agree = bool(np.array_equal(np.isfinite(te), np.isfinite(tt)))
    except ImportError as e:
        agree = f"fallback unavailable: {e}"

    n = len(ids)
    print(f"twin renderer benchmark ({where}); setting {a.setting!r}, 640x480, {n} frames, "
          f"{len(sc.obj.mesh.faces)} object faces, {len(sc.strays)} strays")
    print(f"  RGB-D + masks + labels: {n / wall:.1f} frames/s wall ({1000 * wall / n:.0f} ms/frame), "
          f"{n / cpu:.1f} frames/s of CPU time ({1000 * cpu / n:.0f} ms/frame)")
    print(f"  peak memory: {peak / 2**20:.0f} MiB traced by tracemalloc during the loop, {rss:.0f} MiB max RSS")
    print(f"  ray casting, {len(rays)} rays against the object: embree {len(rays) / t_emb / 1e6:.2f} Mrays/s")
    if t_tri is not None:
        print(f"  trimesh fallback (ray_triangle): {len(rays) / t_tri / 1e6:.3f} Mrays/s; embree is "
              f"{t_tri / t_emb:.0f}x faster; same hits: {agree}")
    else:
        print(f"  trimesh fallback: {agree}")
    print("  CPU ms per frame by stage: " + ", ".join(f"{k} {1000 * v / n:.1f}" for k, v in stages.items()))
    target = 10.0
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"  target >= {target:.0f} frames/s on one core: {'met' if n / wall >= target else 'NOT met'} in wall time, "
          f"{'met' if n / cpu >= target else 'NOT met'} in CPU time (load average {load:.1f} on "
          f"{os.cpu_count()} cores: wall time counts the other processes' share of the core)")
    if a.profile:
        pstats.Stats(pr).sort_stats("tottime").print_stats(15)
    return 0


if __name__ == "__main__":
    sys.exit(main())
