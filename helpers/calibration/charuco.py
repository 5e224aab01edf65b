"""ChArUco boards: a checkerboard with an ArUco marker in every white square (``cv2.aruco``, OpenCV >= 4.7).

Each corner comes with its id, so a partly hidden board still calibrates and gives a pose, and its orientation
is never ambiguous. The marker frame is the checkerboard's: inner corner 0 at the origin. The calibration
(``detect_views_checked(charuco=...)``) and the marker poses (``marker.json`` of type "charuco") read them through
:func:`charuco_view`.
"""

from __future__ import annotations

import cv2
import numpy as np

from .board import parse_pattern, to_gray

__all__ = ["make_charuco_board", "charuco_squares", "charuco_board_from_marker", "charuco_object_points",
           "detect_charuco", "charuco_view"]


def _require_charuco():
    aruco = getattr(cv2, "aruco", None)
    if aruco is None or not hasattr(aruco, "CharucoDetector"):
        raise ValueError(
            f"ChArUco boards need OpenCV >= 4.7 with the aruco module (cv2.aruco.CharucoDetector); "
            f"this is OpenCV {cv2.__version__}. Install opencv-contrib-python-headless>=4.7 or opencv-python>=4.7."
        )
    return aruco


def make_charuco_board(squares=(5, 7), square: float = 0.04, marker: float = 0.03, dictionary: str = "DICT_4X4_50"):
    """A ``cv2.aruco.CharucoBoard`` of ``squares`` (cols, rows) squares, sides in metres. Its chessboard corners are
    the (cols - 1) x (rows - 1) inner corners; corner id i is inner corner (i % (cols - 1), i // (cols - 1))."""
    aruco = _require_charuco()
    sx, sy = parse_pattern(squares)
    if not (square > 0 and 0 < marker < square):
        raise ValueError(f"need 0 < marker < square (metres); got square={square}, marker={marker}")
    name = dictionary.upper()
    if not hasattr(aruco, name):
        raise ValueError(f"unknown ArUco dictionary {dictionary!r}, e.g. 'DICT_4X4_50'")
    d = aruco.getPredefinedDictionary(getattr(aruco, name))
    return aruco.CharucoBoard((sx, sy), float(square), float(marker), d)


def charuco_squares(marker) -> tuple[int, int]:
    """(cols, rows) of squares of a ChArUco ``marker.json``: its extra "squares", else the inner corners + 1."""
    squares = marker.extra.get("squares", [marker.inner_corners[0] + 1, marker.inner_corners[1] + 1])
    return int(squares[0]), int(squares[1])


def charuco_board_from_marker(marker):
    """The board a ChArUco ``marker.json`` describes (``io.Marker`` with extra "squares" (:func:`charuco_squares`),
    "marker_mm", "dictionary")."""
    squares = charuco_squares(marker)
    marker_mm = marker.extra.get("marker_mm")
    if marker_mm is None:
        raise ValueError("a ChArUco marker.json needs 'marker_mm' (the ArUco marker side)")
    return make_charuco_board(squares, marker.square, float(marker_mm) / 1000.0,
                              marker.extra.get("dictionary", "DICT_4X4_50"))


def charuco_object_points(board, ids=None) -> np.ndarray:
    """Inner corners of a ChArUco board in the marker frame, (N, 3) metres, shifted by one square so that inner
    corner 0 is the origin, as for a checkerboard (GUIDE marker frame). ``ids`` selects corners (detection order);
    None gives all in id order."""
    sq = float(board.getSquareLength())
    P = np.asarray(board.getChessboardCorners(), dtype=np.float64).reshape(-1, 3) - np.array([sq, sq, 0.0])
    return P if ids is None else P[np.asarray(ids, dtype=int).reshape(-1)]


def detect_charuco(image, board, min_corners: int = 6):
    """Detect a ChArUco board; returns (corners (N, 2), ids (N,)) or (None, None) under ``min_corners``."""
    c, ids, _, _ = _require_charuco().CharucoDetector(board).detectBoard(to_gray(image))
    if c is None or ids is None or len(ids) < min_corners:
        return None, None
    return np.asarray(c, dtype=np.float64).reshape(-1, 2), np.asarray(ids, dtype=int).reshape(-1)


def charuco_view(image, board):
    """A ChArUco board in one image: (corners (N, 2) px, their object points (N, 3) m, ids (N,)), or
    (None, None, None) under 6 corners."""
    c, ids = detect_charuco(image, board)
    return (None, None, None) if c is None else (c, charuco_object_points(board, ids), ids)
