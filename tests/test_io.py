"""Tests of helpers.io: round trips of every format, atomic no-overwrite writes, bad files, and the real LM-O scene."""

import json
import warnings

import cv2
import numpy as np
import pytest

from helpers.core import geometry as g
from helpers.core import io
from helpers.core.config import SHARED_DATA

LMO = SHARED_DATA / "lmo_scene2_dev"
K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])


def _T(seed=0):
    rng = np.random.default_rng(seed)
    return g.make_T(g.R_from_rpy(*rng.uniform(-3, 3, 3)), rng.uniform(-0.5, 0.5, 3) + [0, 0, 1])


def test_scene_camera_round_trip_in_mm(tmp_path):
    cams = {
        7: io.Camera(K=K, depth_scale=0.1, T_cam_marker=_T(1), dist=np.array([-0.1, 0.01, 0, 0, 0]),
                          extra={"board_visible": True}),
        3: io.Camera(K=K),
    }
    p = io.write_scene_camera(tmp_path / "scene_camera.json", cams)
    raw = json.loads(p.read_text())
    assert list(raw) == ["3", "7"]  # sorted, ids kept
    assert np.allclose(raw["7"]["cam_t_w2c"], _T(1)[:3, 3] * 1000)  # mm on disk
    back = io.read_scene_camera(p)
    assert list(back) == [3, 7]
    assert np.allclose(back[7].T_cam_marker, _T(1), atol=1e-12)
    assert back[3].T_cam_marker is None and back[3].dist is None
    assert back[7].extra == {"board_visible": True}
    assert back[7].depth_scale == 0.1


def test_writes_refuse_to_overwrite(tmp_path):
    p = tmp_path / "scene_gt.json"
    gt = {0: [io.GTInstance(1, _T(2))]}
    io.write_scene_gt(p, gt)
    before = p.read_text()
    with pytest.raises(FileExistsError, match="overwrite=True"):
        io.write_scene_gt(p, {0: []})
    assert p.read_text() == before
    io.write_scene_gt(p, {0: []}, overwrite=True)
    assert io.read_scene_gt(p) == {0: []}
    assert not list(tmp_path.glob(".*tmp"))  # no temporary files left behind


def test_atomic_text_stream_appears_whole_or_not_at_all(tmp_path):
    p = tmp_path / "big.json"
    with io.atomic_text_stream(p) as f:
        f.write("{")
        assert not p.exists()  # nothing at the path until the block ends
        f.write("}\n")
    assert p.read_text() == "{}\n"
    with pytest.raises(FileExistsError, match="overwrite=True"):
        with io.atomic_text_stream(p):
            pass
    with pytest.raises(RuntimeError, match="half-way"):
        with io.atomic_text_stream(p, overwrite=True) as f:
            f.write("[")
            raise RuntimeError("an error half-way")
    assert p.read_text() == "{}\n" and not list(tmp_path.glob(".*tmp"))


def test_scene_gt_and_info_round_trip(tmp_path):
    gt = {5: [io.GTInstance(1, _T(3)), io.GTInstance(2, _T(4))]}
    io.write_scene_gt(tmp_path / "gt.json", gt)
    back = io.read_scene_gt(tmp_path / "gt.json")
    assert [i.obj_id for i in back[5]] == [1, 2]
    assert np.allclose(back[5][1].T_cam_obj, _T(4))
    info = {5: [{"bbox_obj": [1, 2, 3, 4], "bbox_visib": [1, 2, 3, 3], "visib_fract": 0.9}]}
    io.write_scene_gt_info(tmp_path / "info.json", info)
    assert io.read_scene_gt_info(tmp_path / "info.json") == info


def test_scene_kpts_round_trip(tmp_path):
    kp = np.array([[10.5, 20.25, 1], [30.0, 40.0, 0]])
    io.write_scene_kpts(tmp_path / "k.json", {2: [{"obj_id": 1, "keypoints": kp}]})
    back = io.read_scene_kpts(tmp_path / "k.json")
    assert np.allclose(back[2][0]["keypoints"], kp)


def test_keypoints_json_and_pp_round_trip(tmp_path):
    kp = io.Keypoints(points=np.array([[0.01, 0.02, 0.03], [-0.1, 0.0, 0.2], [0, 0, 0]]), names=["tip", "a", "b"])
    io.write_keypoints(tmp_path / "kp.json", kp)
    raw = json.loads((tmp_path / "kp.json").read_text())
    assert raw["units"] == "mm" and np.allclose(raw["keypoints"][0], [10, 20, 30])
    back = io.read_keypoints(tmp_path / "kp.json")
    assert np.allclose(back.points, kp.points) and back.names == kp.names
    io.write_keypoints(tmp_path / "kp.pp", kp)
    pp = io.read_keypoints(tmp_path / "kp.pp")
    assert np.allclose(pp.points, kp.points, atol=1e-9) and pp.names == kp.names


def test_meshlab_pp_from_meshlab(tmp_path):
    # A file as MeshLab 2022 writes it (inactive points are skipped).
    (tmp_path / "m.pp").write_text(
        "<!DOCTYPE PickedPoints>\n<PickedPoints>\n <DocumentData>\n"
        "  <DateTime time=\"10:00:00\" date=\"2023-01-01\"/>\n"
        "  <User name=\"me\"/>\n  <DataFileName name=\"tool.ply\"/>\n  <templateName name=\"\"/>\n </DocumentData>\n"
        " <point x=\"1.5\" y=\"-2\" z=\"30\" active=\"1\" name=\"0\"/>\n"
        " <point x=\"9\" y=\"9\" z=\"9\" active=\"0\" name=\"1\"/>\n"
        " <point x=\"0\" y=\"0\" z=\"100\" active=\"1\" name=\"2\"/>\n</PickedPoints>\n"
    )
    kp = io.read_pp(tmp_path / "m.pp")
    assert np.allclose(kp.points, [[0.0015, -0.002, 0.03], [0, 0, 0.1]]) and kp.names == ["0", "2"]


def test_clicks_round_trip(tmp_path):
    clicks = io.Clicks(obj_id=1, frames={12: {0: np.array([1.0, 2.0]), 7: np.array([3.0, 4.0])}, 3: {1: [5, 6]}})
    io.write_clicks(tmp_path / "c.json", clicks)
    back = io.read_clicks(tmp_path / "c.json")
    assert list(back.frames) == [3, 12] and back.n_clicks() == 3
    assert np.allclose(back.frames[12][7], [3, 4])


def test_intrinsics_yaml_is_opencv_readable(tmp_path):
    intr = io.Camera(K=K, dist=np.array([-0.2, 0.1, 0.001, 0.002, -0.05]), width=640, height=480, rms=0.31,
                         extra={"per_view_errors": np.array([0.3, 0.32]), "flags": 2.0})
    p = io.write_intrinsics(tmp_path / "intrinsics.yml", intr)
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    assert np.allclose(fs.getNode("camera_matrix").mat(), K)
    assert int(fs.getNode("image_width").real()) == 640
    fs.release()
    back = io.read_intrinsics(p)
    assert np.allclose(back.dist, intr.dist) and back.rms == pytest.approx(0.31)
    assert np.allclose(back.extra["per_view_errors"].reshape(-1), [0.3, 0.32])
    with pytest.raises(FileExistsError):
        io.write_intrinsics(p, intr)


def test_marker_object_points_follow_opencv_order(tmp_path):
    m = io.Marker(inner_corners=(9, 6), square=0.025)
    pts = m.object_points()
    assert pts.shape == (54, 3)
    assert np.allclose(pts[1], [0.025, 0, 0]) and np.allclose(pts[9], [0, 0.025, 0])  # cols run fastest
    io.write_marker(tmp_path / "marker.json", m)
    assert json.loads((tmp_path / "marker.json").read_text())["square_mm"] == 25.0
    assert io.read_marker(tmp_path / "marker.json").square == pytest.approx(0.025)


def test_depth_round_trip_and_image_io(tmp_path):
    d = np.array([[0.0, 1.234], [np.nan, 0.5]])
    io.write_depth(tmp_path / "d.png", d, depth_scale=0.1)
    back = io.read_depth(tmp_path / "d.png", depth_scale=0.1)
    assert np.allclose(back, [[0, 1.234], [0, 0.5]], atol=1e-4)
    img = np.zeros((4, 5, 3), np.uint8)
    img[..., 0] = 200  # red channel stays red through BGR files
    io.write_image(tmp_path / "i.png", img)
    assert io.read_image(tmp_path / "i.png")[0, 0].tolist() == [200, 0, 0]
    with pytest.raises(ValueError, match="overflows uint16"):
        io.write_depth(tmp_path / "big.png", np.full((2, 2), 100.0))


def test_link_scene_images(tmp_path):
    (tmp_path / "src" / "rgb").mkdir(parents=True)
    (tmp_path / "src" / "rgb" / "000000.png").write_bytes(b"x")
    made = io.link_scene_images(tmp_path / "src", tmp_path / "dst")
    assert [p.name for p in made] == ["rgb"]
    assert (tmp_path / "dst" / "rgb" / "000000.png").read_bytes() == b"x"


# ---------------------------------------------------------------- bad files


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.json"):
        io.read_scene_gt(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="bad.json is not valid JSON"):
        io.read_clicks(tmp_path / "bad.json")
    (tmp_path / "cam.json").write_text(json.dumps({"0": {"depth_scale": 1.0}}))
    with pytest.raises(ValueError, match="frame 0 is missing the key 'cam_K'"):
        io.read_scene_camera(tmp_path / "cam.json")
    (tmp_path / "cam2.json").write_text(json.dumps({"0": {"cam_K": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_R_w2c": [1] * 9,
                                                         "cam_t_w2c": [0, 0, 0]}}))
    with pytest.raises(ValueError, match="cam_R_w2c is not a rotation"):
        io.read_scene_camera(tmp_path / "cam2.json")
    (tmp_path / "gt.json").write_text(json.dumps({"0": [{"obj_id": 1, "cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1]}]}))
    with pytest.raises(ValueError, match="missing the key 'cam_t_m2c'"):
        io.read_scene_gt(tmp_path / "gt.json")
    (tmp_path / "clicks.json").write_text(json.dumps({"obj_id": 1, "frames": {"x": {}}}))
    with pytest.raises(ValueError, match="frame id 'x' is not an integer"):
        io.read_clicks(tmp_path / "clicks.json")
    (tmp_path / "clicks2.json").write_text(json.dumps({"obj_id": 1, "frames": {"3": {"0": [1.0]}}}))
    with pytest.raises(ValueError, match="frame 3 keypoint 0 must have 2 numbers"):
        io.read_clicks(tmp_path / "clicks2.json")
    (tmp_path / "x.pp").write_text("<PickedPoints><point x='a'/>")
    with pytest.raises(ValueError, match="not a valid MeshLab"):
        io.read_pp(tmp_path / "x.pp")
    (tmp_path / "img.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="could not be decoded"):
        io.read_image(tmp_path / "img.png")
    with pytest.raises(FileNotFoundError, match="not a BOP scene"):
        io.BopScene(tmp_path)
    (tmp_path / "mesh.ply").write_text("ply\nformat ascii 1.0\nend_header\n")
    with pytest.raises(ValueError, match="mesh.ply"):
        io.read_mesh(tmp_path / "mesh.ply")


def test_yaml_missing_key(tmp_path):
    p = tmp_path / "i.yml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", K)
    fs.release()
    with pytest.raises(ValueError, match="missing the key 'distortion_coefficients'"):
        io.read_intrinsics(p)


# ---------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def lmo():
    if not (LMO / "scene_camera.json").is_file():
        pytest.skip(f"real LM-O scene absent: {LMO} (set WORKBOOK_SHARED_DATA to the shared data folder)")
    with pytest.warns(UserWarning, match="re-orthonormalised"):  # its fitted ground truth (next test)
        return io.BopScene(LMO)


def test_real_ground_truth_rotations_are_re_orthonormalised_with_a_warning(lmo):
    """LM-O's worst rotation, frame 65 obj 8, is off orthonormal by 0.0020 (det 1.0029): read as the nearest
    rotation, with a warning naming the file, the frame, the obj_id and the size."""
    with pytest.warns(UserWarning, match=r"scene_gt.json: \d+ rotations .* re-orthonormalised .*"
                                         r"frame 65 instance 3 \(obj_id 8\): max \|R R\^T - I\| = 0.002, det = 1.0029"):
        gt = io.read_scene_gt(LMO / "scene_gt.json")
    R_file = np.reshape(json.loads((LMO / "scene_gt.json").read_text())["65"][3]["cam_R_m2c"], (3, 3))
    R = gt[65][3].T_cam_obj[:3, :3]
    assert gt[65][3].obj_id == 8
    assert np.abs(R @ R.T - np.eye(3)).max() < 1e-12 and np.isclose(np.linalg.det(R), 1.0)
    u, _, vt = np.linalg.svd(R_file)
    assert np.allclose(R, u @ vt, atol=1e-12) and np.abs(R - R_file).max() < 2e-3


def test_rotation_tolerance_of_bop_files(tmp_path):
    """Up to io.ROTATION_TOL = 0.02 (max |R R^T - I|) a rotation is re-orthonormalised with a warning; beyond it,
    refused."""
    assert io.ROTATION_TOL == 0.02
    R = g.R_from_rpy(0.3, -0.2, 1.0)
    for scale, ok in ((1.0, True), (1.004, True), (1.0105, False)):  # |R R^T - I| = 0, 0.008, 0.021
        Rs = np.diag([scale, 1.0, 1.0]) @ R  # R R^T - I = diag(scale^2 - 1, 0, 0)
        p = tmp_path / f"gt{scale}.json"
        p.write_text(json.dumps({"7": [{"obj_id": 5, "cam_R_m2c": Rs.ravel().tolist(), "cam_t_m2c": [0, 0, 500]}]}))
        pc = tmp_path / f"cam{scale}.json"
        pc.write_text(json.dumps({"7": {"cam_K": K.ravel().tolist(), "cam_R_w2c": Rs.ravel().tolist(),
                                        "cam_t_w2c": [0, 0, 500]}}))
        if scale == 1.0:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # an orthonormal rotation reads without a warning
                assert np.allclose(io.read_scene_gt(p)[7][0].T_cam_obj[:3, :3], R)
        elif ok:
            with pytest.warns(UserWarning, match=r"gt1.004.json: 1 rotations .* frame 7 instance 0 \(obj_id 5\): "
                                                 r"max \|R R\^T - I\| = 0.008"):
                T = io.read_scene_gt(p)[7][0].T_cam_obj
            assert np.allclose(T[:3, :3], R, atol=2e-3) and np.allclose(T[:3, 3], [0, 0, 0.5])
            with pytest.warns(UserWarning, match=r"cam1.004.json: 1 rotations .* frame 7: max"):
                io.read_scene_camera(pc)
        else:
            with pytest.raises(ValueError, match=r"gt1.0105.json: frame 7 instance 0 \(obj_id 5\).cam_R_m2c is not a "
                               r"rotation matrix: max \|R R\^T - I\| = 0.0211 \(ROTATION_TOL = 0.02\)"):
                io.read_scene_gt(p)
            with pytest.raises(ValueError, match=r"cam1.0105.json: frame 7.cam_R_w2c is not a rotation matrix"):
                io.read_scene_camera(pc)
    p = tmp_path / "mirror.json"
    mirror = np.diag([1, 1, -1]).ravel().tolist()
    p.write_text(json.dumps({"0": [{"obj_id": 1, "cam_R_m2c": mirror, "cam_t_m2c": [0] * 3}]}))
    with pytest.raises(ValueError, match=r"not a rotation matrix.*det = -1"):
        io.read_scene_gt(p)


def test_reads_real_lmo_scene_unchanged(lmo, tmp_path):
    assert len(lmo.frame_ids) == 100 and lmo.frame_ids[:3] == [3, 8, 17]  # ids as the file has them
    assert np.allclose(lmo.cameras[3].K[0], [572.4114, 0, 325.2611])
    d = lmo.depth(3)
    assert d.dtype == np.float32 and 0.3 < np.median(d[d > 0]) < 2.0  # metres
    # writing what we read gives back the same numbers (mm on disk)
    io.write_scene_gt(tmp_path / "gt.json", lmo.gt)
    src = json.loads((LMO / "scene_gt.json").read_text())
    ours = json.loads((tmp_path / "gt.json").read_text())
    assert np.allclose(src["3"][0]["cam_t_m2c"], ours["3"][0]["cam_t_m2c"], atol=1e-6)
    kp = io.read_keypoints(LMO / "keypoints_lmo.json", obj_id=6)
    assert kp.points.shape[1] == 3 and np.abs(kp.points).max() < 0.2


def test_lmo_models_project_inside_gt_boxes(lmo):
    """Project every model's vertices with its GT pose: they must fall in the GT bbox_obj (a few px of slack)."""
    info = io.read_models_info(LMO / "models" / "models_info.json")
    meshes = {oid: io.read_mesh(LMO / "models" / f"obj_{oid:06d}.ply") for oid in info if
              (LMO / "models" / f"obj_{oid:06d}.ply").is_file()}
    assert meshes
    checked = 0
    for fid in lmo.frame_ids[::10]:
        for inst, box in zip(lmo.gt[fid], lmo.gt_info[fid]):
            mesh = meshes[inst.obj_id]
            assert mesh.extents.max() < 0.5  # metres, not mm
            v = g.transform_points(inst.T_cam_obj, mesh.vertices[::20])
            uv = g.project_points(v, lmo.cameras[fid].K)
            x, y, w, h = box["bbox_obj"]
            inside = (uv[:, 0] >= x - 3) & (uv[:, 0] <= x + w + 3) & (uv[:, 1] >= y - 3) & (uv[:, 1] <= y + h + 3)
            assert inside.all(), f"frame {fid} obj {inst.obj_id}: {np.count_nonzero(~inside)} vertices outside"
            # and the box is tight: the projections reach close to each side
            assert uv[:, 0].min() < x + 6 and uv[:, 0].max() > x + w - 6
            checked += 1
    assert checked > 50
