"""Camera calibration from checkerboard (or ChArUco) images: stage 1 of the pipeline.

Zhang's method through ``cv2.calibrateCamera``: detect the board's inner corners in every image, pair them
with the board's object points (``corner (col, row)`` at ``(col, row, 0) * square``, metres), and solve for
the camera matrix ``K`` (3, 3) px and OpenCV's distortion coefficients. Around that core this module adds
what a careful user does by hand: a per-image status (unreadable, wrong size, board not found), the per-view
RMS reprojection error, automatic rejection of outlier views with the reason recorded, a corner-coverage map
(are the image edges covered, where distortion is strongest?), undistortion, and the OpenCV YAML of GUIDE.

Corner order: a 9x6 checkerboard looks the same after a 180-degree turn except for the colour of its
squares, and OpenCV's two detectors disagree on the order (findChessboardCorners and
findChessboardCornersSB return reversed lists on OpenCV's own samples). Every detection here is put in one
canonical order: the square just inside corner 0 (between corners 0, 1, cols and cols + 1) is black, which is
the order of OpenCV's classic detector on its sample images and so of OpenCV's published extrinsics.

ChArUco boards (``cv2.aruco.CharucoDetector``, OpenCV >= 4.7) give corners with ids, so a partly hidden board
still calibrates and its orientation is never ambiguous.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core.geometry import as_camera_matrix, as_dist, undistort_pixels
from ..core.io import Camera, read_intrinsics, read_marker, write_intrinsics

__all__ = [
    "IMAGE_SUFFIXES",
    "CALIB_FLAG_NAMES",
    "ViewDetection",
    "CalibrationResult",
    "parse_pattern",
    "calib_flags",
    "min_views_for",
    "board_object_points",
    "board_orientation",
    "canonical_corner_order",
    "detect_chessboard",
    "make_charuco_board",
    "charuco_object_points",
    "detect_charuco",
    "list_images",
    "detect_views",
    "reprojection_errors",
    "view_rms",
    "calibrate_views",
    "calibrate",
    "coverage_map",
    "coverage_report",
    "undistort_image",
    "save_intrinsics",
    "load_intrinsics",
    "render_board_image",
    "main",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")

#: The calibration flags this module accepts by name (cv2.calibrateCamera's ``flags``).
CALIB_FLAG_NAMES = (
    "CALIB_FIX_ASPECT_RATIO",
    "CALIB_ZERO_TANGENT_DIST",
    "CALIB_RATIONAL_MODEL",
    "CALIB_FIX_PRINCIPAL_POINT",
    "CALIB_FIX_K3",
)

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)


# --------------------------------------------------------------------------- the board


def parse_pattern(text) -> tuple[int, int]:
    """``"9x6"`` (or a pair) -> (cols, rows) of inner corners; both must be integers >= 2."""
    if isinstance(text, str):
        parts = text.lower().replace("*", "x").split("x")
        try:
            cols, rows = (int(p) for p in parts)
        except ValueError:
            raise ValueError(f"pattern must look like '9x6' (inner corners cols x rows); got {text!r}") from None
    else:
        try:
            cols, rows = (int(p) for p in text)
        except (TypeError, ValueError):
            raise ValueError(f"pattern must be two integers (cols, rows); got {text!r}") from None
    if cols < 2 or rows < 2:
        raise ValueError(f"pattern needs at least 2x2 inner corners; got {cols}x{rows}")
    return cols, rows


def board_object_points(pattern=(9, 6), square: float = 0.025) -> np.ndarray:
    """Inner corners of a checkerboard in the marker frame, (cols * rows, 3) metres, in detection order.

    Corner (col, row) sits at ``(col * square, row * square, 0)``; the list is row-major (col runs fastest),
    the order OpenCV's detectors return.
    """
    cols, rows = parse_pattern(pattern)
    if not square > 0:
        raise ValueError(f"square must be > 0 (metres); got {square}")
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float64)
    return np.concatenate([grid * float(square), np.zeros((grid.shape[0], 1))], axis=1)


def calib_flags(names=()) -> int:
    """OR together calibration flags given by name, e.g. ``("CALIB_FIX_ASPECT_RATIO",)``.

    Names may omit the ``CALIB_`` prefix and are case-insensitive.
    """
    if isinstance(names, str):
        names = [n for n in names.replace(",", " ").split() if n]
    flags = 0
    for n in names:
        key = n.strip().upper()
        key = key if key.startswith("CALIB_") else "CALIB_" + key
        if key not in CALIB_FLAG_NAMES:
            raise ValueError(f"unknown calibration flag {n!r}; use one of {', '.join(CALIB_FLAG_NAMES)}")
        flags |= int(getattr(cv2, key))
    return flags


def min_views_for(flags: int = 0) -> int:
    """Fewest views this module accepts for a calibration with ``flags``.

    Each view of a plane pins two constraints on the intrinsics (Zhang), so 2 views fix fx, fy, cx, cy in
    theory; we ask for 3 to have one to spare, and 5 for the 8-coefficient rational model.
    """
    return 5 if flags & cv2.CALIB_RATIONAL_MODEL else 3


def _gray(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_RGBA2GRAY)
    if img.ndim != 2:
        raise ValueError(f"image must be (H, W) or (H, W, 3); got shape {img.shape}")
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return img


def board_orientation(image, corners, pattern) -> float:
    """Signed contrast telling which of the two 180-degree corner orders ``corners`` (N, 2) is in.

    Looks at the inner squares: those with (col + row) even (the one inside corner 0 among them) against the
    odd ones. Returns ``(mean_odd - mean_even) / (mean_odd + mean_even)`` in [-1, 1]: > 0 means the square
    inside corner 0 is dark (the canonical order), < 0 the reversed order. For a board with cols + rows even
    (e.g. 7x5) both orders give the same answer, so the sign cannot tell them apart.
    """
    cols, rows = parse_pattern(pattern)
    g = _gray(image).astype(np.float32)
    c = np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2)
    centres = 0.25 * (c[:-1, :-1] + c[1:, :-1] + c[:-1, 1:] + c[1:, 1:])  # (rows-1, cols-1, 2)
    spacing = np.median(np.linalg.norm(np.diff(c, axis=1), axis=2))
    r = max(1, int(0.15 * spacing))  # a patch well inside each square
    h, w = g.shape
    sums = {0: [], 1: []}
    for j in range(rows - 1):
        for i in range(cols - 1):
            u, v = np.round(centres[j, i]).astype(int)
            if r <= u < w - r and r <= v < h - r:
                sums[(i + j) % 2].append(float(g[v - r : v + r + 1, u - r : u + r + 1].mean()))
    if not sums[0] or not sums[1]:
        return 0.0
    even, odd = np.mean(sums[0]), np.mean(sums[1])
    return float((odd - even) / (odd + even + 1e-6))


def _orientation_decidable(pattern) -> bool:
    cols, rows = parse_pattern(pattern)
    return (cols + rows) % 2 == 1


def canonical_corner_order(image, corners, pattern, first_square: str = "black", min_contrast: float = 0.05):
    """Put checkerboard corners (N, 2) in the canonical order; returns (corners, flipped, decided).

    ``first_square`` is the colour of the square just inside corner 0 in the canonical order ("black" for
    boards printed like OpenCV's pattern). Reversing a row-major list is the 180-degree turn of the board.
    ``decided`` is False where the board's colours cannot tell the two orders apart (cols + rows even, or a
    contrast below ``min_contrast``); the corners are then returned unchanged.
    """
    if first_square not in ("black", "white"):
        raise ValueError(f"first_square must be 'black' or 'white'; got {first_square!r}")
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    if not _orientation_decidable(pattern):
        return c, False, False
    s = board_orientation(image, c, pattern)
    if abs(s) < min_contrast:
        return c, False, False
    want_positive = first_square == "black"
    if (s > 0) == want_positive:
        return c, False, True
    return c[::-1].copy(), True, True


def _subpix_window(corners: np.ndarray, pattern, subpix_win: int) -> int:
    cols, rows = parse_pattern(pattern)
    c = corners.reshape(rows, cols, 2)
    d = min(np.linalg.norm(np.diff(c, axis=1), axis=2).min(), np.linalg.norm(np.diff(c, axis=0), axis=2).min())
    # The search window must not reach the neighbouring corners.
    return int(max(2, min(subpix_win, math.floor(0.35 * d))))


def detect_chessboard(image, pattern=(9, 6), method: str = "auto", subpix_win: int | None = 11,
                      first_square: str | None = "black", clamp_window: bool = True):
    """Find a checkerboard's inner corners; returns (corners (N, 2) float64 or None, method used).

    ``method``: "sb" (cv2.findChessboardCornersSB), "classic" (cv2.findChessboardCorners) or "auto" (SB
    first, classic as a fallback). The corners are then refined with cv2.cornerSubPix in a half-window of
    ``subpix_win`` px (OpenCV's calibration sample uses 11; it is shrunk on small boards so that it never
    reaches halfway to a neighbouring corner unless ``clamp_window`` is False, OpenCV's sample behaviour;
    None skips the refinement of SB corners). With ``first_square`` set, the
    corners come back in the canonical order (see :func:`canonical_corner_order`).
    """
    cols, rows = parse_pattern(pattern)
    if method not in ("auto", "sb", "classic"):
        raise ValueError(f"method must be 'auto', 'sb' or 'classic'; got {method!r}")
    g = _gray(image)
    corners, used = None, None
    if method in ("auto", "sb"):
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        ok, c = cv2.findChessboardCornersSB(g, (cols, rows), flags=flags)
        if ok and c is not None:
            corners, used = c.reshape(-1, 2).astype(np.float64), "sb"
    if corners is None and method in ("auto", "classic"):
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        ok, c = cv2.findChessboardCorners(g, (cols, rows), flags=flags)
        if ok and c is not None:
            corners, used = c.reshape(-1, 2).astype(np.float64), "classic"
    if corners is None:
        return None, None
    win = subpix_win if subpix_win is not None else (5 if used == "classic" else None)
    if win is not None:
        w = _subpix_window(corners, pattern, int(win)) if clamp_window else int(win)
        c32 = corners.astype(np.float32).reshape(-1, 1, 2)
        corners = cv2.cornerSubPix(g, c32, (w, w), (-1, -1), _SUBPIX_CRITERIA).reshape(-1, 2).astype(np.float64)
    if first_square is not None:
        corners, _, _ = canonical_corner_order(g, corners, pattern, first_square)
    return corners, used


# --------------------------------------------------------------------------- ChArUco


def _require_charuco():
    aruco = getattr(cv2, "aruco", None)
    if aruco is None or not hasattr(aruco, "CharucoDetector"):
        raise ValueError(
            f"ChArUco boards need OpenCV >= 4.7 with the aruco module (cv2.aruco.CharucoDetector); "
            f"this is OpenCV {cv2.__version__}. Install opencv-contrib-python-headless>=4.7 or opencv-python>=4.7."
        )
    return aruco


def make_charuco_board(squares=(5, 7), square: float = 0.04, marker: float = 0.03, dictionary: str = "DICT_4X4_50"):
    """A ``cv2.aruco.CharucoBoard`` of ``squares`` (cols, rows) squares, sides in metres.

    Its chessboard corners are the (cols - 1) x (rows - 1) inner corners; corner id i is inner corner
    (i % (cols - 1), i // (cols - 1)).
    """
    aruco = _require_charuco()
    sx, sy = parse_pattern(squares)
    if not (square > 0 and 0 < marker < square):
        raise ValueError(f"need 0 < marker < square (metres); got square={square}, marker={marker}")
    name = dictionary.upper()
    if not hasattr(aruco, name):
        raise ValueError(f"unknown ArUco dictionary {dictionary!r}, e.g. 'DICT_4X4_50'")
    d = aruco.getPredefinedDictionary(getattr(aruco, name))
    return aruco.CharucoBoard((sx, sy), float(square), float(marker), d)


def charuco_object_points(board, ids=None) -> np.ndarray:
    """Inner corners of a ChArUco board in the marker frame, (N, 3) metres.

    Shifted by one square so that inner corner 0 is the origin, as for a checkerboard (GUIDE marker frame).
    ``ids`` selects corners (detection order); None gives all in id order.
    """
    P = np.asarray(board.getChessboardCorners(), dtype=np.float64).reshape(-1, 3)
    sq = float(board.getSquareLength())
    P = P - np.array([sq, sq, 0.0])
    if ids is None:
        return P
    ids = np.asarray(ids, dtype=int).reshape(-1)
    return P[ids]


def detect_charuco(image, board, min_corners: int = 6):
    """Detect a ChArUco board; returns (corners (N, 2), ids (N,)) or (None, None) under ``min_corners``."""
    aruco = _require_charuco()
    detector = aruco.CharucoDetector(board)
    c, ids, _, _ = detector.detectBoard(_gray(image))
    if c is None or ids is None or len(ids) < min_corners:
        return None, None
    return np.asarray(c, dtype=np.float64).reshape(-1, 2), np.asarray(ids, dtype=int).reshape(-1)


# --------------------------------------------------------------------------- a folder of views


@dataclass
class ViewDetection:
    """One calibration image: ``name`` (file name), ``status`` ("found", "no_board", "unreadable",
    "wrong_size", then "used" or "rejected" after calibration), ``reason``, ``corners`` (N, 2) px,
    ``object_points`` (N, 3) m, ``ids`` (N,) for ChArUco, ``method``, and ``rms`` px once calibrated."""

    name: str
    status: str
    reason: str = ""
    corners: np.ndarray | None = None
    object_points: np.ndarray | None = None
    ids: np.ndarray | None = None
    method: str | None = None
    rms: float | None = None


def list_images(images) -> list[Path]:
    """The image files of a folder (sorted by name) or a list of paths; FileNotFoundError if there are none."""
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
    """Detect the board in every image; returns (views: list[ViewDetection], image_size (w, h)).

    ``images`` is a folder or a list of paths. The first readable image fixes the size; an unreadable file or
    one of another size gets a status naming it instead of stopping the run. ``charuco`` is a
    cv2.aruco.CharucoBoard (then ``pattern``/``square`` are ignored); the detector options are those of
    :func:`detect_chessboard`; ``progress`` shows a tqdm bar. Raises ValueError when no image can be
    read or the board is found in none of them.
    """
    paths = list_images(images)
    if charuco is None:
        obj = board_object_points(pattern, square)
    views, size = [], None
    items = paths
    if progress:
        try:
            from tqdm.auto import tqdm

            items = tqdm(paths, desc="board detection")
        except ImportError:
            pass
    for p in items:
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
        if charuco is not None:
            c, ids = detect_charuco(img, charuco)
            if c is None:
                views.append(ViewDetection(p.name, "no_board", f"no ChArUco corners (>= 6) found in {p}"))
                continue
            views.append(ViewDetection(p.name, "found", "", c, charuco_object_points(charuco, ids), ids, "charuco"))
        else:
            c, used = detect_chessboard(img, pattern, method, subpix_win, first_square, clamp_window)
            if c is None:
                cols, rows = parse_pattern(pattern)
                views.append(ViewDetection(p.name, "no_board", f"no {cols}x{rows} checkerboard found in {p}"))
                continue
            views.append(ViewDetection(p.name, "found", "", c, obj.copy(), None, used))
    if size is None:
        raise ValueError(f"none of the {len(paths)} image files could be read (first: {paths[0]})")
    if not any(v.status == "found" for v in views):
        cols, rows = parse_pattern(pattern)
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


def calibrate_views(object_points, image_points, image_size, flags: int = 0, K_init=None):
    """``cv2.calibrateCamera`` on lists of (N_i, 3) object points and (N_i, 2) pixels.

    Returns a dict: ``rms`` (px, over all points), ``K`` (3, 3), ``dist`` (5,) or (8,) with
    CALIB_RATIONAL_MODEL, ``rvecs``/``tvecs`` (V, 3) (T_cam_marker of each view), ``per_view_rms`` (V,) px.
    With CALIB_FIX_ASPECT_RATIO the ratio fx / fy of ``K_init`` is kept (1 when ``K_init`` is None).
    """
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
    K0 = np.eye(3) if K_init is None else as_camera_matrix(K_init).copy()
    if K_init is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, (w, h), K0, None, flags=flags)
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
    """A calibration and its report.

    ``K`` (3, 3) px, ``dist`` OpenCV coefficients, ``rms`` px over the used views, ``image_size`` (w, h),
    ``views`` every image's ViewDetection (status "used"/"rejected"/...; ``rms`` set for used and rejected
    views), ``rvecs``/``tvecs`` (V, 3) of the used views in order, ``flags`` (int), ``warnings`` (list[str]).
    """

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
        """io.Camera with OpenCV's sample keys; per-view errors and extrinsics go in ``extra``."""
        used = self.used
        extra = {
            "nframes": float(len(used)),
            "flags": float(self.flags),
            "per_view_reprojection_errors": self.per_view_rms.reshape(-1, 1),
            "extrinsic_parameters": np.concatenate([self.rvecs, self.tvecs], axis=1),
            "view_names": ",".join(v.name for v in used),
        }
        if self.pattern is not None:
            extra["board_width"], extra["board_height"] = float(self.pattern[0]), float(self.pattern[1])
        if self.square is not None:
            extra["square_size"] = float(self.square)
        rejected = [f"{v.name}: {v.reason}" for v in self.views if v.status == "rejected"]
        if rejected:
            extra["rejected_views"] = "; ".join(rejected)
        return Camera(K=self.K, dist=self.dist, width=int(self.image_size[0]), height=int(self.image_size[1]),
                          rms=self.rms, extra=extra)


def calibrate(views, image_size, flags=(), reject_outliers: bool = True,
              outlier_factor: float = 3.0, outlier_min_px: float = 0.5, max_rejected_fraction: float = 0.3,
              pattern=None, square=None) -> CalibrationResult:
    """Calibrate from detected views, rejecting outlier views one at a time.

    ``views`` from :func:`detect_views` (those with a board: status "found", or "used"/"rejected" from an earlier
    calibration, which are reconsidered); ``flags`` are names (see
    :func:`calib_flags`) or an int. A view is an outlier when its RMS exceeds both ``outlier_factor`` times
    the median view RMS and ``outlier_min_px``; the worst one is dropped, the camera recalibrated, and so on,
    never below :func:`min_views_for` views nor beyond ``max_rejected_fraction`` of them. Each dropped view
    keeps its RMS and the reason. Raises ValueError with too few views.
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
    max_reject = int(math.floor(max_rejected_fraction * len(active)))
    while True:
        res = calibrate_views([v.object_points for v in active], [v.corners for v in active], image_size, flags)
        for v, e in zip(active, res["per_view_rms"], strict=True):
            v.rms, v.status = float(e), "used"
        if not reject_outliers or len(active) <= need or sum(v.status == "rejected" for v in views) >= max_reject:
            break
        med = float(np.median(res["per_view_rms"]))
        limit = max(outlier_factor * med, outlier_min_px)
        worst = int(np.argmax(res["per_view_rms"]))
        if res["per_view_rms"][worst] <= limit:
            break
        v = active.pop(worst)
        v.status = "rejected"
        v.reason = (f"outlier: RMS {v.rms:.3f} px > max({outlier_factor:g} x median {med:.3f}, "
                    f"{outlier_min_px:g}) = {limit:.3f} px")
    warnings = []
    if len(active) < 10:
        warnings.append(f"only {len(active)} views; 10-20 well spread views give a steadier calibration")
    cov = coverage_report(coverage_map([v.corners for v in active], image_size))
    if cov["border_fraction"] < 0.5:
        warnings.append(f"corners cover only {100 * cov['border_fraction']:.0f} % of the image border cells: "
                        f"distortion near the edges is extrapolated")
    return CalibrationResult(K=res["K"], dist=res["dist"], rms=res["rms"], image_size=tuple(int(x) for x in image_size),
                             views=views, rvecs=res["rvecs"], tvecs=res["tvecs"], flags=flags,
                             pattern=None if pattern is None else parse_pattern(pattern), square=square,
                             warnings=warnings)


# --------------------------------------------------------------------------- coverage and undistortion


def coverage_map(corner_sets, image_size, cells=(8, 6)) -> np.ndarray:
    """Corner counts per image cell: (cells_y, cells_x) int array over ``image_size`` (w, h).

    ``corner_sets`` is a list of (N_i, 2) pixel arrays. Empty cells at the border mean the lens distortion
    there is extrapolated, not measured.
    """
    w, h = (int(x) for x in image_size)
    cx, cy = (int(x) for x in cells)
    counts = np.zeros((cy, cx), dtype=int)
    for c in corner_sets:
        uv = np.asarray(c, dtype=np.float64).reshape(-1, 2)
        ix = np.clip((uv[:, 0] / w * cx).astype(int), 0, cx - 1)
        iy = np.clip((uv[:, 1] / h * cy).astype(int), 0, cy - 1)
        np.add.at(counts, (iy, ix), 1)
    return counts


def coverage_report(counts) -> dict:
    """``fraction`` of all cells and ``border_fraction`` of the outer ring of cells holding >= 1 corner."""
    counts = np.asarray(counts)
    border = np.ones_like(counts, dtype=bool)
    border[1:-1, 1:-1] = False
    return {"fraction": float((counts > 0).mean()), "border_fraction": float((counts[border] > 0).mean())}


def undistort_image(image, K, dist, alpha: float = 0.0):
    """Undistort an image; returns (image, K_new (3, 3)).

    ``alpha`` as in cv2.getOptimalNewCameraMatrix: 0 keeps only valid pixels (crops), 1 keeps all source
    pixels (black borders).
    """
    img = np.asarray(image)
    K = as_camera_matrix(K)
    d = as_dist(dist)
    h, w = img.shape[:2]
    K_new, _ = cv2.getOptimalNewCameraMatrix(K, d, (w, h), float(alpha), (w, h))
    m1, m2 = cv2.initUndistortRectifyMap(K, d, None, K_new, (w, h), cv2.CV_32FC1)
    return cv2.remap(img, m1, m2, cv2.INTER_LINEAR), np.asarray(K_new, dtype=np.float64)


# --------------------------------------------------------------------------- files


def save_intrinsics(path, result: CalibrationResult, overwrite: bool = False) -> Path:
    """Write a calibration as OpenCV YAML (GUIDE): K, dist, size, RMS, per-view errors and extrinsics."""
    return write_intrinsics(path, result.to_intrinsics(), overwrite=overwrite)


def load_intrinsics(path) -> Camera:
    """Read intrinsics written by :func:`save_intrinsics` or by OpenCV's calibration sample."""
    return read_intrinsics(path)


# --------------------------------------------------------------------------- synthetic boards


def render_board_image(K, T_cam_marker, pattern=(9, 6), square: float = 0.025, image_size=(640, 480), dist=None,
                       supersample: int = 3, first_square: str = "black", margin_squares: float = 1.0,
                       background: int = 128) -> np.ndarray:
    """Render a checkerboard seen by a camera: a grayscale uint8 image (h, w).

    The board has (cols + 1) x (rows + 1) squares around its inner corners (corner (col, row) at
    ``(col, row, 0) * square`` in the marker frame), a white margin of ``margin_squares`` squares, and the
    square inside corner 0 coloured ``first_square``. Each pixel is undistorted with ``dist``, its ray cut with
    the board plane, and the board's colour there averaged over ``supersample``^2 sub-pixels, so lens
    distortion and anti-aliasing are exact up to the sub-pixel grid. For tests and experiments with a known
    answer.
    """
    cols, rows = parse_pattern(pattern)
    K = as_camera_matrix(K)
    T = np.asarray(T_cam_marker, dtype=np.float64)
    w, h = (int(x) for x in image_size)
    s = int(supersample)
    # Sub-pixel centres of the output pixels (OpenCV: integer coordinates at pixel centres).
    offs = (np.arange(s) + 0.5) / s - 0.5
    us = (np.arange(w)[:, None] + offs[None, :]).reshape(-1)
    vs = (np.arange(h)[:, None] + offs[None, :]).reshape(-1)
    uu, vv = np.meshgrid(us, vs)
    uv = np.stack([uu.reshape(-1), vv.reshape(-1)], axis=1)
    xy = undistort_pixels(uv, K, dist)
    rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
    # Ray in the marker frame: origin o, direction r; the board is z = 0.
    R, t = T[:3, :3], T[:3, 3]
    o = -R.T @ t
    r = rays @ R  # (R.T @ ray) for every ray
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -o[2] / r[:, 2]
    X = o[0] + lam * r[:, 0]
    Y = o[1] + lam * r[:, 1]
    valid = np.isfinite(lam) & (lam > 0)
    i = np.floor(X / square)  # square index: square (0, 0) spans corners (0, 0)..(1, 1)
    j = np.floor(Y / square)
    on_squares = valid & (i >= -1) & (i <= cols - 1) & (j >= -1) & (j <= rows - 1)
    m = margin_squares
    on_board = (valid & (X >= -(1 + m) * square) & (X <= (cols + m) * square)
                & (Y >= -(1 + m) * square) & (Y <= (rows + m) * square))
    dark_first = first_square == "black"
    even = ((i + j) % 2) == 0
    black = on_squares & (even == dark_first)
    val = np.full(uv.shape[0], float(background))
    val[on_board] = 255.0
    val[black] = 0.0
    img = val.reshape(h, s, w, s).mean(axis=(1, 3))
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- command line


def _print_result(res: CalibrationResult) -> None:
    K = res.K
    print(f"RMS reprojection error: {res.rms:.4f} px over {len(res.used)} views")
    print(f"K: fx={K[0, 0]:.3f} fy={K[1, 1]:.3f} cx={K[0, 2]:.3f} cy={K[1, 2]:.3f}")
    print("dist: " + " ".join(f"{x:.6g}" for x in res.dist))
    print(res.table())
    for w in res.warnings:
        print(f"warning: {w}")


def main(argv: list[str] | None = None) -> int:
    """``python -m helpers calibrate IMAGES_DIR --pattern 9x6 --square-mm 25 --out intrinsics.yml``."""
    p = argparse.ArgumentParser(prog="python -m helpers calibrate", description="Calibrate a camera from board images.")
    p.add_argument("images", help="folder of calibration images (reads its marker.json when present)")
    p.add_argument("--pattern", help="inner corners cols x rows, e.g. 9x6 (with --charuco: squares)")
    p.add_argument("--square-mm", type=float, help="square side in mm")
    p.add_argument("--out", default="intrinsics.yml", help="OpenCV YAML to write (default intrinsics.yml)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument("--fix-aspect", action="store_true", help="CALIB_FIX_ASPECT_RATIO (fx = fy)")
    p.add_argument("--zero-tangent", action="store_true", help="CALIB_ZERO_TANGENT_DIST")
    p.add_argument("--rational", action="store_true", help="CALIB_RATIONAL_MODEL (8 coefficients)")
    p.add_argument("--detector", default="auto", choices=("auto", "sb", "classic"), help="checkerboard detector")
    p.add_argument("--subpix-win", type=int, default=11, help="cornerSubPix half-window px (default 11)")
    p.add_argument("--no-clamp", action="store_true", help="never shrink the cornerSubPix window (OpenCV's sample)")
    p.add_argument("--no-reject", action="store_true", help="keep outlier views")
    p.add_argument("--charuco", action="store_true", help="a ChArUco board: --pattern counts squares")
    p.add_argument("--marker-mm", type=float, help="ChArUco marker side in mm")
    p.add_argument("--dictionary", default="DICT_4X4_50", help="ChArUco ArUco dictionary")
    a = p.parse_args(argv)

    images = Path(a.images)
    pattern, square_mm, charuco_spec = a.pattern, a.square_mm, a.charuco
    marker_mm, dictionary = a.marker_mm, a.dictionary
    mpath = images / "marker.json"
    if mpath.is_file() and (pattern is None or square_mm is None):
        m = read_marker(mpath)
        if m.type == "charuco":
            charuco_spec = True
            sq = m.extra.get("squares", [m.inner_corners[0] + 1, m.inner_corners[1] + 1])
            pattern = pattern or f"{sq[0]}x{sq[1]}"
            marker_mm = marker_mm or m.extra.get("marker_mm")
            dictionary = m.extra.get("dictionary", dictionary)
        else:
            pattern = pattern or f"{m.inner_corners[0]}x{m.inner_corners[1]}"
        square_mm = square_mm or m.square * 1000.0
    if pattern is None or square_mm is None:
        raise ValueError(f"give --pattern and --square-mm (no marker.json in {images})")
    board = None
    if charuco_spec:
        if marker_mm is None:
            raise ValueError("--charuco needs --marker-mm (the ArUco marker side)")
        board = make_charuco_board(parse_pattern(pattern), square_mm / 1000.0, marker_mm / 1000.0, dictionary)
    names = []
    if a.fix_aspect:
        names.append("CALIB_FIX_ASPECT_RATIO")
    if a.zero_tangent:
        names.append("CALIB_ZERO_TANGENT_DIST")
    if a.rational:
        names.append("CALIB_RATIONAL_MODEL")
    out = Path(a.out)
    if out.exists() and not a.overwrite:
        raise FileExistsError(f"{out} exists; pass --overwrite to replace it")
    views, size = detect_views(images, pattern, square_mm / 1000.0, board, a.detector, a.subpix_win,
                               clamp_window=not a.no_clamp, progress=True)
    res = calibrate(views, size, names, reject_outliers=not a.no_reject,
                    pattern=None if board is not None else pattern, square=square_mm / 1000.0)
    _print_result(res)
    save_intrinsics(out, res, overwrite=a.overwrite)
    print(f"wrote {out}")
    return 0
