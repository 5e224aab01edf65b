"""The workbook's sample data: ten capture videos and a calibration set, rendered from their seeds into
data_samples/generated/<mode> (``python -m helpers samples``, ``make samples``).

Three training videos (``train_*``: labels, composites, networks), two tuning videos (``val_*``: checkpoints and
every tuned setting are chosen on them) and five held-out test videos (``test_*``: one per capture setting, seeds
and textures (:data:`.objects.HELD_OUT_TEXTURES`) used for nothing else; only reported on).

Quick mode renders every k-th frame of the same videos (frame ids kept, pixels identical). A manifest
(``.complete``) records what was rendered, so only what changed is rendered again (:func:`render_samples`).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import time
from contextlib import contextmanager
from pathlib import Path

from ..core import config, io
from .capture import render_calibration, render_scene
from .scene import ensure_models

__all__ = ["RENDER_VERSION", "SAMPLE_SCENES", "CALIBRATION_SEED", "sample_plan", "render_samples", "ensure_samples",
           "main_samples"]

#: Bump when the renderer's output changes, so `make samples` re-renders.
RENDER_VERSION = 9

#: scene -> (setting, seed); the full videos have 300 (train), 100 (val) or 40 (test) frames.
SAMPLE_SCENES = {
    "train_a": ("flat", 101),
    "train_b": ("standing", 102),
    "train_c": ("side", 103),
    "val_bg1": ("bg1", 201),
    "val_bg2": ("bg2", 202),
    "test_flat": ("test_flat", 9201),
    "test_side": ("test_side", 9202),
    "test_standing": ("test_standing", 9203),
    "test_bg1": ("test_bg1", 9204),
    "test_bg2": ("test_bg2", 9205),
}
CALIBRATION_SEED = 7


def sample_plan(quick: bool | None = None) -> dict:
    """What ``make samples`` renders: per scene its setting, seed, full length and the frame ids rendered."""
    quick = config.QUICK if quick is None else bool(quick)
    n_cal = 15
    length = {"train": (300, 18 if quick else 1), "val": (100, 8 if quick else 1), "test": (40, 10 if quick else 1)}
    plan = {
        "format": 1, "renderer": RENDER_VERSION, "mode": "quick" if quick else "full",
        "calibration": {"seed": CALIBRATION_SEED, "n": n_cal, "ids": list(range(n_cal))},
        "scenes": {},
    }
    for name, (setting, seed) in SAMPLE_SCENES.items():
        n, step = length[name.split("_")[0]]
        plan["scenes"][name] = {"setting": setting, "seed": seed, "n_frames": n, "frame_ids": list(range(0, n, step))}
    return plan


def _model_digest() -> str:
    h = hashlib.sha256()
    for f in ("obj_000001.ply", "obj_000001_keypoints.json"):
        p = config.DATA_SAMPLES / "models" / f
        h.update(p.read_bytes() if p.is_file() else b"none")
    return h.hexdigest()[:16]


@contextmanager
def _lock(path: Path):
    """An exclusive lock on a file (POSIX flock), so concurrent `make samples` runs render once; elsewhere a
    no-op."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:  # closing it releases the lock
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        yield


def render_samples(out=None, quick: bool | None = None, force: bool = False, progress: bool = True,
                   plan: dict | None = None) -> Path:
    """Render the workbook's sample data into ``out`` (default helpers.config.GENERATED, for the mode).

    A no-op when ``out/.complete`` matches the plan. Otherwise the videos are rendered into a temporary sibling
    folder (those whose entry, renderer and model are unchanged are kept, hard-linked, unless ``force``), the
    manifest is written last, and the folder is swapped in, so a half-written folder never looks complete.
    Concurrent runs wait for each other (a lock file beside ``out``) and the later ones find the samples done.
    ``plan`` (default :func:`sample_plan`) lists what to render."""
    quick = config.QUICK if quick is None else bool(quick)
    out = Path(out) if out is not None else (config.DATA_SAMPLES / "generated" / ("quick" if quick else "full"))
    plan = sample_plan(quick) if plan is None else plan
    manifest = out / ".complete"
    with _lock(out.parent / f".{out.name}.lock"):
        ensure_models()
        plan = json.loads(json.dumps({**plan, "model": _model_digest()}))  # as the manifest reads back
        try:
            old = io.read_json(manifest) if manifest.is_file() else None
        except ValueError:  # a damaged manifest: render again
            old = None
        if not force and old == plan:
            print(f"samples up to date in {out}")
            return out
        # the parts of the earlier render that the plan renders the same (same renderer, model, mode and entry)
        kept = set()
        if not force and old and all(old.get(k) == plan.get(k) for k in ("format", "renderer", "mode", "model")):
            kept = {"calibration"} if old.get("calibration") == plan["calibration"] else set()
            kept |= {n for n, p in plan["scenes"].items() if old.get("scenes", {}).get(n) == p}
        tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        t0 = time.perf_counter()
        try:
            for name in kept:  # unchanged videos: hard links to the files already rendered (the same pixels)
                shutil.copytree(out / name, tmp / name, copy_function=os.link)
            cal = plan["calibration"]
            if "calibration" not in kept:
                render_calibration(tmp / "calibration", cal["n"], cal["seed"], ids=cal["ids"])
            for name, p in plan["scenes"].items():
                if name in kept:
                    print(f"  {name}: kept")
                    continue
                render_scene(tmp / name, p["setting"], p["seed"], p["n_frames"], p["frame_ids"], progress=progress)
                print(f"  {name}: {len(p['frame_ids'])} frames ({time.perf_counter() - t0:.0f} s)")
            io.write_json(tmp / ".complete", plan)
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            if out.exists():
                out.rename(old)
            tmp.rename(out)
            if old.exists():
                shutil.rmtree(old)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    print(f"samples rendered in {out} ({time.perf_counter() - t0:.0f} s)")
    return out


def ensure_samples() -> Path:
    """The sample data folder for the mode, rendered first when missing or out of date (for notebooks)."""
    return render_samples(progress=False)


def main_samples(argv: list[str] | None = None) -> int:
    """``python -m helpers samples [--force] [--out DIR]``: render data_samples/generated for the mode."""
    ap = argparse.ArgumentParser(prog="python -m helpers samples", description="render the sample videos")
    ap.add_argument("--out", default=None, help="folder (default helpers.config.GENERATED)")
    ap.add_argument("--force", action="store_true", help="re-render even when the manifest matches")
    ap.add_argument("--quick", action="store_true", default=None, help="quick mode (default: WORKBOOK_QUICK)")
    a = ap.parse_args(argv)
    render_samples(a.out, quick=a.quick, force=a.force)
    return 0
