"""Real frames: arrangements of a rearranged video, renders of a scanned mesh as a training source, and the LM-O
walkthrough (``python -m helpers real``) with the floor of the shipped held-out networks."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from helpers import labeling as L
from helpers import real_frames, twin
from helpers.core import geometry as g
from helpers.core import io
from helpers.core.config import DATA_SAMPLES
from helpers.networks.data import read_labelled_frames

LMO = real_frames.LMO
HELD_OUT_NETWORKS = DATA_SAMPLES / "checkpoints" / "lmo_obj8_heldout"


def _needs_lmo():
    if not (LMO / "scene_gt.json").is_file():
        pytest.skip(f"real LM-O frames {LMO} absent (set WORKBOOK_SHARED_DATA to the shared data folder)")


def _raw_pose(row) -> np.ndarray:
    """T_cam_obj (4, 4), metres, straight from the file (LM-O's fitted rotations are a little off orthonormal)."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.reshape(row["cam_R_m2c"], (3, 3)), np.asarray(row["cam_t_m2c"]) / 1000.0
    return T


def test_arrangements_of_a_hand_made_scene(tmp_path):
    """Ten frames; the object is moved 2 cm after frame 4 and turned 5 degrees after frame 7 (frame 6 has no
    marker pose): three arrangements that tile the frames."""
    cams, gt = {}, {}
    T_marker_obj = g.make_T(np.eye(3), [0.1, 0.0, 0.0])
    for f in range(10):
        if f == 5:
            T_marker_obj = g.make_T(np.eye(3), [0.12, 0.0, 0.0])
        if f == 8:
            T_marker_obj = g.make_T(g.R_from_rpy(0.0, 0.0, np.radians(5.0)), [0.12, 0.0, 0.0])
        T_cam_marker = g.make_T(g.R_from_rpy(0.1 * f, 0.0, 0.0), [0.0, 0.0, 0.6])
        cams[f] = io.Camera(K=np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]),
                            T_cam_marker=None if f == 6 else T_cam_marker)
        gt[f] = [io.GTInstance(obj_id=3, T_cam_obj=T_cam_marker @ T_marker_obj)]
    io.write_scene_camera(tmp_path / "scene_camera.json", cams)
    io.write_scene_gt(tmp_path / "scene_gt.json", gt)
    assert L.object_arrangements(tmp_path, 3) == [(0, 4), (5, 7), (8, 9)]
    assert L.object_arrangements(tmp_path, 3, tol_deg=10.0) == [(0, 4), (5, 9)]
    with pytest.raises(ValueError, match="no frame has both a marker pose and object 4"):
        L.object_arrangements(tmp_path, 4)


def test_lmo_arrangements_of_the_driller_match_its_ground_truth(tmp_path):
    """The cuts equal those found straight from scene_gt.json: where obj 8's pose relative to obj 6 jumps."""
    _needs_lmo()
    scene = L.scene_with_object_as_marker(LMO, 6, tmp_path / "scene", keep_obj_ids=[8])
    raw = json.loads((LMO / "scene_gt.json").read_text())
    starts, prev = [], None
    for fid in sorted(map(int, raw)):
        rows = {r["obj_id"]: _raw_pose(r) for r in raw[str(fid)]}
        if 6 not in rows or 8 not in rows:
            continue
        rel = np.linalg.inv(rows[6]) @ rows[8]
        if prev is None or np.linalg.norm(rel[:3, 3] - prev[:3, 3]) > 0.005:
            starts.append(fid)
        prev = rel
    ranges = L.object_arrangements(scene, 8)
    assert [a for a, _ in ranges] == starts == [3, 97, 110, 115, 402, 446, 477, 501, 521]
    assert ranges[-1][1] == 611 and all(b + 1 == a for (_, b), (a, _) in zip(ranges, ranges[1:]))


@pytest.mark.parametrize("seed", range(40))
def test_random_settings_never_use_the_test_videos_textures(seed):
    s = twin.random_setting(np.random.default_rng(seed), "r")
    assert s.table not in twin.HELD_OUT_TEXTURES and s.surround not in twin.HELD_OUT_TEXTURES
    assert s.table != s.surround and s.pose in ("flat", "side", "standing") and 3 <= s.n_strays <= 6
    assert s.orbit_radius[0] < s.orbit_radius[1] and s.orbit_elevation_deg[1] <= 85.0


def test_renders_of_a_mesh_without_colors_are_grey_and_say_so(tmp_path, capsys):
    box = trimesh.creation.box(extents=(120.0, 60.0, 40.0))  # mm, no colors
    box.export(tmp_path / "obj_000005.ply")
    obj = twin.load_object(tmp_path / "obj_000005.ply")
    assert obj.obj_id == 5 and not twin.has_colors(obj)
    np.testing.assert_allclose(obj.albedo, 0.45)
    scenes = twin.render_training_views(tmp_path / "renders", obj, n_videos=2, n_frames=2, seed=3)
    assert "has no vertex colors; it is rendered in flat grey" in capsys.readouterr().out
    items = read_labelled_frames(scenes, obj_id=5)
    assert len(items) >= 3 and all(it.keypoints.shape == (twin.N_KEYPOINTS, 3) for it in items)
    # the labels are those of the rendered object: its id, its keypoints inside its box
    for it in items:
        vis = it.keypoints[:, 2] > 0
        x, y, w, h = it.bbox
        uv = it.keypoints[vis, :2]
        assert np.all((uv[:, 0] >= x - 2) & (uv[:, 0] <= x + w + 2) & (uv[:, 1] >= y - 2) & (uv[:, 1] <= y + h + 2))
    with pytest.raises(FileExistsError):
        twin.render_training_views(tmp_path / "renders", obj, n_videos=1, n_frames=2, seed=3)


def test_renders_of_lmo_driller_carry_its_id_colors_and_keypoints(tmp_path, capsys):
    _needs_lmo()
    obj = twin.load_object(LMO / "models" / "obj_000008.ply", LMO / "keypoints_lmo.json")
    kp = io.read_keypoints(LMO / "keypoints_lmo.json", obj_id=8)
    assert obj.obj_id == 8 and twin.has_colors(obj)
    np.testing.assert_allclose(obj.keypoints, kp.points)
    scenes = twin.render_training_views(tmp_path, obj, n_videos=1, n_frames=3, seed=0)
    assert "no vertex colors" not in capsys.readouterr().out
    gt = io.read_scene_gt(scenes[0] / "scene_gt.json")
    assert {inst.obj_id for rows in gt.values() for inst in rows} == {8}
    assert len(read_labelled_frames(scenes, obj_id=8)) == 3
    with pytest.raises(ValueError, match="no labelled frames of obj_id 1"):  # the bug that dropped renders
        read_labelled_frames(scenes, obj_id=1)


def test_renders_command_refuses_bad_counts(tmp_path):
    with pytest.raises(ValueError, match="--videos"):
        twin.main_renders(["--mesh", str(tmp_path / "x.ply"), "--out", str(tmp_path / "r"), "--videos", "0"])


def test_real_command_refuses_bad_options(tmp_path):
    with pytest.raises(ValueError, match="unknown mix 'photos'"):
        real_frames.main(["--out", str(tmp_path), "--mixes", "real,photos"])
    with pytest.raises(ValueError, match="--ship copies the --final networks"):
        real_frames.main(["--out", str(tmp_path), "--ship"])
    assert real_frames.main(["--data", str(tmp_path / "absent"), "--out", str(tmp_path / "o")]) == 0
    assert not (tmp_path / "o").exists()


def test_real_prepare_refuses_a_tuning_index_beyond_the_arrangements(tmp_path):
    _needs_lmo()
    with pytest.raises(ValueError, match="tune must index one of the first 5 labelled arrangements; got 5"):
        real_frames.prepare(tmp_path, tune=5)


def test_real_walkthrough_runs_and_the_shipped_held_out_networks_keep_their_floor(tmp_path):
    """Quick mode: labels per arrangement, composites, renders, 4 training steps, predict + PnP -> BOP19 CSV ->
    scores; the networks shipped in lmo_obj8_heldout (trained on the training arrangements only) scored on the
    test arrangement, which neither training nor tuning saw."""
    _needs_lmo()
    from helpers.networks.checkpoint import keypoint_network_file

    if not keypoint_network_file(HELD_OUT_NETWORKS).is_file():
        pytest.skip(f"shipped networks {HELD_OUT_NETWORKS} absent")
    assert real_frames.main(["--out", str(tmp_path), "--mixes", "renders", "--score", str(HELD_OUT_NETWORKS)]) == 0
    scores = json.loads((tmp_path / "scores_renders_1_scored.json").read_text())
    plan = scores["plan"]
    assert plan["roles"]["test"] == [521, 611] and plan["roles"]["tune"] == [402, 445]
    assert all(row["median_px"] < 4.0 for row in plan["labelled"])  # labels from 2 px clicks, per arrangement
    # the test frames' CSV holds BOP19 rows of obj 8 only
    rows = (tmp_path / "networks" / "renders" / "test_pnp.csv").read_text().splitlines()
    assert rows[0] == "scene_id,im_id,obj_id,score,R,t,time" and all(r.split(",")[2] == "8" for r in rows[1:])
    shipped = scores["test"]["lmo_obj8_heldout"]
    assert shipped["n_frames"] == 16 and shipped["n_visible"] == 16
    print(real_frames.format_scores({"lmo_obj8_heldout": shipped}))
    assert shipped["add"] >= FLOOR["add"]
    assert shipped["pck10"] >= FLOOR["pck10"]
    assert shipped["iou50"] >= FLOOR["iou50"]
    # the PnP pose refined on the keypoints it leaves unhidden (real --visible-only), as LM-O's figure
    mesh = real_frames.LMO / "models" / f"obj_{real_frames.OBJ_ID:06d}.ply"
    visible = real_frames.evaluate(HELD_OUT_NETWORKS, tmp_path / "test", tmp_path / "test_visible_pnp.csv",
                                   pnp_args=("--visible-only", "--mesh", str(mesh)))
    assert visible["add"] >= FLOOR["add_visible_pnp"], visible["add"]


#: the shipped held-out networks' figures on the test arrangement (the pretrained detector trained with clutter
#: renders and EfficientNet-Lite0 on 32 surface keypoints, chosen on the tuning arrangement; `make
#: real-checkpoints`, seeded; measured ADD-0.1d 2/16 frames, PCK@10px 111/194 visible keypoints, IoU >= 0.5 13/16
#: frames; docs/results.md), one frame or three keypoints lower for PnP-RANSAC's and the CPU's run-to-run
#: differences; a regression below them fails. With the pose refined on the unhidden keypoints (the step the tuning
#: data chose, docs/results.md) ADD-0.1d measured 1/16 frames: its floor is that frame
FLOOR = {"add": 1 / 16, "add_visible_pnp": 1 / 16, "pck10": 108 / 194, "iou50": 12 / 16}


def test_arrangement_starts_by_hand():
    """Four poses: still, 6 mm along x (a move), then 3 degrees about z (a turn); 1 mm and 1 degree are noise."""
    T0 = g.make_T(np.eye(3), [0.1, 0.0, 0.0])
    T1 = g.make_T(np.eye(3), [0.101, 0.0, 0.0])
    T2 = g.make_T(np.eye(3), [0.107, 0.0, 0.0])
    T3 = g.make_T(g.R_from_rpy(0.0, 0.0, np.radians(3.0)), [0.107, 0.0, 0.0])
    T4 = g.make_T(g.R_from_rpy(0.0, 0.0, np.radians(4.0)), [0.107, 0.0, 0.0])
    assert L.arrangement_starts(np.stack([T0, T1, T2, T3, T4])).tolist() == [0, 2, 3]
    assert L.arrangement_starts(np.stack([T0, T1, T2, T3, T4]), tol_mm=10.0, tol_deg=5.0).tolist() == [0]
    assert L.arrangement_starts(T0[None]).tolist() == [0]
    with pytest.raises(ValueError, match=r"T_marker_obj must be \(F, 4, 4\) with F >= 1; got shape \(0, 4, 4\)"):
        L.arrangement_starts(np.zeros((0, 4, 4)))


def test_the_arrangement_grader_accepts_the_reference_and_refuses_a_translation_only_answer(capsys):
    from helpers.exercises import check_arrangement_starts

    assert check_arrangement_starts(L.arrangement_starts)

    def moves_only(T, tol_mm, tol_deg):
        d = 1000 * np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
        return np.concatenate([[0], 1 + np.flatnonzero(d > tol_mm)])

    assert not check_arrangement_starts(moves_only)
    assert not check_arrangement_starts(lambda T, a, b: None)
    assert "not attempted yet" in capsys.readouterr().out


def test_real_final_best_trains_the_mix_chosen_on_the_tuning_arrangement(tmp_path, capsys):
    """Quick mode: two mixes scored on the tuning arrangement, the best of them trained on every arrangement;
    nothing is shipped without --ship."""
    _needs_lmo()
    with pytest.raises(ValueError, match="--final best chooses among the --mixes trained in this run"):
        real_frames.main(["--out", str(tmp_path), "--mixes", "real", "--final", "best"])
    shipped = sorted(p.stat().st_mtime for p in real_frames.SHIPPED.glob("*.pt"))
    assert real_frames.main(["--out", str(tmp_path), "--mixes", "real,composites", "--final", "best"]) == 0
    out = capsys.readouterr().out
    scores = json.loads(next(tmp_path.glob("scores_real_composites_final_*.json")).read_text())
    tuning = scores["tuning"]
    best = max(tuning, key=lambda m: (tuning[m]["add"], tuning[m]["pck10"]))
    assert f"chosen on the tuning arrangement: {best}" in out
    assert all((tmp_path / "networks" / f"final_{best}" / f"{k}.pt").is_file() for k in ("detector", "hourglass"))
    assert sorted(p.stat().st_mtime for p in real_frames.SHIPPED.glob("*.pt")) == shipped


def test_each_network_trains_on_its_own_mix(tmp_path, capsys):
    """Quick mode: the pretrained detector on the click labels' boxes of the real frames and the composites (half
    each), beside EfficientNet-Lite0 on 12 surface keypoints of the real frames only; the checkpoints record it."""
    import importlib

    from helpers.networks import pretrained
    from helpers.networks.checkpoint import load_checkpoint

    _needs_lmo()
    if importlib.util.find_spec(pretrained.IMAGENET_MODULE) is None:
        pytest.skip(f"the optional wheel {pretrained.IMAGENET_WHEEL} is not installed")
    with pytest.raises(ValueError, match="--surface-keypoints must be at least 4 .*; got 3"):
        real_frames.main(["--out", str(tmp_path), "--mixes", "lookalikes", "--surface-keypoints", "3"])
    with pytest.raises(ValueError, match="in_size must be a multiple of 32, >= 64; got 100"):
        real_frames.main(["--out", str(tmp_path), "--keypoint-net", "efficientnet", "--in-size", "100"])
    assert not any(tmp_path.iterdir())
    assert real_frames.main(["--out", str(tmp_path), "--mixes", "real", "--detector-net", "efficientnet_detector",
                             "--keypoint-net", "efficientnet", "--surface-keypoints", "12",
                             "--detector-mix", "composites", "--in-size", "96"]) == 0
    out = capsys.readouterr().out
    n_real = len(read_labelled_frames([tmp_path / "train"], obj_id=real_frames.OBJ_ID))
    n_comp = real_frames.QUICK_SIZES["composites"]
    assert f"training on {2 * n_comp} frames ({n_real} real, {n_comp} composites available)" in out  # the detector
    assert f"training on {n_real} frames ({n_real} real, 0 composites available)" in out  # the keypoint network
    ck = tmp_path / "networks" / "real"
    det, _ = load_checkpoint(ck / "efficientnet_detector.pt", kind="efficientnet_detector")
    net, meta = load_checkpoint(ck / "efficientnet.pt", kind="efficientnet")
    assert det.config.obj_id == real_frames.OBJ_ID and net.config.n_keypoints == 12 and len(meta["keypoints_mm"]) == 12
    assert net.config.in_size == 96  # --in-size: the keypoint network's crop
    assert not (ck / "detector.pt").exists() and not (ck / "hourglass.pt").exists()
    # both kinds of composites again with the surface keypoints (the lookalikes mix trains on these), 12 each
    for folder in ("composites", "composites_lookalike"):
        kp = io.read_scene_kpts(tmp_path / "surface12" / folder / "scene_kpts.json")
        assert len(kp) == n_comp and all(rows[0]["keypoints"].shape == (12, 3) for rows in kp.values())
    # the renders again with the surface keypoints: the same views among LM-O's other meshes, 12 keypoints each
    videos = sorted((tmp_path / "surface12" / "renders").glob("render_*"))
    assert len(videos) == real_frames.QUICK_SIZES["render_videos"]
    for video in videos:
        kp = io.read_scene_kpts(video / "scene_kpts.json")
        assert all(rows[0]["keypoints"].shape == (12, 3) for rows in kp.values())
        same = tmp_path / "renders" / video.name
        assert io.read_json(video / "twin_gt.json")["distractors"] == io.read_json(same / "twin_gt.json")["distractors"]
        for f in (video / "rgb").iterdir():
            np.testing.assert_array_equal(io.read_image(f), io.read_image(same / "rgb" / f.name))
