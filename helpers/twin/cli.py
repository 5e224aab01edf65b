"""``python -m helpers twin``: render one synthetic capture video (a BOP scene folder) with exact ground truth."""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from .capture import render_calibration, render_scene
from .objects import load_object, obj_id_from_name, write_model_files
from .scene import SETTINGS, committed_object, positive_int

__all__ = ["main", "main_renders"]


def main(argv: list[str] | None = None) -> int:
    """``python -m helpers twin --out DIR --frames N --seed S [--setting NAME] [--mesh PLY [--obj-id N]] ...``."""
    ap = argparse.ArgumentParser(prog="python -m helpers twin", description="render a synthetic capture video (a BOP "
                                 "scene folder) of a known object beside a checkerboard, with exact ground truth")
    ap.add_argument("--out", required=True, help="scene folder to write (BOP layout)")
    ap.add_argument("--frames", type=int, default=100, help="number of frames (default 100)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the video (default 0)")
    ap.add_argument("--setting", default="flat", help=f"one of {', '.join(sorted(SETTINGS))} (default flat)")
    ap.add_argument("--backgrounds", default=None, help="folder of photos for the table and surroundings")
    ap.add_argument("--mesh", default=None, help="a PLY/OBJ mesh (mm) to use instead of the procedural tool")
    ap.add_argument("--keypoints", default=None, help="keypoints file for --mesh (default: farthest-point sampled)")
    ap.add_argument("--obj-id", type=int, default=None,
                    help="BOP object id of the rendered object (default: from a mesh named obj_NNNNNN.*, else 1)")
    ap.add_argument("--calibration", type=int, default=0, help="also render N board-only images to OUT/calibration")
    ap.add_argument("--motion-blur", type=float, default=0.0, help="exposure as a fraction of a frame (default 0)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing scene")
    a = ap.parse_args(argv)
    if a.setting not in SETTINGS:
        raise ValueError(f"unknown setting {a.setting!r}; known settings: {sorted(SETTINGS)}")
    positive_int(a.frames, "--frames")
    if a.calibration < 0:
        raise ValueError(f"--calibration must be >= 0; got {a.calibration}")
    if a.obj_id is not None:
        positive_int(a.obj_id, "--obj-id")
        named = None if a.mesh is None else obj_id_from_name(a.mesh)
        if named is not None and a.obj_id != named:
            raise ValueError(f"--obj-id {a.obj_id} contradicts the mesh file name {Path(a.mesh).name} (object "
                             f"{named}); drop --obj-id or rename the file")
    if a.motion_blur < 0:
        raise ValueError(f"--motion-blur must be >= 0; got {a.motion_blur}")
    setting = replace(SETTINGS[a.setting], motion_blur=a.motion_blur)  # every setting's own is 0
    out = Path(a.out)
    if a.mesh is not None:
        obj = load_object(a.mesh, a.keypoints, obj_id=a.obj_id)
    else:
        obj = committed_object() if a.obj_id is None else replace(committed_object(), obj_id=a.obj_id)
    t0 = time.perf_counter()
    render_scene(out, setting, a.seed, a.frames, obj=obj, backgrounds=a.backgrounds, overwrite=a.overwrite,
                 progress=True)
    write_model_files(out / "models", obj, overwrite=True)
    if a.calibration:
        render_calibration(out / "calibration", a.calibration, a.seed, overwrite=a.overwrite,
                           backgrounds=a.backgrounds)
    print(f"wrote {out} ({a.frames} frames, obj_id {obj.obj_id}, {time.perf_counter() - t0:.1f} s)")
    return 0


def main_renders(argv: list[str] | None = None) -> int:
    """``python -m helpers renders --mesh PLY --out DIR [--videos 8 --frames 40 --keypoints KP --obj-id N]
    [--distractors DIR_OR_PLY ...] [--camera-effects] [--lookalikes P]``."""
    from .training_views import render_training_views

    ap = argparse.ArgumentParser(prog="python -m helpers renders", description="render a mesh (mm, vertex colors) "
                                 "in randomly drawn settings: labelled training videos (BOP scene folders)")
    ap.add_argument("--mesh", required=True, help="the object's PLY/OBJ mesh, mm")
    ap.add_argument("--keypoints", default=None, help="its keypoints file (default: farthest-point sampled)")
    ap.add_argument("--obj-id", type=int, default=None, help="BOP object id (default: from obj_NNNNNN.ply, else 1)")
    ap.add_argument("--out", required=True, help="folder for render_NN/ scene folders and models/")
    ap.add_argument("--videos", type=int, default=8, help="number of videos, each in its own setting (default 8)")
    ap.add_argument("--frames", type=int, default=40, help="frames per video (default 40)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--backgrounds", default=None, help="folder of photos for tables and surroundings")
    ap.add_argument("--distractors", nargs="+", default=None, help="other meshes (mm; files or folders, e.g. a BOP "
                    "models folder; the object's own obj_id is left out): 3-7 stand around the object in each video")
    ap.add_argument("--camera-effects", action="store_true", help="draw each video's exposure, white balance, "
                    "noise, lens and motion blur as a consumer RGB-D camera's vary")
    ap.add_argument("--lookalikes", type=float, default=0.0, help="probability that a video's table, and on its own "
                    "draw its surroundings, wear a look-alike texture in the object's palette (training ones only)")
    ap.add_argument("--overwrite", action="store_true", help="replace existing videos")
    a = ap.parse_args(argv)
    if not 0.0 <= a.lookalikes <= 1.0:
        raise ValueError(f"--lookalikes must be a probability in [0, 1]; got {a.lookalikes}")
    positive_int(a.videos, "--videos")
    positive_int(a.frames, "--frames")
    obj = load_object(a.mesh, a.keypoints, obj_id=a.obj_id)
    t0 = time.perf_counter()
    scenes = render_training_views(a.out, obj, a.videos, a.frames, seed=a.seed, backgrounds=a.backgrounds,
                                   overwrite=a.overwrite, progress=True, distractors=a.distractors,
                                   camera_effects=a.camera_effects, lookalikes=a.lookalikes)
    print(f"wrote {len(scenes)} videos x {a.frames} frames of obj_id {obj.obj_id} to {a.out} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0
