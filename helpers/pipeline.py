"""Commands that chain two stages through their files, so that no stage imports another, and give the stages
the workbook's paths.

``python -m helpers estimate SCENE --checkpoint DIR ...`` runs the networks stage's ``predict`` on the scene,
writes its keypoint predictions (scene_kpts.json format, with confidences) beside the results CSV, and hands
that file to the pose stage's ``estimate --keypoints-from``. The 3D keypoints are those the checkpoint records
(written beside the CSV as ``<stem>_model_keypoints.json``) unless ``--keypoints`` names a file, which must
agree with the checkpoint (count and obj_id). Every other form of ``estimate`` goes to the pose stage unchanged.
``estimate`` and ``evaluate`` hand the pose stage the samples' model folder (MODELS) for the ``--keypoints`` and
``--mesh`` it defaults to.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .core.config import DATA_SAMPLES

__all__ = ["MODELS", "estimate", "evaluate", "predictions_path", "checkpoint_keypoints"]

#: The model files (obj_<id>_keypoints.json, obj_<id>.ply, models_info.json) that the pose commands default to.
MODELS = DATA_SAMPLES / "models"


def predictions_path(out_csv: Path) -> Path:
    """Where ``estimate --checkpoint`` keeps the keypoint predictions behind ``out_csv``: ``<stem>_keypoints.json``."""
    out_csv = Path(out_csv)
    return out_csv.with_name(f"{out_csv.stem}_keypoints.json")


def checkpoint_keypoints(checkpoint, keypoints_file=None, obj_id: int | None = None):
    """The 3D keypoints (``io.Keypoints``, metres) that the keypoint network of ``checkpoint`` predicts.

    ``keypoints_file`` given: read it (for ``obj_id``, default the checkpoint's) and refuse, naming both, one whose
    count or obj_id disagrees with the checkpoint. Absent: the keypoints the checkpoint records, or None for an
    older checkpoint that records none. An ``obj_id`` other than the checkpoint's is refused too.
    """
    from .core import io
    from .networks.checkpoint import keypoint_network_file, load_checkpoint

    path = keypoint_network_file(checkpoint)
    net, meta = load_checkpoint(path, kind=path.stem)
    n, net_obj = int(net.config.n_keypoints), int(net.config.obj_id)
    if obj_id is not None and int(obj_id) != net_obj:
        raise ValueError(f"--obj-id {obj_id} but the checkpoint {path} predicts obj_id {net_obj}")
    if keypoints_file is not None:
        kp = io.read_keypoints(keypoints_file, obj_id=net_obj if obj_id is None else obj_id)
        if len(kp.points) != n or int(kp.obj_id) != net_obj:
            raise ValueError(f"the keypoints file {keypoints_file} ({len(kp.points)} keypoints, obj_id {kp.obj_id}) "
                             f"disagrees with the checkpoint {path} ({n} keypoints, obj_id {net_obj})")
        return kp
    if "keypoints_mm" not in meta:
        return None
    pts = np.asarray(meta["keypoints_mm"], dtype=np.float64) / 1000.0
    names = meta.get("keypoint_names") or [f"kp{i}" for i in range(len(pts))]
    return io.Keypoints(pts, list(names), net_obj)


def estimate(argv: list[str] | None = None) -> int:
    """``python -m helpers estimate``: with ``--checkpoint DIR``, predict then estimate; otherwise the pose stage."""
    from .pose.cli import main as estimate_from_keypoints

    argv = list(argv or [])
    ap = argparse.ArgumentParser(add_help=False)
    ap.add_argument("scene", type=Path, nargs="?")
    ap.add_argument("--checkpoint", type=Path)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--keypoints", type=Path)
    ap.add_argument("--obj-id", type=int)
    known, rest = ap.parse_known_args(argv)
    if known.checkpoint is None or "-h" in argv or "--help" in argv:
        return estimate_from_keypoints(argv, models=MODELS)
    if known.scene is None or known.out is None:
        raise ValueError("estimate --checkpoint needs the SCENE folder and --out RESULTS.csv")
    from .core import io
    from .networks.cli import main_predict

    # checked before anything is written: a disagreeing keypoints file stops here
    model_kp = checkpoint_keypoints(known.checkpoint, known.keypoints, known.obj_id)
    overwrite = ["--overwrite"] if known.overwrite else []
    obj_id = known.obj_id if known.obj_id is not None else model_kp.obj_id if model_kp else None
    obj = ["--obj-id", str(obj_id)] if obj_id is not None else []
    if known.keypoints is not None:
        kp_args = ["--keypoints", str(known.keypoints)]
    elif model_kp is not None:
        kp_file = Path(known.out).with_name(f"{Path(known.out).stem}_model_keypoints.json")
        io.write_keypoints(kp_file, model_kp, overwrite=known.overwrite)
        kp_args = ["--keypoints", str(kp_file)]
    else:  # an older checkpoint: the pose stage's default keypoints file
        kp_args = []
    keypoints = predictions_path(known.out)
    rc = main_predict([str(known.scene), "--checkpoint", str(known.checkpoint), "--out", str(keypoints), *overwrite])
    if rc:
        return rc
    return estimate_from_keypoints([str(known.scene), "--keypoints-from", str(keypoints), "--out", str(known.out),
                                    *overwrite, *kp_args, *obj, *rest], models=MODELS)


def evaluate(argv: list[str] | None = None) -> int:
    """``python -m helpers evaluate``: the pose stage's, its ``--mesh`` defaulting to MODELS."""
    from .pose.cli import main_evaluate

    return main_evaluate(argv, models=MODELS)
