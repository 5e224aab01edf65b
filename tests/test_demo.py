"""Tests of helpers.demo: the whole pipeline in quick mode through the command line, and its bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import demo
from helpers.core import io
from helpers.core.config import GENERATED


@pytest.fixture(scope="module")
def quick_demo(tmp_path_factory):
    if not (GENERATED / ".complete").is_file():
        pytest.skip(f"rendered samples {GENERATED / '.complete'} absent (make samples)")
    out = tmp_path_factory.mktemp("demo") / "results"
    results = demo.run_demo(demo.DemoConfig(out=out))
    return out, results


def test_demo_runs_every_stage_and_writes_the_report(quick_demo):
    out, results = quick_demo
    assert [name for name, _ in demo.STAGES] == list(results)
    report = (out / "report.md").read_text()
    assert "Table I" in results["evaluate"]["tables"] and "Table I" in report
    for video in ("val_bg1", "val_bg2"):
        for method in demo.ESTIMATES:
            rows = io.read_json(out / "demo_summary.json")["estimate"]
            assert f"{video}/{method}" in rows
            assert (out / f"estimates_{video}_{method}.csv").is_file()
    # the shipped networks on the quick tuning frames (13 per video), measured: Horn's rows ADD-0.1d 100 % with no
    # frame failed, HORN+ICP+COL within 1.7 / 0.7 mm on average; PCK@5px 74.7 / 81.3 %. PnP's rows vary with
    # OpenCV's threads (31 / 23 % here) and are not held to a figure.
    summaries = results["evaluate"]["summaries"]
    for bg in ("BG1", "BG2"):
        for method in ("HORN", "HORN+ICP", "HORN+ICP+COL"):
            s = summaries[f"{bg} {method}"]
            assert s["n_frames"] == 13 and s["n_failed"] == 0 and s["add_rate"] == 1.0, (bg, method, s["add_rate"])
        assert summaries[f"{bg} HORN+ICP+COL"]["mean_t"] < 0.003, bg
        assert summaries[f"{bg} PNP"]["n_frames"] == 13
    assert results["evaluate"]["pck5"]["val_bg1"] >= 0.72 and results["evaluate"]["pck5"]["val_bg2"] >= 0.78


def test_demo_reports_tuning_and_held_out_test_videos(quick_demo):
    out, results = quick_demo
    report = (out / "report.md").read_text()
    assert "## Tuning videos" in report and "## Held-out test videos" in report
    test = results["test"]
    assert sorted(test["pck5"]) == sorted([*demo.TEST_VIDEOS, "all"])
    for res in (results["evaluate"], test):
        assert all(0.0 <= v <= 1.0 for v in res["pck5"].values())
        for row, turn in res["long_axis"].items():
            assert 0.0 <= turn["max_deg"] <= 180.0 and turn["n_frames"] > 0, row
    assert test["pck5"]["all"] >= 0.66  # measured 68.8 % pooled on the quick test frames (tuning 78.1 %)
    for video in demo.TEST_VIDEOS:
        assert all(test["summaries"][f"{video} {label}"]["n_frames"] > 0 for label in demo.ESTIMATES.values())
        best = test["summaries"][f"{video} HORN+ICP+COL"]  # measured: 100 % within 0.4-1.6 mm on each video
        assert best["n_failed"] == 0 and best["add_rate"] == 1.0 and best["mean_t"] < 0.003, video
        assert (out / f"estimates_{video}_color_horn.csv").is_file()
        assert f"| {video} | " in report  # its row in the targets table, with figures
    assert "PNP max turn" in report and "HORN+ICP+COL" in test["tables"]
    assert set(io.read_json(out / "demo_summary.json")["test"]["pck5"]) == set(test["pck5"])


def test_long_axis_turn_is_the_twist_about_the_axis():
    from scipy.spatial.transform import Rotation

    axis = np.array([0.0, 0.0, 1.0])
    R_gt = Rotation.from_euler("xyz", [10, -20, 30], degrees=True).as_matrix()
    twist = Rotation.from_rotvec(np.radians(25) * axis).as_matrix()
    swing = Rotation.from_rotvec(np.radians(7) * np.array([1.0, 0.0, 0.0])).as_matrix()
    assert demo.long_axis_turn_deg(R_gt, R_gt @ twist, axis) == pytest.approx(25.0)
    assert demo.long_axis_turn_deg(R_gt, R_gt @ swing, axis) == pytest.approx(0.0, abs=1e-9)
    assert demo.long_axis_turn_deg(R_gt, R_gt @ swing @ twist, axis) == pytest.approx(25.0)
    flip = Rotation.from_rotvec(np.radians(170) * -axis).as_matrix()
    assert demo.long_axis_turn_deg(R_gt, R_gt @ flip, axis) == pytest.approx(170.0)
    # the tool's long axis (the one the demo measures the turn about) is its body axis, object z
    from helpers.core import config
    from helpers.pose import add_scores, long_axis

    a = long_axis(add_scores.model_points(io.read_mesh(config.DATA_SAMPLES / "models" / "obj_000001.ply")))
    assert abs(a[2]) > 0.99


def test_demo_reruns_into_its_own_folder_but_never_into_user_data(quick_demo, tmp_path):
    out, _ = quick_demo
    assert (out / demo.OUT_MARKER).is_file()
    demo.prepare_out(out)  # a folder the demo wrote may be reused
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match="not empty and was not written by the demo"):
        demo.main(["--out", str(user)])
    assert (user / "notes.txt").read_text() == "keep me"


def test_demo_own_data_needs_every_input(tmp_path):
    with pytest.raises(ValueError, match="--calibration, --videos, --clicks, --mesh and --keypoints"):
        demo.main(["--out", str(tmp_path / "o"), "--videos", str(tmp_path)])


def test_demo_segments_need_one_entry_per_video(tmp_path):
    own = ["--calibration", str(tmp_path), "--videos", str(tmp_path / "a"), str(tmp_path / "b"), "--clicks", "a.json",
           "b1.json,b2.json", "--mesh", "m.ply", "--keypoints", "k.json", "--out", str(tmp_path / "o")]
    with pytest.raises(ValueError, match="one --segments entry per --videos folder.*got 1 for 2"):
        demo.main([*own, "--segments", "0-10,11-20"])
    assert not (tmp_path / "o").exists()


def test_demo_labels_each_segment_from_its_own_click_file(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(demo, "_run_cli", lambda step, args: calls.append((step, [str(a) for a in args])))
    monkeypatch.setattr(demo, "_label_errors", lambda video, labels: {})
    for name in ("a.json", "b.json"):
        (tmp_path / name).write_text("{}")
    (tmp_path / "poses" / "take1").mkdir(parents=True)
    (tmp_path / "poses" / "take1" / "scene_camera.json").write_text("{}")
    both = f"{tmp_path / 'a.json'},{tmp_path / 'b.json'}"
    cfg = demo.DemoConfig(out=tmp_path, videos=[tmp_path / "take1"], clicks=[both], segments=["0-386,387-611"],
                          mesh=tmp_path / "m.ply", keypoints=tmp_path / "k.json",
                          samples=False)
    demo.stage_label(cfg, tmp_path)
    step, args = calls[0]
    assert step == "label"
    i = args.index("--clicks")
    assert args[i + 1 : i + 3] == [str(tmp_path / "a.json"), str(tmp_path / "b.json")]
    assert args[args.index("--segments") + 1 : args.index("--segments") + 3] == ["0-386", "387-611"]


def test_missing_stage_input_names_the_file_and_the_command(tmp_path):
    with pytest.raises(demo.StageInputError, match=r"stage 'networks' needs .*hourglass.pt.*make checkpoints"):
        demo.stage_networks(demo.DemoConfig(out=tmp_path, checkpoints=tmp_path / "none"), tmp_path)
