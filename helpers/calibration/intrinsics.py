"""Camera calibration from checkerboard images: stage 1 of the pipeline (Zhang's method, as OpenCV runs it).

Detect the board's inner corners in every image (``cv2.findChessboardCornersSB``, ``cv2.findChessboardCorners``
as a fallback, refined by ``cv2.cornerSubPix``), pair them with the board's object points and solve
``cv2.calibrateCamera`` for ``K`` (3, 3) px and the distortion coefficients; a status for every image and the RMS
reprojection error of every view. Beyond the paper, in their own modules: the canonical corner order
(:mod:`.board_orientation`), ChArUco boards (:mod:`.charuco`), flags by name, the cornerSubPix window and outlier
views (:mod:`.calibration_options`), coverage warnings (:mod:`.coverage`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from ..core.camera import Camera
from ..core.geometry import as_camera_matrix, as_dist
from .board import IMAGE_SUFFIXES, board_object_points, parse_pattern, to_gray
from .board_orientation import canonical_corner_order
from .calibration_options import calib_flags, clamped_subpix_window, min_views_for, reject_outlier_view
from .charuco import charuco_view
from .coverage import calibration_warnings

__all__ = ["ViewDetection", "CalibrationResult", "detect_chessboard", "list_images", "detect_views",
           "reprojection_errors", "view_rms", "calibrate_views", "calibrate"]

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)


# --------------------------------------------------------------------------- corners


def detect_chessboard(image, pattern=(9, 6), method: str = "auto", subpix_win: int | None = 11,
                      first_square: str | None = "black", clamp_window: bool = True):
    """Find a checkerboard's inner corners; returns (corners (N, 2) float64 or None, method used).

    ``method``: "sb" (cv2.findChessboardCornersSB), "classic" (cv2.findChessboardCorners) or "auto" (SB, then
    classic). cv2.cornerSubPix refines them in a half-window of ``subpix_win`` px (OpenCV's sample: 11), shrunk on
    small boards to stay clear of the neighbouring corners unless ``clamp_window`` is False (None: SB corners
    unrefined). With ``first_square``, the corners come in the canonical order (``canonical_corner_order``).
    """
    cols, rows = parse_pattern(pattern)
    if method not in ("auto", "sb", "classic"):
        raise ValueError(f"method must be 'auto', 'sb' or 'classic'; got {method!r}")
    g = to_gray(image)
    detectors = {"sb": (cv2.findChessboardCornersSB,
                        cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY),
                 "classic": (cv2.findChessboardCorners, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)}
    for used in ("sb", "classic") if method == "auto" else (method,):
        find, flags = detectors[used]
        ok, c = find(g, (cols, rows), flags=flags)
        if ok and c is not None:
            break
    else:
        return None, None
    corners = c.reshape(-1, 2).astype(np.float64)
    win = subpix_win if subpix_win is not None else (5 if used == "classic" else None)
    if win is not None:
        w = clamped_subpix_window(corners, pattern, int(win)) if clamp_window else int(win)  # beyond the paper
        c32 = corners.astype(np.float32).reshape(-1, 1, 2)
        corners = cv2.cornerSubPix(g, c32, (w, w), (-1, -1), _SUBPIX_CRITERIA).reshape(-1, 2).astype(np.float64)
    if first_square is not None:
        corners, _, _ = canonical_corner_order(g, corners, pattern, first_square)  # beyond the paper
    return corners, used


# --------------------------------------------------------------------------- a folder of views


@dataclass
class ViewDetection:
    """One calibration image: ``status`` "found", "no_board", "unreadable", "wrong_size", then "used" or
    "rejected"; ``corners`` (N, 2) px, ``object_points`` (N, 3) m, ``ids`` (N,) for ChArUco, ``rms`` px."""

    name: str
    status: str
    reason: str = ""
    corners: np.ndarray | None = None
    object_points: np.ndarray | None = None
    ids: np.ndarray | None = None
    method: str | None = None
    rms: float | None = None


def list_images(images) -> list[Path]:
    """The image files of a folder (by name) or a list of paths; FileNotFoundError if there are none."""
    if isinstance(images, (str, Path)):
        root = Path(images)
        if not root.is_dir():
            raise FileNotFoundError(f"image folder {root} does not exist")
        paths = sorted(p for p in root.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not paths:
            raise FileNotFoundError(f"{root} holds no image files ({', '.join(IMAGE_SUFFIXES)})")
        return paths
    paths = [Path(p) for p in images]
    if not paths:
        raise FileNotFoundError("no image paths given")
    return paths


def detect_views(images, pattern=(9, 6), square: float = 0.025, charuco=None, method: str = "auto",
                 subpix_win: int | None = 11, first_square: str = "black", clamp_window: bool = True,
                 progress: bool = False):
    """Detect the board in every image of a folder or list of paths; returns (views, image_size (w, h)).

    The first readable image fixes the size; an unreadable file or one of another size gets a status instead of
    stopping the run. ``charuco``: a cv2.aruco.CharucoBoard (``pattern``/``square`` ignored). Raises ValueError
    when no image can be read or the board is found in none.
    """
    paths = list_images(images)
    if charuco is None:
        obj = board_object_points(pattern, square)
        cols, rows = parse_pattern(pattern)
    views, size = [], None
    for p in tqdm(paths, desc="board detection", disable=not progress):
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) if p.is_file() else None
        if img is None:
            views.append(ViewDetection(p.name, "unreadable", f"{p} could not be read as an image"))
            continue
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
        elif (w, h) != size:
            views.append(ViewDetection(p.name, "wrong_size", f"{p} is {w}x{h}; the first image is {size[0]}x{size[1]}"))
            continue
        if charuco is not None:  # beyond the paper: a ChArUco board (charuco)
            c, P, ids = charuco_view(img, charuco)
            used, what = "charuco", "ChArUco corners (>= 6)"
        else:
            c, used = detect_chessboard(img, pattern, method, subpix_win, first_square, clamp_window)
            P, ids, what = obj.copy(), None, f"{cols}x{rows} checkerboard"
        if c is None:
            views.append(ViewDetection(p.name, "no_board", f"no {what} found in {p}"))
            continue
        views.append(ViewDetection(p.name, "found", "", c, P, ids, used))
    if size is None:
        raise ValueError(f"none of the {len(paths)} image files could be read (first: {paths[0]})")
    if not any(v.status == "found" for v in views):
        what = "ChArUco board" if charuco is not None else f"{cols}x{rows} checkerboard (inner corners)"
        raise ValueError(f"the {what} was found in none of the {len(paths)} images (e.g. {paths[0]}); "
                         f"check the pattern size: it counts inner corners, not squares")
    return views, size


# --------------------------------------------------------------------------- calibration


def reprojection_errors(object_points, image_points, rvec, tvec, K, dist) -> np.ndarray:
    """Pixel distance (N,) between ``image_points`` (N, 2) and the projection of ``object_points`` (N, 3)."""
    P = np.asarray(object_points, dtype=np.float64).reshape(-1, 1, 3)
    uv, _ = cv2.projectPoints(P, np.asarray(rvec, np.float64).reshape(3), np.asarray(tvec, np.float64).reshape(3),
                              as_camera_matrix(K), as_dist(dist))
    return np.linalg.norm(uv.reshape(-1, 2) - np.asarray(image_points, dtype=np.float64).reshape(-1, 2), axis=1)


def view_rms(errors) -> float:
    """RMS (px) of per-point reprojection distances: ``sqrt(mean(e ** 2))``, OpenCV's per-view error."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    if e.size == 0:
        raise ValueError("view_rms needs at least one error")
    return float(np.sqrt(np.mean(e**2)))


def calibrate_views(object_points, image_points, image_size, flags: int = 0):
    """``cv2.calibrateCamera`` on lists of (N_i, 3) object points and (N_i, 2) pixels; returns a dict of
    ``rms`` (px), ``K`` (3, 3), ``dist`` (5,) (or (8,) with CALIB_RATIONAL_MODEL), ``rvecs``/``tvecs`` (V, 3)
    (T_cam_marker of each view) and ``per_view_rms`` (V,) px."""
    if len(object_points) != len(image_points):
        raise ValueError(f"{len(object_points)} object point sets for {len(image_points)} image point sets")
    need = min_views_for(flags)
    if len(object_points) < need:
        raise ValueError(f"calibration with these flags needs at least {need} views; got {len(object_points)}")
    w, h = (int(x) for x in image_size)
    obj = [np.asarray(o, dtype=np.float32).reshape(-1, 1, 3) for o in object_points]
    img = [np.asarray(i, dtype=np.float32).reshape(-1, 1, 2) for i in image_points]
    for k, (o, i) in enumerate(zip(obj, img, strict=True)):
        if o.shape[0] != i.shape[0] or o.shape[0] < 4:
            raise ValueError(f"view {k}: {o.shape[0]} object points for {i.shape[0]} pixels (need >= 4 pairs)")
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, (w, h), np.eye(3), None, flags=flags)
    rvecs = np.asarray(rvecs, dtype=np.float64).reshape(-1, 3)
    tvecs = np.asarray(tvecs, dtype=np.float64).reshape(-1, 3)
    dist = np.asarray(dist, dtype=np.float64).reshape(-1)
    dist = dist[:8] if flags & cv2.CALIB_RATIONAL_MODEL else dist[:5]
    per_view = np.array([view_rms(reprojection_errors(o, i, r, t, K, dist))
                         for o, i, r, t in zip(obj, img, rvecs, tvecs, strict=True)])
    return {"rms": float(rms), "K": np.asarray(K, dtype=np.float64), "dist": dist, "rvecs": rvecs,
            "tvecs": tvecs, "per_view_rms": per_view}


@dataclass
class CalibrationResult:
    """A calibration and its report: ``K`` (3, 3) px, ``dist``, ``rms`` px over the used views, ``image_size``
    (w, h), ``views`` (every image's ViewDetection), ``rvecs``/``tvecs`` (V, 3) of the used views, ``warnings``."""

    K: np.ndarray
    dist: np.ndarray
    rms: float
    image_size: tuple[int, int]
    views: list[ViewDetection]
    rvecs: np.ndarray
    tvecs: np.ndarray
    flags: int = 0
    pattern: tuple[int, int] | None = None
    square: float | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def used(self) -> list[ViewDetection]:
        return [v for v in self.views if v.status == "used"]

    @property
    def per_view_rms(self) -> np.ndarray:
        """RMS reprojection error (px) of each used view, (V,)."""
        return np.array([v.rms for v in self.used])

    def table(self) -> str:
        """The per-view table as text: name, status, corners, RMS px, reason."""
        lines = [f"{'view':<24} {'status':<10} {'corners':>7} {'rms px':>8}  reason"]
        for v in self.views:
            n = 0 if v.corners is None else len(v.corners)
            rms = "" if v.rms is None else f"{v.rms:8.3f}"
            lines.append(f"{v.name:<24} {v.status:<10} {n:>7} {rms:>8}  {v.reason}")
        return "\n".join(lines)

    def to_intrinsics(self) -> Camera:
        """The calibrated Camera; per-view errors and extrinsics in ``extra`` (OpenCV's sample keys)."""
        used = self.used
        extra = {"nframes": float(len(used)), "flags": float(self.flags),
                 "per_view_reprojection_errors": self.per_view_rms.reshape(-1, 1),
                 "extrinsic_parameters": np.concatenate([self.rvecs, self.tvecs], axis=1),
                 "view_names": ",".join(v.name for v in used)}
        if self.pattern is not None:
            extra["board_width"], extra["board_height"] = float(self.pattern[0]), float(self.pattern[1])
        if self.square is not None:
            extra["square_size"] = float(self.square)
        rejected = [f"{v.name}: {v.reason}" for v in self.views if v.status == "rejected"]
        if rejected:
            extra["rejected_views"] = "; ".join(rejected)
        return Camera(K=self.K, dist=self.dist, width=int(self.image_size[0]), height=int(self.image_size[1]),
                      rms=self.rms, extra=extra)


def calibrate(views, image_size, flags=(), reject_outliers: bool = True, pattern=None,
              square=None) -> CalibrationResult:
    """Calibrate from detected views (status "found", or "used"/"rejected" of an earlier calibration, which
    are reconsidered); ``flags``: names (:func:`calib_flags`) or an int.

    ``reject_outliers`` (beyond the paper, :mod:`.calibration_options`): drop the worst view while it is an outlier and
    recalibrate; each dropped view keeps its RMS and the reason.
    """
    flags = calib_flags(flags) if not isinstance(flags, (int, np.integer)) else int(flags)
    views = [ViewDetection(**vars(v)) for v in views]  # never mutate the caller's list
    active = [v for v in views if v.status in ("found", "used", "rejected") and v.corners is not None]
    for v in active:
        v.status, v.reason, v.rms = "found", "", None
    need = min_views_for(flags)
    if len(active) < need:
        raise ValueError(f"the board was found in {len(active)} of {len(views)} images; calibration with these "
                         f"flags needs at least {need} views ({', '.join(v.name for v in views[:5])}...)")
    n_found = len(active)
    while True:
        res = calibrate_views([v.object_points for v in active], [v.corners for v in active], image_size, flags)
        for v, e in zip(active, res["per_view_rms"], strict=True):
            v.rms, v.status = float(e), "used"
        if not (reject_outliers and reject_outlier_view(views, active, need, n_found)):
            break
    return CalibrationResult(K=res["K"], dist=res["dist"], rms=res["rms"], image_size=tuple(int(x) for x in image_size),
                             views=views, rvecs=res["rvecs"], tvecs=res["tvecs"], flags=flags,
                             pattern=None if pattern is None else parse_pattern(pattern), square=square,
                             warnings=calibration_warnings([v.corners for v in active], image_size))
