"""Camera calibration from checkerboard images: stage 1 of the pipeline (Zhang's method, as OpenCV runs it).

Detect the board's inner corners in every image (``cv2.findChessboardCornersSB``, ``cv2.findChessboardCorners``
as a fallback, refined by ``cv2.cornerSubPix``), pair them with the board's object points and solve
``cv2.calibrateCamera`` for ``K`` (3, 3) px and the distortion coefficients; a status for every image and the RMS
reprojection error of every view. The corners stay in the detector's order. What the pipeline adds (ChArUco
boards, the canonical corner order, a cornerSubPix window clear of the neighbouring corners, flags by name,
outlier views, coverage warnings) is in :mod:`.checked_calibration` and the modules it names.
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

__all__ = ["ViewDetection", "CalibrationResult", "CLASSIC_SUBPIX_WIN", "find_chessboard", "subpix_window",
           "refine_corners", "detect_chessboard", "list_images", "read_view_images", "require_board_found",
           "detect_views", "reprojection_errors", "view_rms", "min_views_for", "calibrate_views", "calibrate"]

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
#: cornerSubPix half-window (px) for the classic detector's corners when none is given: they are pixel-level.
CLASSIC_SUBPIX_WIN = 5


# --------------------------------------------------------------------------- corners


def find_chessboard(gray, pattern=(9, 6), method: str = "auto"):
    """A checkerboard's inner corners as OpenCV's detector returns them, in its order, from a gray (H, W) uint8
    image (:func:`to_gray`); returns (corners (N, 2) float64 px or None, method used).

    ``method``: "sb" (cv2.findChessboardCornersSB), "classic" (cv2.findChessboardCorners) or "auto" (SB, then
    classic).
    """
    cols, rows = parse_pattern(pattern)
    if method not in ("auto", "sb", "classic"):
        raise ValueError(f"method must be 'auto', 'sb' or 'classic'; got {method!r}")
    detectors = {"sb": (cv2.findChessboardCornersSB,
                        cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY),
                 "classic": (cv2.findChessboardCorners, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)}
    for used in ("sb", "classic") if method == "auto" else (method,):
        find, flags = detectors[used]
        ok, c = find(gray, (cols, rows), flags=flags)
        if ok and c is not None:
            return c.reshape(-1, 2).astype(np.float64), used
    return None, None


def subpix_window(subpix_win: int | None, used: str) -> int | None:
    """The cornerSubPix half-window (px) for corners found by ``used`` ("sb" or "classic"): ``subpix_win``; with
    None, SB corners stay unrefined (None) and classic ones get CLASSIC_SUBPIX_WIN."""
    if subpix_win is not None:
        return int(subpix_win)
    return CLASSIC_SUBPIX_WIN if used == "classic" else None


def refine_corners(gray, corners, half_window: int) -> np.ndarray:
    """``cv2.cornerSubPix`` on ``corners`` (N, 2) px in a (2 * half_window + 1) px square window; (N, 2) float64."""
    w = int(half_window)
    c32 = np.asarray(corners, dtype=np.float32).reshape(-1, 1, 2)
    return cv2.cornerSubPix(gray, c32, (w, w), (-1, -1), _SUBPIX_CRITERIA).reshape(-1, 2).astype(np.float64)


def detect_chessboard(image, pattern=(9, 6), method: str = "auto", subpix_win: int | None = 11):
    """Find a checkerboard's inner corners and refine them; returns (corners (N, 2) float64 px or None, method used).

    :func:`find_chessboard`, then cv2.cornerSubPix in a half-window of ``subpix_win`` px (OpenCV's sample: 11;
    None: :func:`subpix_window`). The corners keep the detector's order.
    """
    g = to_gray(image)
    corners, used = find_chessboard(g, pattern, method)
    if corners is None:
        return None, None
    win = subpix_window(subpix_win, used)
    if win is not None:
        corners = refine_corners(g, corners, win)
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


def read_view_images(paths, progress: bool = False):
    """Read each calibration image as gray; yields (path, image (H, W) uint8, None), or (path, None, view) with
    the ViewDetection of a file that cannot be used: "unreadable", or "wrong_size" (the first readable image
    fixes the size), with the reason."""
    size = None
    for p in tqdm(paths, desc="board detection", disable=not progress):
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) if p.is_file() else None
        if img is None:
            yield p, None, ViewDetection(p.name, "unreadable", f"{p} could not be read as an image")
            continue
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
        elif (w, h) != size:
            why = f"{p} is {w}x{h}; the first image is {size[0]}x{size[1]}"
            yield p, None, ViewDetection(p.name, "wrong_size", why)
            continue
        yield p, img, None


def require_board_found(views, size, paths, what: str) -> None:
    """ValueError when none of ``paths`` could be read (``size`` None) or the board (``what``, e.g. "9x6
    checkerboard (inner corners)") was found in none of them."""
    if size is None:
        raise ValueError(f"none of the {len(paths)} image files could be read (first: {paths[0]})")
    if not any(v.status == "found" for v in views):
        raise ValueError(f"the {what} was found in none of the {len(paths)} images (e.g. {paths[0]}); "
                         f"check the pattern size: it counts inner corners, not squares")


def detect_views(images, pattern=(9, 6), square: float = 0.025, method: str = "auto", subpix_win: int | None = 11,
                 progress: bool = False):
    """Detect the checkerboard in every image of a folder or list of paths; returns (views, image_size (w, h)).

    An unreadable file or one of another size gets a status instead of stopping the run
    (:func:`read_view_images`). Raises ValueError when no image can be read or the board is found in none.
    """
    paths = list_images(images)
    obj = board_object_points(pattern, square)
    cols, rows = parse_pattern(pattern)
    views, size = [], None
    for p, img, skipped in read_view_images(paths, progress):
        if img is None:
            views.append(skipped)
            continue
        size = size or (img.shape[1], img.shape[0])
        c, used = detect_chessboard(img, pattern, method, subpix_win)
        if c is None:
            views.append(ViewDetection(p.name, "no_board", f"no {cols}x{rows} checkerboard found in {p}"))
        else:
            views.append(ViewDetection(p.name, "found", "", c, obj.copy(), None, used))
    require_board_found(views, size, paths, f"{cols}x{rows} checkerboard (inner corners)")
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


def min_views_for(flags: int = 0) -> int:
    """Fewest views accepted with ``flags``: each view of a plane pins two constraints on the intrinsics
    (Zhang), so 2 fix fx, fy, cx, cy; 3 keep one to spare, 5 for the 8-coefficient rational model."""
    return 5 if flags & cv2.CALIB_RATIONAL_MODEL else 3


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
    (w, h), ``views`` (every image's ViewDetection), ``rvecs``/``tvecs`` (V, 3) of the used views, ``warnings``
    (:func:`helpers.calibration.calibrate_checked`'s)."""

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


def calibrate(views, image_size, flags: int = 0, pattern=None, square=None) -> CalibrationResult:
    """``cv2.calibrateCamera`` once, from every view with a board: status "found" (or "used"/"rejected" of an
    earlier calibration, which are reconsidered); ``flags`` an int of cv2.CALIB_* flags. The views come back
    "used", each with its RMS px; the caller's list is not modified.
    """
    views = [ViewDetection(**vars(v)) for v in views]
    active = [v for v in views if v.status in ("found", "used", "rejected") and v.corners is not None]
    for v in active:
        v.status, v.reason, v.rms = "found", "", None
    need = min_views_for(flags)
    if len(active) < need:
        raise ValueError(f"the board was found in {len(active)} of {len(views)} images; calibration with these "
                         f"flags needs at least {need} views ({', '.join(v.name for v in views[:5])}...)")
    res = calibrate_views([v.object_points for v in active], [v.corners for v in active], image_size, flags)
    for v, e in zip(active, res["per_view_rms"], strict=True):
        v.rms, v.status = float(e), "used"
    return CalibrationResult(K=res["K"], dist=res["dist"], rms=res["rms"], image_size=tuple(int(x) for x in image_size),
                             views=views, rvecs=res["rvecs"], tvecs=res["tvecs"], flags=flags,
                             pattern=None if pattern is None else parse_pattern(pattern), square=square)
