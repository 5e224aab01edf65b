"""Tests of helpers.pipeline: ``python -m helpers estimate --checkpoint`` chains the networks' predictions into the
pose stage through the predictions file, also on an RGB-only BOP scene (no depth/ folder) with PnP."""

from __future__ import annotations

import shutil

import pytest

from helpers import pipeline
from helpers.core import io
from helpers.core.config import DATA_SAMPLES, GENERATED
from helpers.pose import metrics

CHECKPOINTS = DATA_SAMPLES / "checkpoints"


@pytest.fixture()
def rgb_only_scene(tmp_path):
    src = GENERATED / "val_bg1"
    if not (GENERATED / ".complete").is_file() or not (CHECKPOINTS / "hourglass.pt").is_file():
        pytest.skip(f"rendered samples {GENERATED / '.complete'} or shipped checkpoints {CHECKPOINTS} absent")
    scene = tmp_path / "000001"
    shutil.copytree(src / "rgb", scene / "rgb")
    for name in ("scene_camera.json", "scene_gt.json"):
        shutil.copy(src / name, scene / name)
    return scene


def test_estimate_with_checkpoint_runs_pnp_on_an_rgb_only_scene(rgb_only_scene, tmp_path):
    out = tmp_path / "poses.csv"
    assert pipeline.estimate([str(rgb_only_scene), "--checkpoint", str(CHECKPOINTS), "--method", "pnp",
                              "--out", str(out)]) == 0
    rows = metrics.read_bop_results(out)
    frames = io.BopScene(rgb_only_scene).frame_ids
    assert sorted(r["im_id"] for r in rows) == sorted(frames)
    assert all(r["scene_id"] == 1 for r in rows)  # from the folder's BOP name
    # the predictions the pose stage read sit beside the results
    kpts = io.read_scene_kpts(pipeline.predictions_path(out))
    assert sorted(kpts) == sorted(frames)


def test_estimate_with_checkpoint_refuses_horn_without_depth(rgb_only_scene, tmp_path):
    with pytest.raises(ValueError, match="no depth/ folder.*--method pnp"):
        pipeline.estimate([str(rgb_only_scene), "--checkpoint", str(CHECKPOINTS), "--method", "horn",
                           "--out", str(tmp_path / "poses.csv")])
    assert not (tmp_path / "poses.csv").exists()


def test_estimate_with_checkpoint_needs_an_output():
    with pytest.raises(ValueError, match="--checkpoint needs the SCENE folder and --out"):
        pipeline.estimate(["--checkpoint", str(CHECKPOINTS)])
