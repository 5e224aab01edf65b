"""Few clicks -> ``T_marker_obj`` -> labels for every frame of a video (the paper's Section III-C, Fig. 4).

1. keypoints clicked in a few frames are triangulated in the marker frame (Eq. 3, :mod:`.triangulation`);
2. Horn's method fits the model keypoints to them: ``T_marker_obj`` (:func:`helpers.core.procrustes.horn`);
3. every frame with a camera pose gets ``T_cam_obj = T_cam_marker @ T_marker_obj``, all 2D keypoints, the box
   of the projected model vertices (:func:`propagate`, :func:`bbox_batch`) and the convex hull of the
   projected vertices as mask (``mask_hull/``), written as a BOP scene by :func:`write_labels`.

Beyond the paper, each in its own module and marked where it enters: the pose refined on the clicks
(``refine=True``, :mod:`.refinement`), each keypoint's visibility and the exact masks ``mask/``, ``mask_visib/``
(:mod:`.visibility`), ``label_report.json`` (:mod:`.label_report`) and ``coco_keypoints.json`` (:mod:`.coco_export`).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from ..core import io
from ..core.geometry import project_points, stack_dists, transform_points
from ..core.masks import bbox_xywh, hull_mask, mask_bbox
from ..core.procrustes import horn
from .coco_export import write_coco_keypoints
from .refinement import refine_T_marker_obj
from .triangulation import MIN_RAY_ANGLE_DEG, ClickTriangulation, triangulate_clicks
from .triangulation_quality import check_clicked_keypoints
from .visibility import MeshCaster, exact_masks, keypoint_visibility

__all__ = ["LABEL_FILES", "LabelSet", "stack_dists", "propagate", "bbox_batch", "fit_T_marker_obj", "scene_image_size",
           "label_scene", "write_labels"]

#: Files the label step writes (refused without overwrite when any exists).
LABEL_FILES = ("scene_camera.json", "scene_gt.json", "scene_gt_info.json", "scene_kpts.json", "label_report.json",
               "coco_keypoints.json")


# --------------------------------------------------------------------------- clicks -> T_marker_obj


def fit_T_marker_obj(clicks, cameras: Mapping[int, io.Camera], model_keypoints, sigma_px: float = 2.0,
                     image_size: tuple[int, int] | None = None, min_angle_deg: float = MIN_RAY_ANGLE_DEG):
    """Triangulate the clicks and fit the model keypoints (N, 3) m to them with Horn's method.

    ``clicks``: ``io.Clicks`` or frame id -> {keypoint index: (u, v)}; ``cameras``: frame id -> Camera.
    Returns ``T_marker_obj`` (4, 4) and the ClickTriangulation (keypoints with < 2 views or parallel rays in
    ``skipped``). Raises ValueError naming the frame / keypoint for clicks on frames without a pose, keypoint
    indices outside the model, clicks outside the image, or fewer than 3 (or collinear) triangulated keypoints.
    """
    frames = clicks.frames if hasattr(clicks, "frames") else clicks
    P_model = np.asarray(model_keypoints, dtype=np.float64)
    check_clicked_keypoints(frames, cameras, P_model.shape[0])  # beyond the paper: frames and keypoints exist
    T_by, Ks = {f: c.T_cam_marker for f, c in cameras.items()}, {f: c.K for f, c in cameras.items()}
    tri = triangulate_clicks(frames, T_by, Ks, {f: c.dist for f, c in cameras.items()}, sigma_px=sigma_px,
                             min_angle_deg=min_angle_deg, image_size=image_size, strict=False)
    idx, Q, _ = tri.stacked()
    if idx.size < 3:
        why = "; ".join(tri.skipped.values()) or "too few keypoints clicked"
        raise ValueError(f"only {idx.size} keypoints could be triangulated ({idx.tolist()}); Horn's method needs "
                         f"at least 3 non-collinear ones. {why}")
    try:
        T = horn(P_model[idx], Q)
    except ValueError as e:
        raise ValueError(f"triangulated keypoints {idx.tolist()}: {e}") from None
    return T, tri


# --------------------------------------------------------------------------- projection, batched over frames


def propagate(T_marker_obj, T_cam_marker: np.ndarray, points_obj, K, dist=None):
    """Project object-frame points into many frames: ``T_cam_obj = T_cam_marker @ T_marker_obj``.

    ``T_marker_obj`` (4, 4), ``T_cam_marker`` (F, 4, 4), ``points_obj`` (N, 3) m, ``K`` (3, 3) or (F, 3, 3),
    ``dist`` None, (n,) or (F, n) (:func:`stack_dists`). Returns ``uv`` (F, N, 2) px (NaN behind the camera),
    ``P_cam`` (F, N, 3) m and ``T_cam_obj`` (F, 4, 4).
    """
    T_cam_obj = np.asarray(T_cam_marker, dtype=np.float64) @ np.asarray(T_marker_obj, dtype=np.float64)
    P_cam = transform_points(T_cam_obj, points_obj)
    return project_points(P_cam, K, dist, behind="nan"), P_cam, T_cam_obj


def bbox_batch(T_cam_obj: np.ndarray, vertices: np.ndarray, K, dist=None) -> np.ndarray:
    """(F, 4) x, y, w, h of the projected ``vertices`` (N, 3) in F frames (the paper's box; not clipped).

    Pass the mesh's convex-hull vertices: the extremes of a projected convex set are attained at its vertices
    (exactly for a pinhole; to well under a pixel with a lens's distortion across one hull edge).
    """
    uv = project_points(transform_points(T_cam_obj, vertices), K, dist, behind="nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames (behind the camera) give NaN boxes
        lo, hi = np.nanmin(uv, axis=1), np.nanmax(uv, axis=1)
    out = np.concatenate([lo, hi - lo], axis=1)
    out[~np.isfinite(out).all(axis=1)] = -1.0
    return out


# --------------------------------------------------------------------------- the label set


@dataclass
class LabelSet:
    """Labels of one object in every frame with a camera pose.

    ``frame_ids`` (F,), ``T_cam_obj`` (F, 4, 4), ``keypoints`` (F, N, 2) px, ``visible`` (F, N) bool,
    ``bbox_obj`` (F, 4) x, y, w, h of the projected model vertices (unclipped, BOP), ``T_marker_obj`` (4, 4),
    ``triangulation``, ``no_pose`` (frames of the scene without a camera pose, not labelled),
    ``T_marker_obj_horn`` (Horn's fit; equals ``T_marker_obj`` unless ``refined``).
    """

    obj_id: int
    T_marker_obj: np.ndarray
    frame_ids: np.ndarray
    T_cam_marker: np.ndarray
    T_cam_obj: np.ndarray
    keypoints: np.ndarray
    visible: np.ndarray
    bbox_obj: np.ndarray
    image_size: tuple[int, int]
    triangulation: ClickTriangulation
    clicks: io.Clicks
    model_keypoints: np.ndarray
    no_pose: list[int] = field(default_factory=list)
    report: dict = field(default_factory=dict)
    T_marker_obj_horn: np.ndarray | None = None
    refined: bool = False

    def index(self, fid: int) -> int:
        hit = np.flatnonzero(self.frame_ids == int(fid))
        if hit.size == 0:
            raise ValueError(f"frame {fid} is not labelled (no camera pose or not in the scene)")
        return int(hit[0])

    def subset(self, keep: np.ndarray) -> LabelSet:
        """The labels of the frames ``keep`` (F,) bool (or indices); the pose and the clicks are shared."""
        return replace(self, frame_ids=self.frame_ids[keep], T_cam_marker=self.T_cam_marker[keep],
                       T_cam_obj=self.T_cam_obj[keep], keypoints=self.keypoints[keep], visible=self.visible[keep],
                       bbox_obj=self.bbox_obj[keep])


def scene_image_size(scene, image_size=None) -> tuple[int, int]:
    """(width, height): ``image_size`` when given, else that of the scene's first readable rgb/ image."""
    if image_size is not None:
        return int(image_size[0]), int(image_size[1])
    for fid in scene.frame_ids:
        p = scene.rgb_path(fid)
        if p.is_file():
            img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            if img is not None:
                return int(img.shape[1]), int(img.shape[0])
    raise ValueError(f"{scene.root}: no readable rgb/ image to take the image size from; pass image_size")


def as_clicks(clicks) -> io.Clicks:
    """``io.Clicks`` from itself, a click file, or a dict frame id -> {keypoint index: (u, v) px}."""
    if isinstance(clicks, io.Clicks):
        return clicks
    if isinstance(clicks, (str, Path)):
        return io.read_clicks(clicks)
    return io.Clicks(obj_id=1, frames={int(f): {int(k): np.asarray(uv, float) for k, uv in kps.items()}
                                       for f, kps in dict(clicks).items()})


def label_scene(scene, clicks, keypoints: io.Keypoints, mesh=None, *, sigma_px: float = 2.0,
                occlusion: bool = True, image_size: tuple[int, int] | None = None,
                min_angle_deg: float = MIN_RAY_ANGLE_DEG, caster: MeshCaster | None = None,
                refine: bool = True, frames: Sequence[int] | None = None) -> LabelSet:
    """Labels (a LabelSet) for every frame of ``scene`` (a ``io.BopScene`` or its folder) from a few clicks.

    The scene's scene_camera.json carries ``T_cam_marker``; ``clicks`` is ``io.Clicks``, a click-file path or
    frame id -> {keypoint index: (u, v)}; ``mesh`` (metres, or None) gives the box (projected vertices) and
    self-occlusion, else the box is that of the keypoints. ``sigma_px``: the assumed click noise for the
    covariances; ``occlusion``: test self-occlusion (mesh) and scene occlusion (depth, where present);
    ``refine``: after Horn (the paper) refine the pose on the clicks, False gives the paper's method alone;
    ``frames``: label only these frame ids (one segment of a video, :mod:`.segments`), default every frame.
    """
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    clicks = as_clicks(clicks)
    size = scene_image_size(scene, image_size)
    P_model = np.asarray(keypoints.points, dtype=np.float64)
    T_horn, tri = fit_T_marker_obj(clicks, scene.cameras, P_model, sigma_px, size, min_angle_deg)
    # Beyond the paper: refine Horn's pose on the clicks (refinement).
    T_marker_obj = refine_T_marker_obj(T_horn, clicks, scene.cameras, P_model) if refine else T_horn
    todo = scene.frame_ids if frames is None else [f for f in scene.frame_ids if f in {int(g) for g in frames}]
    fids = np.array([f for f in todo if scene.cameras[f].T_cam_marker is not None], dtype=int)
    no_pose = [int(f) for f in todo if scene.cameras[f].T_cam_marker is None]
    if fids.size == 0:
        where = "" if frames is None else " among the frames to label"
        raise ValueError(f"{scene.root}/scene_camera.json has no frame with a camera pose (cam_R_w2c/cam_t_w2c)"
                         f"{where}")
    T_cm = np.stack([scene.cameras[f].T_cam_marker for f in fids])
    Ks = np.stack([scene.cameras[f].K for f in fids])
    D = stack_dists([scene.cameras[f].dist for f in fids])
    uv, _, T_co = propagate(T_marker_obj, T_cm, P_model, Ks, D)
    if mesh is not None and caster is None:
        caster = MeshCaster(mesh)
    bbox = bbox_batch(T_co, caster.hull_vertices if caster is not None else P_model, Ks, D)
    depths = None
    if occlusion:
        depths = {i: scene.depth(int(f)) for i, f in enumerate(fids) if scene.has_depth(int(f))}
    vis = keypoint_visibility(caster if occlusion else None, T_co, P_model, uv, size, depths)
    return LabelSet(obj_id=int(keypoints.obj_id), T_marker_obj=T_marker_obj, frame_ids=fids, T_cam_marker=T_cm,
                    T_cam_obj=T_co, keypoints=uv, visible=vis, bbox_obj=bbox, image_size=size, triangulation=tri,
                    clicks=clicks, model_keypoints=P_model, no_pose=no_pose, T_marker_obj_horn=T_horn,
                    refined=bool(refine))


# --------------------------------------------------------------------------- writing


def write_labels(labels: LabelSet, scene, out, mesh=None, *, report: dict | None = None, names=None,
                 overwrite: bool = False, caster: MeshCaster | None = None,
                 drop_flagged: bool = False) -> Path:
    """Write the labels as a complete BOP scene under ``out``: ``scene_camera.json`` (the camera poses used),
    ``scene_gt.json``, ``scene_gt_info.json``, ``scene_kpts.json``, ``mask_hull/`` (the paper's mask), ``mask/`` and
    ``mask_visib/``, ``label_report.json``, ``coco_keypoints.json``, and ``rgb/`` ``depth/`` linked to the source.

    Every frame with a camera pose is written; each scene_gt_info.json row carries ``label_flags`` (the
    report's flags for that frame, e.g. ``object_moved``) so a trainer can drop doubtful frames, or pass
    ``drop_flagged=True`` to leave flagged frames out here. Existing label files are refused (FileExistsError
    naming them) unless ``overwrite``. Without a mesh no masks are written and scene_gt_info's boxes are those
    of the projected keypoints.
    """
    if not isinstance(scene, io.BopScene):
        scene = io.BopScene(scene)
    out = Path(out)
    existing = [str(out / n) for n in LABEL_FILES if (out / n).exists()]
    existing += [str(out / d) for d in ("mask", "mask_visib", "mask_hull")
                 if (out / d).is_dir() and any((out / d).iterdir())]
    if existing and not overwrite:
        raise FileExistsError(f"labels exist: {', '.join(existing)}; pass overwrite=True (--overwrite) to replace them")
    if mesh is not None and caster is None:
        caster = MeshCaster(mesh)
    size = labels.image_size
    cams, gt, info, kpts = {}, {}, {}, {}
    areas = np.zeros(len(labels.frame_ids))
    rep = report if report is not None else labels.report
    frame_flags = {int(k): v.get("flags", []) for k, v in rep.get("frames", {}).items()}
    keep = np.array([not (drop_flagged and frame_flags.get(int(f))) for f in labels.frame_ids], dtype=bool)
    for i, f in enumerate(labels.frame_ids):
        f = int(f)
        if not keep[i]:
            continue
        cam = scene.cameras[f]
        cams[f] = io.Camera(K=cam.K, depth_scale=cam.depth_scale, T_cam_marker=labels.T_cam_marker[i],
                                 dist=cam.dist, extra=dict(cam.extra))
        gt[f] = [io.GTInstance(labels.obj_id, labels.T_cam_obj[i])]
        kp = np.concatenate([labels.keypoints[i], labels.visible[i][:, None].astype(float)], axis=1)
        kpts[f] = [{"obj_id": labels.obj_id, "keypoints": np.nan_to_num(kp, nan=-1.0)}]
        row = {"bbox_obj": [float(v) for v in labels.bbox_obj[i]], "label_flags": list(frame_flags.get(f, []))}
        if caster is not None:
            uv_hull = project_points(transform_points(labels.T_cam_obj[i], caster.hull_vertices), cam.K, cam.dist,
                                     behind="nan")
            hull = hull_mask(uv_hull, size)  # the paper's mask
            # Beyond the paper: the exact silhouette and its visible part (visibility).
            full, visib, exact = exact_masks(caster, labels.T_cam_obj[i], cam.K, cam.dist, size, uv_hull,
                                             scene.depth(f) if scene.has_depth(f) else None)
            for sub, m in (("mask", full), ("mask_visib", visib), ("mask_hull", hull)):
                io.write_image(out / sub / f"{f:06d}_000000.png", m.astype(np.uint8) * 255, overwrite=overwrite)
            row.update(exact)
            row["bbox_hull"] = mask_bbox(hull)
            areas[i] = exact["px_count_visib"]
        else:
            row.update({"bbox_visib": bbox_xywh(labels.keypoints[i][labels.visible[i]], size),
                        "visib_fract": float(labels.visible[i].mean())})
        info[f] = [row]
    io.write_scene_camera(out / "scene_camera.json", cams, overwrite=overwrite)
    io.write_scene_gt(out / "scene_gt.json", gt, overwrite=overwrite)
    io.write_scene_gt_info(out / "scene_gt_info.json", info, overwrite=overwrite)
    io.write_scene_kpts(out / "scene_kpts.json", kpts, overwrite=overwrite)
    write_coco_keypoints(out / "coco_keypoints.json", labels, names, areas, keep, overwrite)  # beyond the paper
    io.write_json(out / "label_report.json", rep, overwrite=overwrite)
    io.link_scene_images(scene.root, out)
    return out
