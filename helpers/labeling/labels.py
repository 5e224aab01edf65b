"""Few clicks -> ``T_marker_obj`` -> labels for every frame of a video (the paper's Section III-C, Fig. 4).

1. keypoints clicked in a few frames are triangulated in the marker frame (Eq. 3, :mod:`.triangulation`);
2. Horn's method fits the model keypoints to them: ``T_marker_obj`` (:func:`fit_T_marker_obj`);
3. every frame with a camera pose gets ``T_cam_obj = T_cam_marker @ T_marker_obj``, all 2D keypoints, the box
   of the projected model vertices (:func:`propagate`, :func:`bbox_batch`) and the convex hull of the
   projected vertices as mask (``mask_hull/``), written as a BOP scene by :func:`write_labels`.

:func:`label_scene` and :func:`write_labels` are the paper's method alone. The label step as the pipeline runs
it (:mod:`.full_labels`) adds the extras of this folder: checked clicks, the pose refined on them, each keypoint's
visibility, the exact masks, the label report and COCO keypoints.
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
from .triangulation import triangulate_clicks

__all__ = ["SCENE_FILES", "LabelSet", "stack_dists", "propagate", "bbox_batch", "fit_T_marker_obj", "in_image",
           "hull_vertices", "hull_mask_in_frame", "scene_image_size", "as_clicks", "label_frames", "label_scene",
           "refuse_existing_labels", "keypoint_box_info", "write_mask", "write_label_files", "write_labels"]

#: The BOP files of a scene of labels.
SCENE_FILES = ("scene_camera.json", "scene_gt.json", "scene_gt_info.json", "scene_kpts.json")


# --------------------------------------------------------------------------- clicks -> T_marker_obj


def fit_T_marker_obj(clicks, cameras: Mapping[int, io.Camera], model_keypoints):
    """Triangulate the clicks (Eq. 3) and fit the model keypoints (N, 3) m to them with Horn's method.

    ``clicks``: ``io.Clicks`` or frame id -> {keypoint index: (u, v)}; ``cameras``: frame id -> Camera, with a
    pose in every clicked frame; at least 3 non-collinear keypoints clicked in 2 frames or more.
    Returns ``T_marker_obj`` (4, 4) and the triangulated keypoints: index -> (3,) m in the marker frame.
    """
    points = triangulate_clicks(clicks, {f: c.T_cam_marker for f, c in cameras.items()},
                                {f: c.K for f, c in cameras.items()}, {f: c.dist for f, c in cameras.items()})
    idx = sorted(points)
    P_model = np.asarray(model_keypoints, dtype=np.float64)
    return horn(P_model[idx], np.stack([points[k] for k in idx])), points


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


def in_image(uv: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(...) bool: the pixels ``uv`` (..., 2) are finite and inside the (width, height) image (edges at -0.5)."""
    w, h = image_size
    u, v = uv[..., 0], uv[..., 1]
    return np.isfinite(u) & (u >= -0.5) & (u <= w - 0.5) & (v >= -0.5) & (v <= h - 0.5)


def hull_vertices(mesh) -> np.ndarray:
    """(M, 3) m the vertices of the mesh's convex hull: they give the box and the hull mask of every frame."""
    return np.asarray(mesh.convex_hull.vertices, dtype=np.float64)


def hull_mask_in_frame(T_cam_obj, hull, K, dist, image_size: tuple[int, int]):
    """The paper's mask in one frame: (``uv`` (M, 2) px of the projected ``hull`` vertices (M, 3), NaN behind the
    camera, and their convex hull (H, W) bool)."""
    uv = project_points(transform_points(T_cam_obj, hull), K, dist, behind="nan")
    return uv, hull_mask(uv, image_size)


# --------------------------------------------------------------------------- the label set


@dataclass
class LabelSet:
    """Labels of one object in every frame with a camera pose.

    ``frame_ids`` (F,), ``T_cam_obj`` (F, 4, 4), ``keypoints`` (F, N, 2) px, ``visible`` (F, N) bool,
    ``bbox_obj`` (F, 4) x, y, w, h of the projected model vertices (unclipped, BOP), ``T_marker_obj`` (4, 4),
    ``no_pose`` (frames of the scene without a camera pose, not labelled), ``T_marker_obj_horn`` (Horn's fit;
    equals ``T_marker_obj`` unless ``refined``). From the full label step (:mod:`.full_labels`):
    ``triangulation`` (a ClickTriangulation, :mod:`.triangulation_quality`), ``report`` (the label report).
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
    clicks: io.Clicks
    model_keypoints: np.ndarray
    no_pose: list[int] = field(default_factory=list)
    triangulation: object = None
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


def label_frames(scene: io.BopScene, T_marker_obj, clicks: io.Clicks, keypoints: io.Keypoints, hull=None,
                 image_size: tuple[int, int] | None = None, frames: Sequence[int] | None = None) -> LabelSet:
    """The labels that ``T_marker_obj`` (4, 4) gives every frame of ``scene`` with a camera pose (or of those
    among ``frames``): keypoints, visible where they project into the image, and the box of the projected
    ``hull`` vertices (M, 3) m (:func:`hull_vertices`; None: of the keypoints). ``clicks`` are kept with them."""
    size = scene_image_size(scene, image_size)
    P_model = np.asarray(keypoints.points, dtype=np.float64)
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
    bbox = bbox_batch(T_co, hull if hull is not None else P_model, Ks, D)
    return LabelSet(obj_id=int(keypoints.obj_id), T_marker_obj=T_marker_obj, frame_ids=fids, T_cam_marker=T_cm,
                    T_cam_obj=T_co, keypoints=uv, visible=in_image(uv, size), bbox_obj=bbox, image_size=size,
                    clicks=clicks, model_keypoints=P_model, no_pose=no_pose, T_marker_obj_horn=T_marker_obj)


def label_scene(scene, clicks, keypoints: io.Keypoints, mesh=None,
                image_size: tuple[int, int] | None = None) -> LabelSet:
    """The paper's labels (a LabelSet) for every frame of ``scene`` (a ``io.BopScene`` or its folder) with a pose.

    The scene's scene_camera.json carries ``T_cam_marker``; ``clicks`` is ``io.Clicks``, a click-file path or
    frame id -> {keypoint index: (u, v)}; ``keypoints`` the model's; ``mesh`` (metres, or None) gives the box
    (projected hull vertices), else the box is that of the keypoints.
    """
    scene = scene if isinstance(scene, io.BopScene) else io.BopScene(scene)
    clicks = as_clicks(clicks)
    T_marker_obj, _ = fit_T_marker_obj(clicks, scene.cameras, keypoints.points)
    hull = hull_vertices(mesh) if mesh is not None else None
    return label_frames(scene, T_marker_obj, clicks, keypoints, hull, image_size)


# --------------------------------------------------------------------------- writing


def refuse_existing_labels(out: Path, files: Sequence[str], folders: Sequence[str], overwrite: bool) -> None:
    """FileExistsError naming them where any of ``files`` or a non-empty one of ``folders`` is in ``out``, unless
    ``overwrite``."""
    existing = [str(out / n) for n in files if (out / n).exists()]
    existing += [str(out / d) for d in folders if (out / d).is_dir() and any((out / d).iterdir())]
    if existing and not overwrite:
        raise FileExistsError(f"labels exist: {', '.join(existing)}; pass overwrite=True (--overwrite) to replace them")


def keypoint_box_info(labels: LabelSet, i: int) -> dict:
    """scene_gt_info.json's ``bbox_visib`` and ``visib_fract`` of frame index ``i`` from its visible keypoints."""
    vis = labels.visible[i]
    return {"bbox_visib": bbox_xywh(labels.keypoints[i][vis], labels.image_size), "visib_fract": float(vis.mean())}


def write_mask(out: Path, folder: str, fid: int, mask: np.ndarray, overwrite: bool = False) -> Path:
    """Write ``mask`` (H, W) bool as ``out/folder/<fid>_000000.png`` (BOP: the scene's first instance)."""
    return io.write_image(out / folder / f"{fid:06d}_000000.png", mask.astype(np.uint8) * 255, overwrite=overwrite)


def write_label_files(labels: LabelSet, scene: io.BopScene, out: Path, info: Mapping[int, list[dict]],
                      overwrite: bool = False) -> None:
    """Write the frames of ``info`` (frame id -> [its scene_gt_info.json row]) as a BOP scene: :data:`SCENE_FILES`
    (the camera poses used, the object's pose, ``info``, the keypoints with their visibility) and ``rgb/``
    ``depth/`` linked to the source."""
    cams, gt, kpts = {}, {}, {}
    for i, f in enumerate(labels.frame_ids):
        f = int(f)
        if f not in info:
            continue
        cam = scene.cameras[f]
        cams[f] = io.Camera(K=cam.K, depth_scale=cam.depth_scale, T_cam_marker=labels.T_cam_marker[i],
                            dist=cam.dist, extra=dict(cam.extra))
        gt[f] = [io.GTInstance(labels.obj_id, labels.T_cam_obj[i])]
        kp = np.concatenate([labels.keypoints[i], labels.visible[i][:, None].astype(float)], axis=1)
        kpts[f] = [{"obj_id": labels.obj_id, "keypoints": np.nan_to_num(kp, nan=-1.0)}]
    io.write_scene_camera(out / "scene_camera.json", cams, overwrite=overwrite)
    io.write_scene_gt(out / "scene_gt.json", gt, overwrite=overwrite)
    io.write_scene_gt_info(out / "scene_gt_info.json", info, overwrite=overwrite)
    io.write_scene_kpts(out / "scene_kpts.json", kpts, overwrite=overwrite)
    io.link_scene_images(scene.root, out)


def write_labels(labels: LabelSet, scene, out, mesh=None, *, overwrite: bool = False) -> Path:
    """Write the paper's labels as a BOP scene under ``out``: :data:`SCENE_FILES` and, with a mesh, ``mask_hull/``
    (the convex hull of the projected vertices), and ``rgb/`` ``depth/`` linked to the source.

    scene_gt_info.json rows: ``bbox_obj``, ``bbox_visib`` and ``visib_fract`` of the keypoints in the image and,
    with a mesh, ``bbox_hull`` (the hull mask's box). Existing label files are refused (FileExistsError naming
    them) unless ``overwrite``.
    """
    scene = scene if isinstance(scene, io.BopScene) else io.BopScene(scene)
    out = Path(out)
    refuse_existing_labels(out, SCENE_FILES, ("mask_hull",), overwrite)
    hull = hull_vertices(mesh) if mesh is not None else None
    info = {}
    for i, f in enumerate(labels.frame_ids):
        f = int(f)
        row = {"bbox_obj": [float(v) for v in labels.bbox_obj[i]], **keypoint_box_info(labels, i)}
        if hull is not None:
            cam = scene.cameras[f]
            _, m = hull_mask_in_frame(labels.T_cam_obj[i], hull, cam.K, cam.dist, labels.image_size)
            write_mask(out, "mask_hull", f, m, overwrite)
            row["bbox_hull"] = mask_bbox(m)
        info[f] = [row]
    write_label_files(labels, scene, out, info, overwrite)
    return out
