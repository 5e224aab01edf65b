"""Commands that chain two stages through their files, so that no stage imports another, and give the stages
the workbook's paths.

``python -m helpers estimate SCENE --checkpoint DIR ...`` runs the networks stage's ``predict`` on the scene,
writes its keypoint predictions (scene_kpts.json format, with confidences) beside the results CSV, and hands
that file to the pose stage's ``estimate --keypoints-from``. Every other form of ``estimate`` goes to the pose
stage unchanged. ``estimate`` and ``evaluate`` hand the pose stage the samples' model folder (MODELS) for the
``--keypoints`` and ``--mesh`` it defaults to.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .core.config import DATA_SAMPLES

__all__ = ["MODELS", "estimate", "evaluate", "predictions_path"]

#: The model files (obj_<id>_keypoints.json, obj_<id>.ply, models_info.json) that the pose commands default to.
MODELS = DATA_SAMPLES / "models"


def predictions_path(out_csv: Path) -> Path:
    """Where ``estimate --checkpoint`` keeps the keypoint predictions behind ``out_csv``: ``<stem>_keypoints.json``."""
    out_csv = Path(out_csv)
    return out_csv.with_name(f"{out_csv.stem}_keypoints.json")


def estimate(argv: list[str] | None = None) -> int:
    """``python -m helpers estimate``: with ``--checkpoint DIR``, predict then estimate; otherwise the pose stage."""
    from .pose.cli import main as estimate_from_keypoints

    argv = list(argv or [])
    ap = argparse.ArgumentParser(add_help=False)
    ap.add_argument("scene", type=Path, nargs="?")
    ap.add_argument("--checkpoint", type=Path)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--overwrite", action="store_true")
    known, rest = ap.parse_known_args(argv)
    if known.checkpoint is None or "-h" in argv or "--help" in argv:
        return estimate_from_keypoints(argv, models=MODELS)
    if known.scene is None or known.out is None:
        raise ValueError("estimate --checkpoint needs the SCENE folder and --out RESULTS.csv")
    from .networks.cli import main_predict

    keypoints = predictions_path(known.out)
    rc = main_predict([str(known.scene), "--checkpoint", str(known.checkpoint), "--out", str(keypoints),
                       *(["--overwrite"] if known.overwrite else [])])
    if rc:
        return rc
    return estimate_from_keypoints([str(known.scene), "--keypoints-from", str(keypoints), "--out", str(known.out),
                                    *(["--overwrite"] if known.overwrite else []), *rest], models=MODELS)


def evaluate(argv: list[str] | None = None) -> int:
    """``python -m helpers evaluate``: the pose stage's, its ``--mesh`` defaulting to MODELS."""
    from .pose.cli import main_evaluate

    return main_evaluate(argv, models=MODELS)
