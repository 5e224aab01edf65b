"""Tests for helpers.pose.metrics (the paper's errors and tables, hand-computed) and helpers.pose.add_scores
(ADD / ADD-S, the 2D error, 5 cm / 5 deg, added to the tables), and the evaluate CLI."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from helpers.core import geometry as g
from helpers.core import io
from helpers.pose import add_scores, metrics
from helpers.pose.cli import main_evaluate

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])


def T_of(rpy=(0.0, 0.0, 0.0), t=(0.0, 0.0, 1.0)):
    return g.make_T(g.R_from_rpy(*rpy), t)


def test_translation_and_geodesic_rotation_by_hand():
    T_gt = T_of((0.1, 0.2, 0.3), (0.1, 0.0, 1.0))
    T_est = T_gt.copy()
    T_est[:3, 3] += [0.03, 0.0, -0.04]
    assert metrics.translation_error(T_est, T_gt) == pytest.approx(0.05)
    T_est = g.make_T(T_gt[:3, :3] @ g.R_z(np.radians(7.0)), T_gt[:3, 3])
    assert metrics.rotation_error(T_est, T_gt) == pytest.approx(7.0)


def test_signed_rpy_error_is_of_R_gt_T_times_R_est():
    R_gt = g.R_from_rpy(0.4, -0.3, 2.0)
    d = np.radians([3.0, -5.0, 8.0])
    T_est = g.make_T(R_gt @ g.R_from_rpy(*d), [0, 0, 1])
    np.testing.assert_allclose(metrics.rpy_error(T_est, g.make_T(R_gt, [0, 0, 1])), [3.0, -5.0, 8.0], atol=1e-9)
    # the other order has the opposite sign for a single-axis error
    T_est = g.make_T(R_gt @ g.R_y(np.radians(-4.0)), [0, 0, 1])
    assert metrics.rpy_error(T_est, g.make_T(R_gt, [0, 0, 1]))[1] == pytest.approx(-4.0)


def test_add_and_adds_by_hand():
    pts = np.array([[0.05, 0, 0], [-0.05, 0, 0], [0, 0.05, 0], [0, -0.05, 0]])
    T_gt = T_of()
    T_shift = T_of(t=(0.01, 0.0, 1.0))
    assert add_scores.add_error(T_shift, T_gt, pts) == pytest.approx(0.01)
    # a quarter turn about z maps this symmetric cross onto itself: ADD-S is 0 while ADD is not
    T_rot = T_of(rpy=(0, 0, np.pi / 2))
    assert add_scores.adds_error(T_rot, T_gt, pts) == pytest.approx(0.0, abs=1e-12)
    assert add_scores.add_error(T_rot, T_gt, pts) == pytest.approx(0.05 * np.sqrt(2))


def test_projection_error_by_hand():
    pts = np.array([[0.0, 0, 0], [0.01, 0, 0]])
    # 1 cm sideways at 1 m with fx = 600 is 6 px
    assert add_scores.projection_error(T_of(t=(0.01, 0, 1.0)), T_of(), pts, K) == pytest.approx(6.0)


def test_model_diameter_and_points():
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    assert add_scores.model_diameter(cube.vertices) == pytest.approx(np.sqrt(3))
    assert add_scores.model_points(cube).shape == (8, 3)
    big = trimesh.creation.icosphere(subdivisions=5)
    assert add_scores.model_points(big, max_points=500).shape == (500, 3)


def _errors():
    pts = np.random.default_rng(0).uniform(-0.1, 0.1, (50, 3))
    T_gt = T_of((0.2, 0.1, -0.3), (0.0, 0.0, 0.8))
    out = []
    for i, (dr, dt) in enumerate([((2.0, -4.0, 1.0), 0.01), ((-6.0, 2.0, 1.0), 0.02), ((1.0, 1.0, -8.0), 0.07)]):
        T_est = g.make_T(T_gt[:3, :3] @ g.R_from_rpy(*np.radians(dr)), T_gt[:3, 3] + [dt, 0, 0])
        out.append(add_scores.pose_scores(T_est, T_gt, pts, K, im_id=i))
    out.append(add_scores.pose_scores(None, T_gt, pts, K, im_id=9))
    return out


def test_the_papers_summary_has_the_tables_figures_only():
    errs = [metrics.pose_errors(T_of((0.0, 0.0, np.radians(3.0)), (0.01, 0.0, 1.0)), T_of(), im_id=0),
            metrics.pose_errors(None, T_of(), im_id=1)]
    assert errs[0].ok and errs[0].yaw == pytest.approx(3.0) and errs[0].t_err == pytest.approx(0.01)
    s = metrics.summarize(errs)
    assert s["n_frames"] == 2 and s["n_failed"] == 1 and s["peak_rpy"][2] == pytest.approx(3.0)
    assert not any("rate" in k for k in s) and "diameter" not in s
    text = metrics.format_tables({"BG2 horn": s})
    assert "Table I" in text and "Table II" in text and "paper BG2" in text and "ADD" not in text


def test_summarize_counts_failures_and_uses_signed_and_absolute_rpy():
    errs = _errors()
    assert not errs[3].ok and errs[3].reason == "no pose"
    paper = metrics.summarize(errs)
    s = add_scores.summarize_scores(errs, diameter=0.3)
    assert {k: s[k] for k in paper} == paper  # the paper's figures, the scores beside them
    assert s["n_frames"] == 4 and s["n_failed"] == 1
    assert s["mean_t"] == pytest.approx((0.01 + 0.02 + 0.07) / 3)
    assert s["peak_t"] == pytest.approx(0.07)
    np.testing.assert_allclose(s["mean_rpy"], [-1.0, -1 / 3, -2.0], atol=0.05)
    np.testing.assert_allclose(s["mean_abs_rpy"], [3.0, 7 / 3, 10 / 3], atol=0.05)
    np.testing.assert_allclose(s["peak_rpy"], [6.0, 4.0, 8.0], atol=0.05)
    # 5 cm / 5 deg: only frame 0 (4.6 deg geodesic, 1 cm); the failure counts in the denominator
    assert s["cm_deg_rate"] == pytest.approx(1 / 4)
    assert 0 <= s["add_rate"] <= 3 / 4


def test_summarize_all_failed():
    s = add_scores.summarize_scores([add_scores.pose_scores(None, T_of(), np.zeros((2, 3)), K)], 0.2)
    assert s["n_failed"] == 1 and np.isnan(s["mean_t"]) and s["add_rate"] == 0.0


def test_format_tables_prints_the_papers_numbers():
    s = add_scores.summarize_scores(_errors(), 0.3)
    text = add_scores.score_tables({"BG1 horn": s, "other": s})
    assert "Table I" in text and "Table II" in text
    assert "-2.275" in text and "10.364" in text and "0.0360" in text  # paper BG1 rows
    assert "1/4" in text


def test_read_bop_results_rejects_bad_files(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="BOP19 header"):
        metrics.read_bop_results(p)
    p.write_text("scene_id,im_id,obj_id,score,R,t,time\n0,1,1,0.5,1 0 0 0 1 0 0 0 1,0 0\n")
    with pytest.raises(ValueError, match="7 comma-separated"):
        metrics.read_bop_results(p)
    with pytest.raises(FileNotFoundError):
        metrics.read_bop_results(tmp_path / "none.csv")


def _scene(root):
    cams = {0: io.Camera(K=K), 4: io.Camera(K=K), 8: io.Camera(K=K)}
    T_gt = T_of((0.1, -0.2, 0.3), (0.02, -0.01, 0.7))
    io.write_scene_camera(root / "scene_camera.json", cams)
    io.write_scene_gt(root / "scene_gt.json", {f: [io.GTInstance(1, T_gt)] for f in cams})
    mesh = trimesh.creation.box(extents=(290.0, 110.0, 70.0))  # mm, as BOP files are
    mesh.export(root / "obj.ply")
    return T_gt


def test_evaluate_scene_and_cli(tmp_path, capsys):
    root = tmp_path / "val_bg2"
    T_gt = _scene(root)
    T_est = T_gt.copy()
    T_est[:3, 3] += [0.005, 0, 0]
    csv = tmp_path / "r.csv"
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for fid, score in ((0, 0.9), (4, 0.8)):  # frame 8 has no estimate
        R = " ".join(f"{x:.9f}" for x in T_est[:3, :3].ravel())
        t = " ".join(f"{x:.4f}" for x in T_est[:3, 3] * 1000)
        lines.append(f"0,{fid},1,{score},{R},{t},0.01")
    csv.write_text("\n".join(lines) + "\n")
    scene = io.BopScene(root)
    pts = add_scores.model_points(io.read_mesh(root / "obj.ply"))
    errs = add_scores.scene_scores(metrics.read_bop_results(csv), scene, pts)
    paper = metrics.evaluate_scene(metrics.read_bop_results(csv), scene)
    assert [(e.im_id, e.ok, e.t_err) for e in paper] == [(e.im_id, e.ok, e.t_err) for e in errs]
    assert [e.im_id for e in errs] == [0, 4, 8] and [e.ok for e in errs] == [True, True, False]
    assert errs[0].t_err == pytest.approx(0.005, abs=1e-6) and errs[0].add == pytest.approx(0.005, abs=1e-6)
    assert main_evaluate([str(csv), str(root), "--mesh", str(root / "obj.ply"), "--json",
                          str(tmp_path / "e.json")]) == 0
    out = capsys.readouterr().out
    assert "paper BG2" in out and "1/3" in out and "frames without a pose (1): [8]" in out
    assert io.read_json(tmp_path / "e.json")["summary"]["n_failed"] == 1
