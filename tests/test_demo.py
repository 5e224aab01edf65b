"""Tests of helpers.demo: the whole pipeline in quick mode through the command line, and its bad inputs."""

from __future__ import annotations

import pytest

from helpers import demo
from helpers.core import io as bio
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
            rows = bio.read_json(out / "demo_summary.json")["estimate"]
            assert f"{video}/{method}" in rows
            assert (out / f"estimates_{video}_{method}.csv").is_file()
    # the tables are the evaluation of what the estimate stage wrote: every row has a figure, failures counted
    for name, s in results["evaluate"]["summaries"].items():
        assert s["n_frames"] > 0 and s["n_failed"] <= s["n_frames"], name


def test_demo_reruns_into_its_own_folder_but_never_into_user_data(quick_demo, tmp_path):
    out, _ = quick_demo
    assert (out / demo.OUT_MARKER).is_file()
    demo._prepare_out(out)  # a folder the demo wrote may be reused
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match="not empty and was not written by the demo"):
        demo.main(["--out", str(user)])
    assert (user / "notes.txt").read_text() == "keep me"


def test_demo_own_data_needs_every_input(tmp_path):
    with pytest.raises(ValueError, match="--calibration, --videos, --clicks, --mesh and --keypoints"):
        demo.main(["--out", str(tmp_path / "o"), "--videos", str(tmp_path)])


def test_missing_stage_input_names_the_file_and_the_command(tmp_path):
    with pytest.raises(demo.StageInputError, match=r"stage 'networks' needs .*hourglass.pt.*make checkpoints"):
        demo.stage_networks(demo.DemoConfig(out=tmp_path, checkpoints=tmp_path / "none"), tmp_path)
