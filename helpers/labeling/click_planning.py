"""Which frames and keypoints to click, the click tool's state, and simulated clicks from ground truth.

The paper chooses the annotated frames by hand ("viewpoints distinct but at least 6 common keypoints visible
in all frames", Section IV-A). :func:`choose_click_frames` makes that choice by the label error it predicts;
:class:`ClickSession` is the notebook's click tool (which frame and keypoint come next, the clicks so far, undo,
save); :func:`simulate_clicks` clicks like a careful annotator from a scene's ground truth.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..core import io
from ..core.geometry import invert_T, project_points, transform_points
from .ground_truth import ground_truth_pose
from .labels import scene_image_size
from .uncertainty import pixel_sigma, pose_jacobians
from .visibility import MeshCaster, keypoint_visibility

__all__ = ["simulate_clicks", "choose_click_frames", "ClickSession"]


def simulate_clicks(scene, keypoints: io.Keypoints, frames: Sequence[int], kp_indices: Sequence[int],
                    noise_px: float = 2.0, seed: int = 0, obj_id: int | None = None) -> io.Clicks:
    """Clicks a careful annotator would make: the ground-truth projection of each keypoint plus noise.

    ``scene`` (BopScene or folder) has scene_gt.json; ``frames``, ``kp_indices`` say what to click; ``noise_px``
    the standard deviation (px) of isotropic Gaussian noise (``seed``). Returns io.Clicks with
    ``frames[f][k] = uv`` (on the images as captured, lens distortion included).
    """
    scene = scene if isinstance(scene, io.BopScene) else io.BopScene(scene)
    obj_id = int(keypoints.obj_id if obj_id is None else obj_id)
    rng = np.random.default_rng(seed)
    P = np.asarray(keypoints.points)[list(kp_indices)]
    out: dict[int, dict[int, np.ndarray]] = {}
    for fid in frames:
        T = ground_truth_pose(scene, fid, obj_id)
        if T is None:
            raise ValueError(f"frame {fid} has no ground truth of obj_id {obj_id}")
        cam = scene.cameras[int(fid)]
        uv = project_points(transform_points(T, P), cam.K, cam.dist) + rng.normal(0.0, noise_px, (len(P), 2))
        out[int(fid)] = {int(k): uv[i] for i, k in enumerate(kp_indices)}
    return io.Clicks(obj_id=obj_id, frames=out)


def _choose_by_uncertainty(vis, P, n, n_kp, sigma_px, max_combos, T_cam_obj, Ks, start=None):
    """The frames and keypoints (indices) with the smallest predicted label error (:func:`choose_click_frames`), or
    None. The object frame stands in for the marker frame (ground-truth ``T_cam_obj`` as camera poses). Exhaustive
    up to ``max_combos`` frame combinations, else single-frame swaps from ``start`` (None without one), keypoints
    by farthest-point sampling."""
    m = len(T_cam_obj)
    G = pose_jacobians(T_cam_obj, Ks, np.eye(4), P)  # (m, K, 2, 6)
    info_fk = np.einsum("fkai,fkaj->fkij", G, G)  # (m, K, 6, 6), per px^2
    eval_sel = np.linspace(0, m - 1, min(m, 60)).round().astype(int)
    G_eval = G[eval_sel]

    def predicted(info):
        return float(np.mean(pixel_sigma(G_eval, sigma_px**2 * np.linalg.pinv(info))))

    def score(c, all_subsets=True):
        common = np.flatnonzero(np.logical_and.reduce(vis[c]))
        if common.size < n_kp:
            return np.inf, None
        per_kp = info_fk[c].sum(axis=0)  # (K, 6, 6)
        if all_subsets and math.comb(common.size, n_kp) <= 30:
            subsets = [list(s) for s in itertools.combinations(common.tolist(), n_kp)]
        else:
            subsets = [_farthest(P, common, n_kp)]
        return min(((predicted(per_kp[ks].sum(axis=0)), ks) for ks in subsets), key=lambda t: t[0])

    if math.comb(m, n) <= max_combos:
        best, best_err = None, np.inf
        for combo in itertools.combinations(range(m), n):
            e, ks = score(list(combo))
            if e < best_err:
                best, best_err = (list(combo), ks), e
        return best
    if start is None:
        return None
    # Too many combinations: improve a start set by swapping one frame at a time while the error drops.
    c = list(start)
    err = score(c, all_subsets=False)[0]
    for _ in range(3):
        improved = False
        for j in range(n):
            for alt in range(m):
                if alt in c:
                    continue
                trial = c[:j] + [alt] + c[j + 1:]
                e = score(trial, all_subsets=False)[0]
                if e < err:
                    c, err, improved = trial, e, True
        if not improved:
            break
    e, ks = score(c)
    return (c, ks) if ks is not None else None


def _farthest(P: np.ndarray, idx: np.ndarray, n: int) -> list[int]:
    """``n`` of the keypoints ``idx`` spread out in 3D (farthest-point sampling from the most outlying)."""
    pts = P[idx]
    pick = [int(np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))]
    while len(pick) < n:
        dmin = np.linalg.norm(pts[:, None] - pts[pick][None], axis=2).min(axis=1)
        pick.append(int(np.argmax(dmin)))
    return [int(idx[i]) for i in pick]


def _spread_frames(ang: np.ndarray, vis: np.ndarray, n: int, n_kp: int):
    """Greedy farthest-point choice of n frames by view angle sharing >= n_kp visible keypoints (or None)."""
    m = len(ang)
    best, best_score = None, -1.0
    for start in range(m):
        chosen = [start]
        common = vis[start].copy()
        while len(chosen) < n:
            ok = (vis & common).sum(axis=1) >= n_kp
            ok[chosen] = False
            if not ok.any():
                break
            nxt = int(np.argmax(np.where(ok, ang[:, chosen].min(axis=1), -1.0)))
            chosen.append(nxt)
            common &= vis[nxt]
        if len(chosen) == n:
            sc = ang[np.ix_(chosen, chosen)][np.triu_indices(n, 1)].min()
            if sc > best_score:
                best, best_score = chosen, sc
    return best


def choose_click_frames(scene, keypoints: io.Keypoints, mesh=None, n_frames: int = 5, n_keypoints: int = 6,
                        candidates: Sequence[int] | None = None, obj_id: int | None = None,
                        min_visib_fract: float = 0.3, image_size: tuple[int, int] | None = None,
                        sigma_px: float = 2.0, max_combos: int = 20000) -> tuple[list[int], list[int]]:
    """Pick the frames and keypoints to click: distinct viewpoints, keypoints visible in all (paper, IV-A).
    Returns (frame ids, keypoint indices), both sorted.

    With at most ``max_combos`` frame combinations, every combination (and every keypoint subset of up to 30)
    is scored by the label error it predicts — the first-order pixel error of all model keypoints over the
    candidate frames for the refined pose of :func:`.full_labels.label_scene_full` fitted to ``sigma_px``-noisy
    clicks (ground-truth poses) — and the best is kept: widely spread views and keypoints that pin the rotation. With
    more, a greedy farthest-point choice of viewing directions is improved by single-frame swaps. Chosen
    keypoints are visible in every chosen frame (in the image, not self-occluded, not occluded per
    scene_kpts.json where it exists); frames with ``visib_fract`` < ``min_visib_fract`` are not candidates.
    """
    scene = scene if isinstance(scene, io.BopScene) else io.BopScene(scene)
    obj_id = int(keypoints.obj_id if obj_id is None else obj_id)
    size = scene_image_size(scene, image_size)
    caster = MeshCaster(mesh) if mesh is not None else None
    P = np.asarray(keypoints.points)
    found = []  # per candidate: (frame id, camera centre in the object frame, visible keypoints, T_cam_obj, K)
    for fid in (scene.frame_ids if candidates is None else candidates):
        T = ground_truth_pose(scene, fid, obj_id)
        if T is None or scene.cameras[int(fid)].T_cam_marker is None:
            continue
        inst = [i.obj_id for i in scene.gt[int(fid)]].index(obj_id)
        if scene.gt_info is not None and scene.gt_info.get(int(fid)):
            vf = scene.gt_info[int(fid)][inst].get("visib_fract")
            if vf is not None and vf < min_visib_fract:
                continue
        cam = scene.cameras[int(fid)]
        uv = project_points(transform_points(T, P), cam.K, cam.dist)
        vis = keypoint_visibility(caster, T[None], P, uv[None], size)[0]
        if scene.kpts is not None and scene.kpts.get(int(fid)):
            rows = [r for r in scene.kpts[int(fid)] if r["obj_id"] == obj_id]
            if rows and rows[0]["keypoints"].shape[0] == len(P):
                vis &= rows[0]["keypoints"][:, 2] > 0
        found.append((int(fid), invert_T(T)[:3, 3], vis, T, cam.K))
    if len(found) < n_frames:
        raise ValueError(f"only {len(found)} candidate frames show obj_id {obj_id}; {n_frames} requested")
    cand, centres, vis_sets, T_co, Ks = zip(*found)
    centres, vis_sets = np.array(centres), np.array(vis_sets)
    views = centres / np.linalg.norm(centres, axis=1, keepdims=True)
    ang = np.degrees(np.arccos(np.clip(views @ views.T, -1, 1)))
    many = math.comb(len(cand), n_frames) > max_combos
    start = _spread_frames(ang, vis_sets, n_frames, n_keypoints) if many else None
    pick = _choose_by_uncertainty(vis_sets, P, n_frames, n_keypoints, sigma_px, max_combos, np.array(T_co),
                                  np.array(Ks), start)
    if pick is None:
        raise ValueError(f"no {n_frames} of the {len(cand)} candidate frames share {n_keypoints} visible keypoints; "
                         "ask for fewer frames or keypoints")
    return sorted(cand[i] for i in pick[0]), sorted(pick[1])


class ClickSession:
    """Click ``keypoints`` (indices, in order) in each of ``frames`` (ids, in order) of object ``obj_id``;
    with ``image_size`` (width, height) a click outside the image raises.

    Plain Python, wired by the notebook to matplotlib events (ipympl) or ipywidgets buttons, so the same code
    runs headless (CI feeds it a committed click file) and is tested.
    """

    def __init__(self, frames: Sequence[int], keypoints: Sequence[int], obj_id: int = 1,
                 image_size: tuple[int, int] | None = None):
        if not frames or not keypoints:
            raise ValueError("frames and keypoints to annotate must not be empty")
        self.frames = [int(f) for f in frames]
        self.keypoints = [int(k) for k in keypoints]
        self.obj_id = int(obj_id)
        self.image_size = image_size
        self.clicks: dict[int, dict[int, np.ndarray]] = {}
        self._pos = 0  # index into frames x keypoints
        self._history: list[tuple[int, int, np.ndarray | None]] = []

    @property
    def done(self) -> bool:
        return self._pos >= len(self.frames) * len(self.keypoints)

    @property
    def current(self) -> tuple[int, int] | None:
        """(frame id, keypoint index) to click next, or None when done."""
        if self.done:
            return None
        return self.frames[self._pos // len(self.keypoints)], self.keypoints[self._pos % len(self.keypoints)]

    def click(self, u: float, v: float) -> tuple[int, int] | None:
        """Record a click (u, v) px for the current keypoint and move on; returns what was clicked."""
        if self.done:
            raise ValueError("every keypoint of every frame is annotated; save or undo")
        f, k = self.current
        if self.image_size is not None:
            w, h = self.image_size
            if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
                raise ValueError(f"frame {f} keypoint {k}: click ({u:.1f}, {v:.1f}) is outside the {w}x{h} image")
        self._history.append((f, k, self.clicks.get(f, {}).get(k)))
        self.clicks.setdefault(f, {})[k] = np.array([float(u), float(v)])
        self._pos += 1
        return f, k

    def skip(self) -> tuple[int, int] | None:
        """Move on without a click (the keypoint is not visible in this frame)."""
        if self.done:
            return None
        f, k = self.current
        self._history.append((f, k, self.clicks.get(f, {}).get(k)))
        self.clicks.get(f, {}).pop(k, None)
        self._pos += 1
        return f, k

    def undo(self) -> None:
        """Take back the last click or skip."""
        if not self._history:
            return
        f, k, before = self._history.pop()
        if before is None:
            self.clicks.get(f, {}).pop(k, None)
        else:
            self.clicks.setdefault(f, {})[k] = before
        self._pos -= 1

    def to_clicks(self) -> io.Clicks:
        return io.Clicks(obj_id=self.obj_id, frames={f: dict(v) for f, v in self.clicks.items() if v})

    def save(self, path, overwrite: bool = False) -> Path:
        """Write the click file (GUIDE format). ValueError when nothing is clicked yet (no empty file is written),
        FileExistsError when ``path`` exists unless ``overwrite``."""
        clicks = self.to_clicks()
        if not clicks.frames:
            raise ValueError("nothing to save: no keypoint has been clicked yet")
        return io.write_clicks(path, clicks, overwrite=overwrite)
