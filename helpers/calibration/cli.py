"""The command line of the stage: ``python -m helpers calibrate`` and ``python -m helpers marker-poses``."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from ..core import io
from .board import parse_pattern
from .charuco import charuco_squares, make_charuco_board
from .checked_calibration import calibrate_checked, detect_views_checked
from .checked_markers import estimate_scene_poses_checked, write_marker_poses_checked
from .markers import scene_depth_scales, scene_frames

__all__ = ["main_calibrate", "main_marker_poses"]


def main_calibrate(argv: list[str] | None = None) -> int:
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
        m = io.read_marker(mpath)
        if m.type == "charuco":
            charuco_spec = True
            sq = charuco_squares(m)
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
    chosen = {"CALIB_FIX_ASPECT_RATIO": a.fix_aspect, "CALIB_ZERO_TANGENT_DIST": a.zero_tangent,
              "CALIB_RATIONAL_MODEL": a.rational}
    names = [n for n, on in chosen.items() if on]
    out = Path(a.out)
    if out.exists() and not a.overwrite:
        raise FileExistsError(f"{out} exists; pass --overwrite to replace it")
    views, size = detect_views_checked(images, pattern, square_mm / 1000.0, board, a.detector, a.subpix_win,
                                       clamp_window=not a.no_clamp, progress=True)
    res = calibrate_checked(views, size, names, reject_outliers=not a.no_reject,
                            pattern=None if board is not None else pattern, square=square_mm / 1000.0)
    K = res.K
    print(f"RMS reprojection error: {res.rms:.4f} px over {len(res.used)} views")
    print(f"K: fx={K[0, 0]:.3f} fy={K[1, 1]:.3f} cx={K[0, 2]:.3f} cy={K[1, 2]:.3f}")
    print("dist: " + " ".join(f"{x:.6g}" for x in res.dist))
    print(res.table())
    for w in res.warnings:
        print(f"warning: {w}")
    io.write_intrinsics(out, res.to_intrinsics(), overwrite=a.overwrite)
    print(f"wrote {out}")
    return 0


def main_marker_poses(argv: list[str] | None = None) -> int:
    """``python -m helpers marker-poses SCENE --intrinsics intrinsics.yml --out DIR [--overwrite]``."""
    p = argparse.ArgumentParser(prog="python -m helpers marker-poses",
                                description="T_cam_marker for every frame of a scene from its checkerboard.")
    p.add_argument("scene", help="scene folder (rgb/, scene_camera.json or not, marker.json)")
    p.add_argument("--intrinsics", required=True, help="OpenCV YAML from `python -m helpers calibrate`")
    p.add_argument("--out", help="output scene folder (default: write into SCENE, needs --overwrite)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    p.add_argument("--pattern", help="inner corners cols x rows when SCENE has no marker.json, e.g. 9x6")
    p.add_argument("--square-mm", type=float, help="square side in mm when SCENE has no marker.json")
    p.add_argument("--max-rms", type=float, default=2.0, help="reject frames above this RMS px (default 2)")
    a = p.parse_args(argv)

    scene = Path(a.scene)
    if not scene.is_dir():
        raise FileNotFoundError(f"scene folder {scene} does not exist")
    intr = io.read_intrinsics(a.intrinsics)
    if (scene / "marker.json").is_file():
        marker = io.read_marker(scene / "marker.json")
    elif a.pattern and a.square_mm:
        marker = io.Marker(inner_corners=parse_pattern(a.pattern), square=a.square_mm / 1000.0)
    else:
        raise ValueError(f"{scene / 'marker.json'} does not exist; give --pattern and --square-mm")
    out = Path(a.out) if a.out else scene
    for name in ("scene_camera.json", "marker_status.json"):
        if (out / name).exists() and not a.overwrite:
            raise FileExistsError(f"{out / name} exists; pass --overwrite to replace it"
                                  + ("" if a.out else " (or write elsewhere with --out DIR)"))
    frames = scene_frames(scene)
    img0 = cv2.imread(str(frames[0][1]), cv2.IMREAD_GRAYSCALE)
    if img0 is not None and (img0.shape[1], img0.shape[0]) != (intr.width, intr.height):
        raise ValueError(f"{frames[0][1]} is {img0.shape[1]}x{img0.shape[0]} but {a.intrinsics} was calibrated "
                         f"at {intr.width}x{intr.height}")
    poses = estimate_scene_poses_checked(scene, intr.K, intr.dist, marker, a.max_rms, progress=False)
    write_marker_poses_checked(out, poses, intr.K, intr.dist, scene, marker, overwrite=a.overwrite,
                               depth_scales=scene_depth_scales(scene))
    st = io.read_json(out / "marker_status.json")["summary"]
    med = st["median_rms_px"]
    print(f"{st['frames']} frames: {st['found']} found, {st['partial']} partial, {st['rejected']} rejected; "
          f"median RMS {med:.3f} px" if med is not None else f"{st['frames']} frames: no pose found")
    for fid, pose in sorted(poses.items()):
        if pose.status != "found":
            print(f"  frame {fid}: {pose.status}: {pose.reason}")
    print(f"wrote {out / 'scene_camera.json'} and {out / 'marker_status.json'}")
    return 0
