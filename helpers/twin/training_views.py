"""Renders as a training source: the user's own mesh, seen in poses and light the capture videos never showed.

Beyond the paper (which trains on real frames and cut-and-paste composites): the scanned model of the object
(a BOP PLY with vertex colors, as LM-O's are) is rendered by the twin in short videos whose setting is drawn at
random: resting pose (flat, on its side, standing), turn about the vertical, light direction, strength and
color, camera distance and height, table and surroundings (built-in photos and textures, or a folder of
photos), and 3-6 moving distractors that occlude it. Every frame comes with exact labels (keypoints, boxes,
masks), so the renders are read like any labelled scene folder. A mesh without colors is rendered in flat grey.

``distractors`` (other scanned meshes, e.g. LM-O's models folder) put 3-7 of them on the table as clutter around
the object (:mod:`.clutter`), half of them recoloured; ``camera_effects`` draws each video's exposure, white
balance, sensor noise, lens blur and motion blur as a consumer RGB-D camera's (a Kinect's) vary.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from .capture import render_scene
from .clutter import distractor_files
from .objects import (
    HELD_OUT_TEXTURES,
    TRAINING_LOOKALIKE_TEXTURES,
    TwinObject,
    mesh_has_colors,
    texture_names,
    write_model_files,
)
from .scene import SETTINGS, Light, Setting, positive_int

__all__ = ["random_setting", "render_training_views", "has_colors"]

_POSES = ("flat", "side", "standing")


def has_colors(obj: TwinObject) -> bool:
    """Whether the object's mesh carries vertex, face or texture colors (else the twin renders it grey)."""
    return mesh_has_colors(obj.mesh)


def random_setting(rng: np.random.Generator, name: str, distractors=(), camera_effects: bool = False,
                   n_frames: int = 50, lookalikes: float = 0.0) -> Setting:
    """One capture setting drawn at random (pose, yaw, light, orbit, strays, built-in table and surroundings,
    never the held-out test textures).

    ``distractors``: mesh files of which 3-7 (as many as there are, at most) stand around the object, each
    recoloured with probability 0.5. ``camera_effects``: exposure x0.7-1.4, white balance gains 0.85-1.15 on red and
    blue, sensor noise x0.8-2.5, lens blur 0.4-1.4 px and, in a third of the videos, motion blur while the camera
    sweeps 0.2-0.8 deg of its orbit (``n_frames`` frames make the video). ``lookalikes``: the probability that the
    table, and on its own draw the surroundings, wear a training look-alike texture in the object's palette
    (:data:`.objects.TRAINING_LOOKALIKE_TEXTURES`, never a tuning or test one). Without any of them, the draws (and
    the renders) are those of a plain setting."""
    if not 0.0 <= float(lookalikes) <= 1.0:
        raise ValueError(f"lookalikes must be a probability in [0, 1]; got {lookalikes}")
    pose = _POSES[int(rng.integers(len(_POSES)))]
    textures = [t for t in texture_names() if t not in HELD_OUT_TEXTURES]
    table, surround = rng.choice(textures, size=2, replace=False)
    warm = rng.uniform(-0.12, 0.12)
    light = Light(azimuth_deg=float(rng.uniform(-180, 180)), elevation_deg=float(rng.uniform(30, 80)),
                  intensity=float(rng.uniform(0.55, 1.05)), color=(1.0 + warm / 2, 1.0, 1.0 - warm),
                  ambient=float(rng.uniform(0.18, 0.45)))
    r0 = float(rng.uniform(0.45, 0.8))
    e0 = float(rng.uniform(20, 50))
    setting = replace(SETTINGS[pose], name=name, yaw_deg=float(rng.uniform(-180, 180)), table=str(table),
                      surround=str(surround), light=light, orbit_radius=(r0, r0 + float(rng.uniform(0.1, 0.35))),
                      orbit_elevation_deg=(e0, min(e0 + float(rng.uniform(15, 40)), 85.0)), orbit_sweep_deg=360.0,
                      orbit_elevation_cycles=float(rng.uniform(1.0, 3.0)), n_strays=int(rng.integers(3, 7)))
    extra = {}
    if len(distractors):
        n = min(len(distractors), int(rng.integers(3, 8)))
        picked = sorted(rng.choice(len(distractors), n, replace=False))
        extra["distractors"] = tuple(str(distractors[i]) for i in picked)
        extra["recolour"] = 0.5
    if camera_effects:
        extra.update(exposure=float(rng.uniform(0.7, 1.4)),
                     white_balance=(float(rng.uniform(0.85, 1.15)), 1.0, float(rng.uniform(0.85, 1.15))),
                     noise=float(rng.uniform(0.8, 2.5)), optics_blur=float(rng.uniform(0.4, 1.4)),
                     motion_blur=float(rng.uniform(0.2, 0.8)) / (setting.orbit_sweep_deg / int(n_frames))
                     if rng.random() < 1 / 3 else 0.0)
    if lookalikes > 0:  # drawn last, so that a plain setting's draws stay as they were
        for part in ("table", "surround"):
            if rng.random() < lookalikes:
                extra[part] = str(rng.choice(TRAINING_LOOKALIKE_TEXTURES))
    return replace(setting, **extra) if extra else setting


def render_training_views(out, obj: TwinObject, n_videos: int = 6, n_frames: int = 50, seed: int = 0,
                          backgrounds=None, overwrite: bool = False, progress: bool = False, distractors=None,
                          camera_effects: bool = False, lookalikes: float = 0.0) -> list[Path]:
    """Render ``n_videos`` videos of ``n_frames`` frames of ``obj``, each in a :func:`random_setting`.

    Writes ``out/render_NN`` BOP scene folders (rgb, depth, masks, scene_gt, scene_gt_info, scene_kpts with
    the object's ``obj_id``) and ``out/models``. ``backgrounds``: a folder of photos for tables and
    surroundings (default: the built-in textures). ``distractors``: mesh files or folders of them
    (:func:`.clutter.distractor_files`; a file of the object's own obj_id is left out), ``camera_effects`` and
    ``lookalikes``: see :func:`random_setting`. Returns the scene folders.
    """
    positive_int(n_videos, "n_videos")
    if not 0.0 <= float(lookalikes) <= 1.0:
        raise ValueError(f"lookalikes must be a probability in [0, 1]; got {lookalikes}")
    positive_int(n_frames, "n_frames")
    out = Path(out)
    if not has_colors(obj):
        print(f"renders: the mesh of object {obj.obj_id} has no vertex colors; it is rendered in flat grey "
              "(composites and real frames still show its true colors)")
    pool = [] if distractors is None else distractor_files(distractors, exclude=obj.obj_id)
    rng = np.random.default_rng(seed)
    scenes = []
    for i in range(int(n_videos)):
        name = f"render_{i:02d}"
        setting = random_setting(rng, name, pool, camera_effects, int(n_frames), float(lookalikes))
        video_seed = int(rng.integers(1, 2**31 - 1))
        scenes.append(render_scene(out / name, setting, video_seed, int(n_frames), obj=obj, backgrounds=backgrounds,
                                   overwrite=overwrite, progress=progress))
    write_model_files(out / "models", obj, overwrite=True)
    return scenes
