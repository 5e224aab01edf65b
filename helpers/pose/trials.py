"""Beyond the paper: controlled experiments on exact keypoint labels (notebook 06, section 4).

``perturb_keypoints`` adds pixel noise, wrong keypoints and missing ones; ``add_occluder`` puts something in front
of some keypoints in the depth image; ``controlled_trials`` gives every solver the same corrupted frames.
"""

from __future__ import annotations

import numpy as np

from .estimate import estimate_pose
from .keypoint_pose import as_keypoint_pixels, as_model_keypoints
from .refinement import depth_points_near, refine_icp

__all__ = ["perturb_keypoints", "add_occluder", "SOLVERS", "scene_frames", "controlled_trials"]


def perturb_keypoints(uv, rng: np.random.Generator, noise_px: float = 0.0, outlier_fraction: float = 0.0,
                      missing_fraction: float = 0.0, image_size=(640, 480), outlier_px: tuple = (15.0, 80.0)):
    """Corrupt keypoints (N, 2) for the controlled experiments.

    Gaussian noise of ``noise_px`` px (per axis) on every keypoint; a fraction ``outlier_fraction`` moved by a
    random offset of ``outlier_px`` (min, max) px (a wrong heatmap peak, kept inside the image); a fraction
    ``missing_fraction`` set to NaN (a keypoint the detector did not report). Returns (uv (N, 2), outlier mask,
    missing mask).
    """
    uv = as_keypoint_pixels(uv).copy()
    n = uv.shape[0]
    uv += rng.normal(scale=noise_px, size=uv.shape) if noise_px > 0 else 0.0
    perm = rng.permutation(n)
    n_out, n_miss = int(round(outlier_fraction * n)), int(round(missing_fraction * n))
    out, miss = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    out[perm[:n_out]] = True
    miss[perm[n_out:n_out + n_miss]] = True
    if n_out:
        ang = rng.uniform(0, 2 * np.pi, n_out)
        r = rng.uniform(*outlier_px, n_out)
        uv[out] += np.column_stack([np.cos(ang), np.sin(ang)]) * r[:, None]
        uv[out] = np.clip(uv[out], 0, np.asarray(image_size, dtype=float) - 1)
    uv[miss] = np.nan
    return uv, out, miss


def add_occluder(depth, uv, fraction: float, rng: np.random.Generator, gap_m: float = 0.08, radius_px: int = 6):
    """Put a thin occluder ``gap_m`` in front of a fraction of the keypoints in a depth image copy.

    Each chosen keypoint gets a disc of ``radius_px`` px ``gap_m`` in front of the nearest surface under it: the ray
    through it now hits something in front of the object (a hand, a cable), the case where back-projection
    yields a wrong 3D keypoint even though the 2D keypoint is right. Returns (depth copy, occluded mask (N,)).
    """
    D = np.asarray(depth, dtype=np.float32).copy()
    uv = as_keypoint_pixels(uv)
    n = uv.shape[0]
    cand = np.flatnonzero(np.all(np.isfinite(uv), axis=1))
    k = int(round(fraction * n))
    chosen = rng.permutation(cand)[: min(k, cand.size)]
    occ = np.zeros(n, dtype=bool)
    H, W = D.shape
    yy, xx = np.mgrid[-radius_px:radius_px + 1, -radius_px:radius_px + 1]
    disc = yy ** 2 + xx ** 2 <= radius_px ** 2
    for i in chosen:
        c, r = int(round(uv[i, 0])), int(round(uv[i, 1]))
        rs, cs = r + yy[disc], c + xx[disc]
        keep = (rs >= 0) & (rs < H) & (cs >= 0) & (cs < W)
        rs, cs = rs[keep], cs[keep]
        if rs.size == 0:
            continue
        local = D[rs, cs]
        local = local[local > 0]
        z0 = float(local.min()) if local.size else 1.0
        D[rs, cs] = max(z0 - gap_m, 0.05)
        occ[i] = True
    return D, occ


#: Solvers of the controlled experiments by name: (method, reject).
SOLVERS: dict[str, tuple[str, str | None]] = {"pnp": ("pnp", None), "horn": ("horn", None),
                                               "horn+spectral": ("horn", "eigen"), "horn+sklearn": ("horn", "sklearn")}


def scene_frames(scene, frame_ids=None, obj_id: int = 1) -> list[dict]:
    """Frames of a labelled scene for the controlled experiments: dicts with fid, uv (K, 2) exact keypoint
    labels, visible (K,), depth (H, W) m, K, dist and T_gt (4, 4)."""
    if scene.kpts is None or scene.gt is None:
        raise FileNotFoundError(f"{scene.root} needs scene_kpts.json and scene_gt.json")
    out = []
    for fid in scene.frame_ids if frame_ids is None else frame_ids:
        rows = [r for r in scene.kpts.get(fid, []) if r["obj_id"] == obj_id]
        gts = [x for x in scene.gt.get(fid, []) if x.obj_id == obj_id]
        if not rows or not gts or not scene.has_depth(fid):
            continue
        cam = scene.cameras[fid]
        kp = np.asarray(rows[0]["keypoints"], dtype=np.float64)
        out.append({"fid": fid, "uv": kp[:, :2], "visible": kp[:, 2] > 0, "depth": scene.depth(fid), "K": cam.K,
                    "dist": cam.dist, "T_gt": gts[0].T_cam_obj})
    return out


def controlled_trials(frames: list[dict], model_kp, rng: np.random.Generator, n_trials: int,
                      noise_px: float = 0.0, outlier_fraction: float = 0.0, missing_fraction: float = 0.0,
                      occluder_fraction: float = 0.0, solvers=("pnp", "horn", "horn+spectral"), icp: bool = False,
                      model_points=None) -> dict[str, list]:
    """Run the solvers on ``n_trials`` corrupted copies of ``frames`` (cycled; see ``scene_frames``).

    Each trial corrupts one frame once (``perturb_keypoints`` then ``add_occluder``) and gives every solver the
    same input. Returns {solver name: [T_cam_obj or None per trial]} (with ``icp``, also "<name>+icp": the
    same solve refined by ICP, None where the solve failed) and "T_gt": the trials' ground truth.
    """
    names = list(solvers) + ([f"{name}+icp" for name in solvers] if icp else [])
    out: dict[str, list] = {name: [] for name in names + ["T_gt"]}
    model = as_model_keypoints(model_kp)
    for i in range(int(n_trials)):
        f = frames[i % len(frames)]
        H, W = f["depth"].shape
        uv, _, _ = perturb_keypoints(f["uv"], rng, noise_px, outlier_fraction, missing_fraction, (W, H))
        depth = f["depth"]
        if occluder_fraction > 0:
            depth, _ = add_occluder(depth, uv, occluder_fraction, rng)
        out["T_gt"].append(f["T_gt"])
        for name in solvers:
            method, reject = SOLVERS[name]
            res = estimate_pose(uv, f["K"], model, method=method, depth=depth, dist=f["dist"], reject=reject, seed=i)
            out[name].append(res.T_cam_obj)
            if icp and res.ok:
                near = depth_points_near(depth, f["K"], res.T_cam_obj, model_points, f["dist"])
                out[f"{name}+icp"].append(refine_icp(res.T_cam_obj, model_points, near).T_cam_obj)
            elif icp:
                out[f"{name}+icp"].append(None)
    return out

