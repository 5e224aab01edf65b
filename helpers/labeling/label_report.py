"""The label-quality report: measure the labels rather than trust them.

Beyond the paper: click residuals, each keypoint's triangulation covariance, a Monte-Carlo label uncertainty
per frame (:mod:`.uncertainty`), a leave-one-frame-out test of the clicked frames, the marker status of each
frame, an image-based check that the object is still where the labels put it (photo-consistency of the
model's surface with its appearance in the clicked frames, and free-space violations where depth exists),
and the next frame worth annotating.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import numpy as np

from ..core import io
from ..core.geometry import project_points, transform_points
from .labels import LabelSet
from .refinement import refine_T_marker_obj
from .triangulation_quality import MIN_RAY_ANGLE_DEG, fit_T_marker_obj_checked
from .uncertainty import (
    linear_pose_covariance,
    ml_pose_covariance,
    monte_carlo_uncertainty,
    next_frame_to_annotate,
    pixel_sigma_linear,
)
from .visibility import DEPTH_TOL, SELF_OCCLUSION_EPS, MeshCaster, keypoint_visibility, render_object

__all__ = ["CONFIRM_PEAK_Z", "CONFIRM_SHIFT_PX", "appearance_scores", "label_report"]

#: The appearance test confirms a frame when the label's score peaks (robust z) within this many px of the label.
CONFIRM_PEAK_Z = 1.8
CONFIRM_SHIFT_PX = 7.0


# --------------------------------------------------------------------------- is the object still there?


def appearance_scores(scene, labels: LabelSet, mesh, n_samples: int = 1500, max_shift_px: int = 24,
                      step_px: int = 3, seed: int = 0, color_tol: float = 25.0) -> dict:
    """Image evidence, per labelled frame (F,), that the object is where its label puts it.

    ``n_samples`` surface points get a reference color: their median over the clicked frames (where the clicks
    vouch for the pose) that see them. In every frame the visible points, projected with the label's pose,
    are compared with it (after a per-frame gain): ``score`` is the fraction within ``color_tol``. Shifting
    the projections by every offset up to ``max_shift_px``, the label is a peak if the object is there:
    ``peak_z`` (the label's score above the median over shifts, robust sigmas), ``best_shift_px``,
    ``n_points`` (points compared) and ``confirmed`` (peak_z >= CONFIRM_PEAK_Z, best shift <=
    CONFIRM_SHIFT_PX, >= 50 points). With depth, ``free_space`` is the fraction of model pixels where the
    measured depth is behind the model (the camera sees through it: it is not there).
    """
    import trimesh

    scene = scene if isinstance(scene, io.BopScene) else io.BopScene(scene)
    caster = MeshCaster(mesh)
    pts, face = trimesh.sample.sample_surface(mesh, n_samples, seed=seed)
    nrm = mesh.face_normals[face]
    F, M = len(labels.frame_ids), len(pts)
    refs = list(labels.clicks.frames)
    sh = np.arange(-max_shift_px, max_shift_px + 1, step_px, dtype=np.float32)
    S = np.stack(np.meshgrid(sh, sh), -1).reshape(-1, 2)
    k0 = int(np.flatnonzero((S == 0).all(axis=1))[0])

    def sample(i):
        fid = int(labels.frame_ids[i])
        T = labels.T_cam_obj[i]
        cam = scene.cameras[fid]
        Pc = pts @ T[:3, :3].T + T[:3, 3]
        view = -Pc / np.linalg.norm(Pc, axis=1, keepdims=True)
        facing = np.einsum("ij,ij->i", nrm @ T[:3, :3].T, view) > 0.3
        uv = project_points(Pc, cam.K, cam.dist, behind="nan")
        vis = keypoint_visibility(caster, T[None], pts, uv[None], labels.image_size, eps=0.002, facing_min=None)[0]
        vis &= facing
        if not scene.rgb_path(fid).is_file():
            return uv, vis & False, None
        img = cv2.GaussianBlur(scene.rgb(fid).astype(np.float32), (0, 0), 1.5)
        return uv, vis, img

    def read(img, uv):
        u = np.ascontiguousarray(uv[..., 0], dtype=np.float32)
        v = np.ascontiguousarray(uv[..., 1], dtype=np.float32)
        return cv2.remap(img, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(-1e4,) * 3)

    ref_cols = np.full((len(refs), M, 3), np.nan)
    for j, f in enumerate(refs):
        if int(f) not in set(labels.frame_ids.tolist()):
            continue
        uv, vis, img = sample(labels.index(f))
        if img is not None and vis.any():
            ref_cols[j, vis] = read(img, uv[vis][None])[0]
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # points seen in no reference frame stay NaN
        ref = np.nanmedian(ref_cols, axis=0) if len(refs) else np.full((M, 3), np.nan)
    out = {k: np.full(F, np.nan) for k in ("score", "peak_z", "best_shift_px", "free_space")}
    out["n_points"] = np.zeros(F, dtype=int)
    out["confirmed"] = np.zeros(F, dtype=bool)
    for i in range(F):
        uv, vis, img = sample(i)
        ok = vis & np.isfinite(ref[:, 0])
        out["n_points"][i] = int(ok.sum())
        fid = int(labels.frame_ids[i])
        if scene.has_depth(fid):
            cam = scene.cameras[fid]
            rd = render_object(caster, labels.T_cam_obj[i], cam.K, cam.dist, labels.image_size)
            meas = scene.depth(fid)
            m = (rd > 0) & (meas > 0)
            if m.sum() >= 20:
                out["free_space"][i] = float(np.mean(meas[m] > rd[m] + DEPTH_TOL))
        if img is None or ok.sum() < 20:
            continue
        b = ref[ok]
        c = read(img, uv[ok][None] + S[:, None])  # (nS, n, 3)
        valid = c[..., 0] > -1e3
        g = np.median(c[k0][valid[k0]].sum(1)) / max(float(np.median(b.sum(1))), 1.0) if valid[k0].any() else 1.0
        match = (np.linalg.norm(c - g * b[None], axis=2) < color_tol) & valid
        score = match.sum(1) / np.maximum(valid.sum(1), 1)
        med = np.median(score)
        mad = 1.4826 * np.median(np.abs(score - med)) + 1e-3
        best = int(np.argmax(score))
        out["score"][i] = score[k0]
        out["peak_z"][i] = (score[k0] - med) / mad
        out["best_shift_px"][i] = float(np.linalg.norm(S[best]))
        out["confirmed"][i] = bool(ok.sum() >= 50 and out["peak_z"][i] >= CONFIRM_PEAK_Z
                                   and out["best_shift_px"][i] <= CONFIRM_SHIFT_PX)
    return out


def _moved_frames(labels: LabelSet, app: dict, p_confirm_in: float = 0.6, p_confirm_moved: float = 0.1,
                  free_space_max: float = 0.2) -> np.ndarray:
    """Frames (F,) bool where the object has moved relative to the marker, from the per-frame evidence.

    The model: the object sat still for one stretch of the video (frames by id) — the one holding the clicked
    frames, which vouch for the pose — and was elsewhere before and after it (put down late, rearranged). The
    stretch is the one that best explains the evidence: depth where present (free-space violation >
    ``free_space_max`` says moved), else the appearance test (confirmed with probability ``p_confirm_in`` when
    in place — occlusion makes it fail — and ``p_confirm_moved`` when not); frames with < 50 points compared
    carry none. A single stretch keeps the few frames a repetitive texture wrongly confirms from bringing the
    object back.
    """
    F = len(labels.frame_ids)
    ll = np.zeros((F, 2))
    for i in range(F):
        fs = app["free_space"][i]
        if np.isfinite(fs):
            ll[i] = np.log([0.95, 0.05]) if fs <= free_space_max else np.log([0.05, 0.95])
        elif app["n_points"][i] >= 50:
            c = app["confirmed"][i]
            ll[i] = np.log([p_confirm_in, p_confirm_moved]) if c else np.log([1 - p_confirm_in, 1 - p_confirm_moved])
    order = np.argsort(labels.frame_ids, kind="stable")  # time order
    gain = ll[order, 0] - ll[order, 1]  # log-likelihood ratio, in place vs moved
    fixed = np.flatnonzero(np.isin(labels.frame_ids[order], list(labels.clicks.frames)))
    i0, i1 = (int(fixed.min()), int(fixed.max())) if fixed.size else (int(np.argmax(gain)),) * 2
    # The stretch [a, b] around i0..i1 with the largest summed gain: a <= i0 at the largest suffix sum of
    # gain[a:i0], b >= i1 at the largest prefix sum of gain[i1+1:].
    a = i0 - int(np.argmax(np.concatenate([[0.0], np.cumsum(gain[:i0][::-1])])))
    b = i1 + int(np.argmax(np.concatenate([[0.0], np.cumsum(gain[i1 + 1:])])))
    moved = np.ones(F, dtype=bool)
    moved[order[a : b + 1]] = False
    return moved


# --------------------------------------------------------------------------- the report


def _marker_unreliable(scene, max_reproj_px: float) -> dict[int, str]:
    """Frame id -> why its marker pose is unreliable (any status but "found", or a reprojection RMS above
    ``max_reproj_px``), from the ``frames`` of ``marker_status.json`` (:mod:`helpers.calibration.markers`), else
    the ``marker_status`` that step also writes into scene_camera.json; frames in neither are reliable."""
    p = Path(scene.root) / "marker_status.json"
    status = {int(k): v for k, v in io.read_json(p)["frames"].items()} if p.is_file() else {}
    for f, cam in scene.cameras.items():
        if f not in status and "marker_status" in cam.extra:
            status[f] = {"status": str(cam.extra["marker_status"])}
    out = {}
    for f, entry in status.items():
        st, v = entry.get("status"), entry.get("reprojection_rms_px")
        if st != "found":
            reason = entry.get("reason")
            out[f] = f"marker status {st!r}" + (f" ({reason})" if reason else "")
        elif v is not None and v > max_reproj_px:
            out[f] = f"marker reprojection {v:.2f} px > {max_reproj_px:g} px"
    return out


def _leave_one_out(labels: LabelSet, cameras, sigma_px: float, min_angle_deg: float) -> dict[int, dict]:
    """Refit without each clicked frame and test that frame's clicks against the prediction (chi-square)."""
    from scipy.stats import chi2

    out = {}
    frames = labels.clicks.frames
    for f in frames:
        rest = {g: kps for g, kps in frames.items() if g != f}
        try:
            T, tri = fit_T_marker_obj_checked(rest, cameras, labels.model_keypoints, sigma_px, None, min_angle_deg)
            if labels.refined:
                T = refine_T_marker_obj(T, rest, cameras, labels.model_keypoints)
        except ValueError as e:
            out[int(f)] = {"testable": False, "why": str(e)}
            continue
        cam = cameras[f]
        ks = sorted(frames[f])
        pred = project_points(transform_points(cam.T_cam_marker @ T, labels.model_keypoints[ks]), cam.K, cam.dist)
        clicked = np.stack([frames[f][k] for k in ks])
        r = np.linalg.norm(pred - clicked, axis=1)
        # Prediction spread from the other frames (first order), added to this frame's click noise.
        if labels.refined:
            sub = LabelSet(**{**labels.__dict__, "T_marker_obj": T, "clicks": io.Clicks(labels.obj_id, rest)})
            cov6 = ml_pose_covariance(sub, cameras, sigma_px)
        else:
            idx, _, covs = tri.stacked()
            cov6 = linear_pose_covariance(T, labels.model_keypoints[idx], covs)
        sp = pixel_sigma_linear(cam.T_cam_marker[None], cam.K, T, labels.model_keypoints[ks], cov6)[0]
        var = sigma_px**2 + sp**2 / 2.0  # sp is a 2D RMS; per axis it is sp^2 / 2
        stat = float(np.sum(r**2) / var)
        dof = 2 * len(ks)
        p = float(chi2.sf(stat, dof))
        out[int(f)] = {"testable": True, "rms_px": float(np.sqrt(np.mean(r**2))), "max_px": float(r.max()),
                       "expected_rms_px": float(np.sqrt(2 * var)), "chi2": stat, "dof": dof, "p_value": p,
                       "inconsistent": p < 1e-3}
    return out


def label_report(labels: LabelSet, scene, mesh=None, *, sigma_px: float = 2.0, marker_sigma_deg: float = 0.1,
                 marker_sigma_mm: float = 1.0, n_mc: int = 100, seed: int = 0, check_appearance: bool = True,
                 max_marker_reproj_px: float = 1.0, min_angle_deg: float = MIN_RAY_ANGLE_DEG) -> dict:
    """The label-quality report (``label_report.json``); also stored in ``labels.report``.

    Sections: ``clicks`` (each click's residual against its triangulated point and the label), ``keypoints``
    (views, widest ray angle, ray distances, covariance axes, Horn residual), ``horn`` (RMS, chi-square test),
    ``uncertainty`` (Monte Carlo), ``leave_one_out``, ``frames`` (predicted sigma, appearance, flags),
    ``flagged`` (``no_camera_pose``, ``marker_unreliable``, ``object_moved``, ``clicked_frame_inconsistent``)
    and ``next_frame`` (with a ranking).
    """
    from scipy.stats import chi2

    scene = scene if isinstance(scene, io.BopScene) else io.BopScene(scene)
    cams = scene.cameras
    tri = labels.triangulation
    idx, Q, covs = tri.stacked()
    T = labels.T_marker_obj
    # Clicks: residual against the triangulated point and against the label (after Horn).
    click_rows = []
    for f, kps in labels.clicks.frames.items():
        i = labels.index(f)
        for k, uv in kps.items():
            row = {"frame": int(f), "keypoint": int(k), "label_px": float(np.linalg.norm(labels.keypoints[i, k] - uv))}
            if int(k) in tri.points:
                tk = tri.points[int(k)]
                row["triangulation_px"] = float(tk.reprojection_px[tk.frames.index(int(f))])
            click_rows.append(row)
    lab_px = np.array([r["label_px"] for r in click_rows])
    resid = transform_points(T, labels.model_keypoints[idx]) - Q
    kp_rows = {}
    chi = 0.0
    for j, k in enumerate(idx):
        tk = tri.points[int(k)]
        ev = np.sqrt(np.maximum(np.linalg.eigvalsh(tk.covariance), 0))
        chi += float(resid[j] @ np.linalg.solve(tk.covariance, resid[j]))
        kp_rows[str(int(k))] = {"n_views": len(tk.frames), "frames": tk.frames,
                                "widest_ray_angle_deg": tk.widest_angle_deg,
                                "ray_distance_mm": (1000 * tk.ray_distances).round(3).tolist(),
                                "sigma_axes_mm": (1000 * ev).round(3).tolist(),
                                "horn_residual_mm": float(1000 * np.linalg.norm(resid[j]))}
    dof = max(3 * len(idx) - 6, 1)
    horn_rep = {"rms_mm": float(1000 * np.sqrt(np.mean(np.sum(resid**2, axis=1)))), "chi2": chi, "dof": dof,
                "p_value": float(chi2.sf(chi, dof)), "consistent": bool(chi2.sf(chi, dof) >= 1e-3),
                "note": "chi-square of the Horn residuals against the triangulation covariances (click noise only)"}
    mc = monte_carlo_uncertainty(labels, cams, sigma_px, marker_sigma_deg, marker_sigma_mm, n_mc, seed, min_angle_deg)
    loo = _leave_one_out(labels, cams, sigma_px, min_angle_deg)
    marker_why = _marker_unreliable(scene, max_marker_reproj_px)
    F = len(labels.frame_ids)
    if check_appearance and mesh is not None:
        app = appearance_scores(scene, labels, mesh, seed=seed)
        moved = _moved_frames(labels, app)
    else:
        app = None
        moved = np.zeros(F, dtype=bool)
    frames, unreliable = {}, []
    for i, f in enumerate(labels.frame_ids):
        f = int(f)
        flags = []
        why = marker_why.get(f)
        if why:
            flags.append("marker_unreliable")
            unreliable.append(f)
        if loo.get(f, {}).get("inconsistent"):
            flags.append("clicked_frame_inconsistent")
        if moved[i]:
            flags.append("object_moved")
        rec = {"predicted_sigma_px": round(float(mc["sigma_px"][i]), 4), "n_visible": int(labels.visible[i].sum()),
               "flags": flags}
        if why:
            rec["marker"] = why
        if app is not None:
            for key in ("score", "peak_z", "best_shift_px", "free_space"):
                v = float(app[key][i])
                rec[key] = None if not np.isfinite(v) else round(v, 4)
            rec["appearance_points"] = int(app["n_points"][i])
            rec["appearance_confirmed"] = bool(app["confirmed"][i])
        frames[str(f)] = rec
    flagged_out = set(unreliable) | {int(f) for f in labels.frame_ids[moved]}
    ranking = next_frame_to_annotate(labels, cams, sigma_px, exclude=sorted(flagged_out))
    sig = mc["sigma_px"]
    report = {
        "obj_id": labels.obj_id,
        "T_marker_obj": {"R": T[:3, :3].reshape(-1).tolist(), "t_mm": (1000 * T[:3, 3]).tolist()},
        "settings": {"sigma_px": sigma_px, "marker_sigma_deg": marker_sigma_deg, "marker_sigma_mm": marker_sigma_mm,
                     "n_mc": n_mc, "seed": seed, "min_ray_angle_deg": min_angle_deg,
                     "self_occlusion_eps_mm": 1000 * SELF_OCCLUSION_EPS, "depth_tol_mm": 1000 * DEPTH_TOL},
        "n_frames_labelled": F,
        "clicks": {"n_frames": len(labels.clicks.frames), "n_clicks": labels.clicks.n_clicks(),
                   "label_px_median": float(np.median(lab_px)), "label_px_max": float(lab_px.max()),
                   "rows": click_rows},
        "keypoints": kp_rows,
        "skipped_keypoints": {str(k): v for k, v in tri.skipped.items()},
        "horn": horn_rep,
        "uncertainty": {"method": "monte carlo over click noise and marker-pose error", "n_samples": mc["n_samples"],
                        "T_marker_obj_sigma_mm": mc["pose_sigma_mm"], "T_marker_obj_sigma_deg": mc["pose_sigma_deg"],
                        "sigma_px_median": float(np.median(sig)), "sigma_px_p95": float(np.percentile(sig, 95))},
        "leave_one_out": {str(k): v for k, v in loo.items()},
        "frames": frames,
        "flagged": {"no_camera_pose": labels.no_pose, "marker_unreliable": unreliable,
                    "object_moved": [int(f) for f in labels.frame_ids[moved]],
                    "clicked_frame_inconsistent": [f for f, v in loo.items() if v.get("inconsistent")]},
        "next_frame": {"frame": ranking[1]["frame"] if len(ranking) > 1 else None,
                       "sigma_px_now": ranking[0]["sigma_px_after"], "ranking": ranking[1:],
                       "method": "first-order: one more ray per visible triangulated keypoint"},
        "object_moved_method": ("appearance: surface colors from the clicked frames compared in every frame at the "
                                "label and at shifted positions; depth: free-space violations; combined over time "
                                "as the one stretch of frames, holding the clicked ones, that best explains them")
                               if app is not None else "not checked (no mesh)",
    }
    labels.report = report
    return report
