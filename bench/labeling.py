"""Benchmark of helpers.labeling: label propagation speed at 640x480 on one core.

    python bench/labeling.py [--frames 5000] [--repeats 3] [--case auto|lmo|twin|synthetic]

Measures frames per second for
  * propagate: all keypoints and the projected-model bounding box (convex-hull vertices) of every frame,
    batched over frames (target >= 1000 frames/s), against a per-frame cv2.projectPoints loop over all
    vertices (the obvious way);
  * + self-occlusion: the above plus one ray per keypoint cast against the mesh (embree) (target >= 20);
  * + masks: the above plus the exact silhouette (ray casting in the object's box) and the convex-hull mask
    of every frame (what ``write_labels_full`` renders; PNG encoding not included).
The scene is the real LM-O video (obj 10 labelled with obj 6 as the marker) when ../shared/data holds it,
else the rendered twin's train_a, else a synthetic orbit; its camera poses are tiled to ``--frames``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from helpers import labeling as L  # noqa: E402
from helpers.core import config, io, masks  # noqa: E402
from helpers.core import geometry as g  # noqa: E402

cv2.setNumThreads(1)


def load_case(case: str = "auto"):
    """(name, T_cam_marker (F, 4, 4), K, dist, T_marker_obj, keypoints (N, 3), mesh)."""
    lmo = config.SHARED_DATA / "lmo_scene2_dev"
    if case in ("auto", "lmo") and (lmo / "scene_gt.json").is_file():
        scene = L.scene_with_object_as_marker(lmo, 6, tempfile.mkdtemp(), keep_obj_ids=[10])
        kp = io.read_keypoints(lmo / "keypoints_lmo.json", obj_id=10)
        mesh = io.read_mesh(lmo / "models" / "obj_000010.ply")
        fids = [f for f in scene.frame_ids if scene.cameras[f].T_cam_marker is not None and scene.gt[f]]
        T_mo = g.invert_T(scene.cameras[fids[0]].T_cam_marker) @ scene.gt[fids[0]][0].T_cam_obj
        return ("LM-O obj 10 (18473 vertices)", np.stack([scene.cameras[f].T_cam_marker for f in fids]),
                scene.cameras[fids[0]].K, None, T_mo, kp.points, mesh)
    twin = config.GENERATED / "train_a"
    if case in ("auto", "twin") and (twin / "twin_gt.json").is_file():
        scene = io.BopScene(twin)
        kp = io.read_keypoints(config.DATA_SAMPLES / "models" / "obj_000001_keypoints.json")
        mesh = io.read_mesh(config.DATA_SAMPLES / "models" / "obj_000001.ply")
        T_mo = np.asarray(io.read_json(twin / "twin_gt.json")["T_marker_obj"], dtype=float)
        c0 = scene.cameras[scene.frame_ids[0]]
        return ("twin train_a", np.stack([scene.cameras[f].T_cam_marker for f in scene.frame_ids]), c0.K, c0.dist,
                T_mo, kp.points, mesh)
    mesh = trimesh.creation.icosphere(4, 0.08)
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    Ts = [g.invert_T(g.look_at([0.6 * np.cos(a), 0.6 * np.sin(a), 0.4], [0, 0, 0])) for a in np.linspace(0, 6, 100)]
    return "synthetic sphere", np.array(Ts), K, None, np.eye(4), mesh.vertices[::100], mesh


def timed(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--case", choices=("auto", "lmo", "twin", "synthetic"), default="auto",
                    help="the scene (auto: LM-O, else the twin, else the synthetic orbit)")
    a = ap.parse_args(argv)
    name, T_cm, K, dist, T_mo, P, mesh = load_case(a.case)
    reps = int(np.ceil(a.frames / len(T_cm)))
    T_all = np.tile(T_cm, (reps, 1, 1))[: a.frames]
    F = len(T_all)
    size = (640, 480)
    caster = L.MeshCaster(mesh)
    hull = caster.hull_vertices
    D = L.stack_dists([dist] * F)

    def propagate():
        uv, _, T_co = L.propagate(T_mo, T_all, P, K, D)
        return uv, T_co, L.bbox_batch(T_co, hull, K, D)

    def naive(n):
        for T in T_all[:n]:
            T_co = T @ T_mo
            rvec, _ = cv2.Rodrigues(T_co[:3, :3])
            cv2.projectPoints(P.reshape(-1, 1, 3), rvec, T_co[:3, 3], K, dist)
            uvv, _ = cv2.projectPoints(np.asarray(mesh.vertices).reshape(-1, 1, 3), rvec, T_co[:3, 3], K, dist)
            uvv = uvv.reshape(-1, 2)
            uvv.min(axis=0), uvv.max(axis=0)

    def with_occlusion():
        uv, T_co, _ = propagate()
        return L.keypoint_visibility(caster, T_co, P, uv, size)

    n_mask = min(F, 200)

    def with_masks():
        uv, T_co, _ = propagate()
        L.keypoint_visibility(caster, T_co[:n_mask], P, uv[:n_mask], size)
        for i in range(n_mask):
            uvh = g.project_points(g.transform_points(T_co[i], hull), K, dist, behind="nan")
            L.render_object(caster, T_co[i], K, dist, size, uvh)
            masks.hull_mask(uvh, size)

    n_naive = min(F, 300)
    t_prop = timed(propagate, a.repeats)
    t_naive = timed(lambda: naive(n_naive), a.repeats) * F / n_naive
    t_occ = timed(with_occlusion, a.repeats)
    t_mask = timed(with_masks, 1) * F / n_mask
    print(f"label propagation at 640x480, {name}, {len(P)} keypoints, {len(hull)} hull vertices, {F} frames, 1 core")
    print(f"  propagate (keypoints + bbox), batched : {F / t_prop:10.0f} frames/s   (target >= 1000)")
    print(f"  per-frame cv2.projectPoints, all verts: {F / t_naive:10.0f} frames/s   "
          f"(batched is {t_naive / t_prop:.0f}x)")
    print(f"  + mesh self-occlusion (ray casting)   : {F / t_occ:10.0f} frames/s   (target >= 20)")
    print(f"  + exact silhouette and hull masks     : {F / t_mask:10.0f} frames/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
