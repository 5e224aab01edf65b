"""Tests of helpers.networks' data, training loop, checkpoints, prediction and command lines: label reading and
its errors, the datasets' coordinate chain, the loop (and DDP on two CPU processes), checkpoints, prediction and
the shipped networks' measured floor. Scenes are tiny toy scenes written in tmp_path, or the quick samples."""

import functools
import json
import os
import re
from dataclasses import replace

import numpy as np
import pytest
import torch

from helpers.core import io
from helpers.networks.augment import AugmentedDetectionDataset, AugmentedKeypointDataset, CropAugment
from helpers.networks.checkpoint import load_checkpoint, save_checkpoint
from helpers.networks.cli import main, main_predict, preset_items, train_networks
from helpers.networks.data import (
    DetectionDataset,
    KeypointDataset,
    mix_items,
    read_labelled_frames,
)
from helpers.networks.detector import DetectorConfig, crop_image, crop_to_frame, decode_detection
from helpers.networks.evaluation import evaluate_scene, pck, read_curves
from helpers.networks.hourglass import HourglassConfig, StackedHourglass, heatmap_to_crop
from helpers.networks.inference import predict_scene_refined
from helpers.networks.predict import predict_scene
from helpers.networks.subpixel import decode_heatmaps_subpixel
from helpers.networks.toy import make_toy_scene
from helpers.networks.training import TrainConfig, train_model
from helpers.networks.validated_training import train_model_validated

HC = dict(n_keypoints=20, features=16, depth=2, in_size=64, stride=4, sigma=1.0)
DC = dict(width=8, in_w=80, in_h=64)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    return make_toy_scene(root / "train", 10, seed=1), make_toy_scene(root / "val", 4, seed=2)


def test_read_labelled_frames(scenes):
    items = read_labelled_frames([scenes[0]])
    assert len(items) == 10 and items[0].keypoints.shape == (20, 3)
    assert items[0].rgb_path.is_file() and items[0].bbox.shape == (4,)


def test_label_errors(tmp_path, scenes):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_labelled_frames([tmp_path / "nope"])
    s = make_toy_scene(tmp_path / "s", 2, n_keypoints=8, seed=3)
    with pytest.raises(ValueError, match=r"scene_kpts.json: frame 0 has 8 keypoints; expected 20"):
        read_labelled_frames([scenes[0], s])
    with pytest.raises(ValueError, match="has 8 keypoints; the model has 20"):
        KeypointDataset(read_labelled_frames([s]), HourglassConfig(**HC))
    (s / "rgb" / "000001.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"000001.png does not exist: .* labels frame 1"):
        read_labelled_frames([s])
    io.write_scene_kpts(s / "scene_kpts.json", {}, overwrite=True)
    with pytest.raises(ValueError, match="the dataset is empty"):
        read_labelled_frames([s])


def test_mix_items():
    real, dr = list(range(10)), list(range(100, 105))
    assert mix_items(real, dr) == real + dr
    m = mix_items(real, dr, dr_fraction=0.25, n_total=20, seed=0)
    assert len(m) == 20 and sum(x >= 100 for x in m) == 5
    assert sorted(x for x in m if x < 100) == sorted(real + real[:0] + [x for x in m if x < 100][10:])
    assert set(mix_items(real, dr, 1.0, 12)) <= set(dr)  # DR drawn with replacement beyond its 5
    with pytest.raises(ValueError, match="there are none"):
        mix_items(real, [], 0.5, 10)
    with pytest.raises(ValueError, match=r"dr_fraction must be in \[0, 1\]"):
        mix_items(real, dr, 1.5)


def test_preset_items_keep_every_real_frame_and_the_first_composites():
    real, dr = list(range(4)), list(range(100, 110))
    assert preset_items(real, dr, 3) == [0, 1, 2, 3, 100, 101, 102]
    assert preset_items(real, dr, 50) == real + dr  # fewer composites than asked for: all of them
    assert preset_items(real, dr, 0) == real
    with pytest.raises(ValueError, match="n_composites must be >= 0; got -1"):
        preset_items(real, dr, -1)
    # the first n of each scene folder: a large composite folder is cut, short render videos beside it are kept
    from types import SimpleNamespace as Item
    comps = [Item(scene="composites", i=i) for i in range(10)]
    videos = [Item(scene=f"render_{v:02d}", i=i) for v in range(2) for i in range(3)]
    assert preset_items(real, comps + videos, 4) == real + comps[:4] + videos


@pytest.mark.parametrize("augment", [False, True])
def test_keypoint_targets_land_on_the_labels(scenes, augment):
    """Crop affine -> heatmap target -> decode -> back to the frame gives the labels (the coordinate chain)."""
    cfg = HourglassConfig(**dict(HC, sigma=1.5))
    items = read_labelled_frames([scenes[0]])
    ds = AugmentedKeypointDataset(items, cfg, seed=4) if augment else KeypointDataset(items, cfg)
    for i in range(3):
        s = ds[i]
        assert s["image"].shape == (3, 64, 64) and s["target"].shape == (20, 16, 16)
        assert 0.0 <= float(s["image"].min()) and float(s["image"].max()) <= 1.0
        xyc = decode_heatmaps_subpixel(s["target"])
        uv = crop_to_frame(heatmap_to_crop(xyc[:, :2], cfg.stride), s["A"].numpy())
        kp = s["keypoints"].numpy()
        # keypoints whose peak lies inside the map, away from its border (where decoding keeps the argmax)
        ok = (xyc[:, 2] > 0.8) & (xyc[:, :2] >= 1).all(1) & (xyc[:, :2] <= 14).all(1)
        assert ok.sum() >= 10
        assert np.abs(uv[ok] - kp[ok, :2]).max() < 0.02


@pytest.mark.parametrize("geometry", [CropAugment(), CropAugment(rotation_deg=45.0, scale=(0.75, 1.33))])
def test_augmented_crops_keep_image_and_labels_together(scenes, geometry):
    """Augmented crops: the targets decode back to the labels and the image is the frame warped by the returned
    affine (the cached region's warp composes with it exactly)."""
    cfg = HourglassConfig(**dict(HC, sigma=1.5))
    items = read_labelled_frames([scenes[0]])
    ds = AugmentedKeypointDataset(items, cfg, seed=9, geometry=geometry)
    for i in range(6):
        s = ds[i]
        A = s["A"].numpy()
        xyc = decode_heatmaps_subpixel(s["target"])
        uv = crop_to_frame(heatmap_to_crop(xyc[:, :2], cfg.stride), A)
        ok = (xyc[:, 2] > 0.8) & (xyc[:, :2] >= 1).all(1) & (xyc[:, :2] <= 14).all(1)
        assert ok.sum() >= 5 and np.abs(uv[ok] - s["keypoints"].numpy()[ok, :2]).max() < 0.02
        direct = crop_image(io.read_image(items[i].rgb_path), A, cfg.in_size).astype(float).mean(axis=2)
        got = s["image"].numpy().mean(axis=0)
        assert np.corrcoef(direct.ravel(), got.ravel())[0, 1] > 0.9  # equal up to the color jitter


def test_crop_augment_rejects_bad_settings():
    with pytest.raises(ValueError, match="scale"):
        CropAugment(scale=(1.2, 0.8))
    with pytest.raises(ValueError, match="rotation_deg must be >= 0"):
        CropAugment(rotation_deg=-1.0)


def test_hidden_keypoints_targets(tmp_path, scenes):
    items = read_labelled_frames([scenes[0]])[:1]
    items[0].keypoints = items[0].keypoints.copy()
    items[0].keypoints[0, 2] = 0  # a self-occluded keypoint
    cfg = HourglassConfig(**HC)
    assert float(KeypointDataset(items, cfg)[0]["target"][0].max()) > 0.5


def test_detection_targets_decode_to_the_box(scenes):
    cfg = DetectorConfig(**DC)
    ds = DetectionDataset(read_labelled_frames([scenes[0]]), cfg)
    s = ds[0]
    out = torch.full((1, 5, cfg.out_h, cfg.out_w), -20.0)
    ix, iy = s["index"].tolist()
    out[0, 0, iy, ix] = 5.0
    out[0, 1:3, iy, ix] = s["size"]
    off = s["offset"].clamp(1e-6, 1 - 1e-6)
    out[0, 3:5, iy, ix] = torch.log(off / (1 - off))
    det = decode_detection(out, cfg, tuple(s["scale"].tolist()))[0]
    assert np.allclose(det["bbox"], s["bbox"].numpy(), atol=1e-3)
    aug = AugmentedDetectionDataset(read_labelled_frames([scenes[0]]), cfg, seed=0)
    assert aug[0]["image"].shape == (3, 64, 80)
    assert torch.equal(aug[0]["image"], aug[0]["image"])  # seeded: the same sample twice


@pytest.mark.parametrize("kind", ["hourglass", "detector"])
def test_short_training_lowers_the_loss(scenes, tmp_path, kind):
    items = read_labelled_frames([scenes[0]])
    if kind == "hourglass":
        ds = KeypointDataset(items, HourglassConfig(**HC))
    else:
        ds = DetectionDataset(items, DetectorConfig(**DC))
    cfg = TrainConfig(steps=30, batch_size=5, lr=3e-3, val_every=5, threads=1)
    res = train_model_validated(kind, ds, ds, cfg, out_dir=tmp_path, progress=False)
    h = res["history"]
    assert h[-1]["train_loss"] < 0.6 * h[0]["train_loss"]
    assert h[-1]["val_loss"] < h[0]["val_loss"]
    assert (tmp_path / f"{kind}.pt").is_file()
    rows = read_curves(tmp_path / f"{kind}_curves.csv")
    assert [r["step"] for r in rows] == [5, 10, 15, 20, 25, 30]
    with pytest.raises(FileExistsError, match="overwrite"):
        train_model_validated(kind, ds, ds, TrainConfig(steps=1, batch_size=2), out_dir=tmp_path, progress=False)
    with pytest.raises(FileExistsError, match="overwrite"):
        train_model(kind, ds, TrainConfig(steps=1, batch_size=2), out_dir=tmp_path, progress=False)


def test_training_runs_channels_last_and_saves_the_usual_layout(scenes, tmp_path):
    items = read_labelled_frames([scenes[0]])
    ds = KeypointDataset(items, HourglassConfig(**HC))
    res = train_model("hourglass", ds, TrainConfig(steps=2, batch_size=2, threads=1), out_dir=tmp_path,
                      progress=False)
    # trained channels-last (the default), stored contiguous, and the loaded model computes the same
    convs = [w for w in res["model"].parameters() if w.dim() == 4 and w.shape[-1] > 1]
    assert convs and all(w.is_contiguous(memory_format=torch.channels_last) and not w.is_contiguous() for w in convs)
    raw = torch.load(tmp_path / "hourglass.pt", weights_only=True)
    assert all(v.is_contiguous() for v in raw["state_dict"].values())
    model, _ = load_checkpoint(tmp_path / "hourglass.pt", kind="hourglass")
    x = torch.rand(2, 3, 64, 64)
    assert torch.allclose(model(x), res["model"].eval()(x), atol=1e-5)


def test_the_paper_loop_trains_as_the_validated_loop_without_validation(scenes, tmp_path):
    """The same seed, schedule and batches: the paper's fixed-steps loop and the command line's loop without a
    validation set end with the same weights and history, and save the last weights alike."""
    ds = AugmentedKeypointDataset(read_labelled_frames([scenes[0]]), HourglassConfig(**HC), seed=0)
    cfg = TrainConfig(steps=3, batch_size=4, val_every=2, threads=1)
    a = train_model("hourglass", ds, cfg, out_dir=tmp_path / "a", progress=False)
    b = train_model_validated("hourglass", ds, None, cfg, out_dir=tmp_path / "b", progress=False)
    wa, wb = a["model"].state_dict(), b["model"].state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    drop_time = [{k: v for k, v in r.items() if k != "time_s"} for r in a["history"]]
    assert drop_time == [{k: v for k, v in r.items() if k != "time_s"} for r in b["history"]]
    assert [r["step"] for r in a["history"]] == [2, 3]
    assert load_checkpoint(a["checkpoint"])[1]["last"]["step"] == 3


def test_threads_later_sets_the_threads_from_its_step_and_keeps_the_maths(scenes, tmp_path):
    """From its step on a run takes the threads that ``threads_later`` names; naming the threads it already has
    changes no weight, and the setting is stored with the checkpoint. A bad pair is refused, naming it."""
    ds = AugmentedKeypointDataset(read_labelled_frames([scenes[0]]), HourglassConfig(**HC), seed=0)
    base = TrainConfig(steps=3, batch_size=4, val_every=3, threads=1)
    before = torch.get_num_threads()
    try:
        a = train_model("hourglass", ds, base, progress=False)
        assert torch.get_num_threads() == 1
        same = replace(base, threads_later=((2, 1),))
        b = train_model_validated("hourglass", ds, None, same, out_dir=tmp_path, progress=False)
        wa, wb = a["model"].state_dict(), b["model"].state_dict()
        assert all(torch.equal(wa[k], wb[k]) for k in wa)
        assert tuple(map(tuple, load_checkpoint(b["checkpoint"])[1]["train"]["threads_later"])) == ((2, 1),)
        train_model("hourglass", ds, replace(base, threads_later=((2, 2),)), progress=False)
        assert torch.get_num_threads() == 2
        torch.set_num_threads(1)
        train_model("hourglass", ds, replace(base, threads_later=((5, 2),)), progress=False)  # after the last step
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    for bad in [((3, 0),), ((-1, 2),), ((3,),)]:
        with pytest.raises(ValueError, match=re.escape(repr(bad[0]))):
            TrainConfig(threads_later=bad)


def test_two_jobs_train_both_networks_in_two_processes(scenes, tmp_path, capsys):
    out = tmp_path / "ckpt"
    argv = ["--train", str(scenes[0]), "--out", str(out), "--steps", "2", "--batch-size", "2", "--jobs", "2"]
    assert main(argv) == 0
    assert "exit codes [0, 0]" in capsys.readouterr().out
    assert {"detector.pt", "hourglass.pt"} <= {p.name for p in out.iterdir()}
    det, _ = load_checkpoint(out / "detector.pt", kind="detector")
    assert det.config == DetectorConfig()  # the defaults


def test_checkpoint_round_trip_and_errors(tmp_path):
    torch.manual_seed(0)
    net = StackedHourglass(HourglassConfig(**HC)).eval()
    p = save_checkpoint(tmp_path / "hourglass.pt", net, "hourglass", meta={"best": {"val_pck5": 0.5}})
    model, meta = load_checkpoint(p, kind="hourglass", expect={"n_keypoints": 20})
    x = torch.rand(1, 3, 64, 64)
    assert torch.equal(model(x), net(x)) and meta["best"]["val_pck5"] == 0.5
    raw = torch.load(p, weights_only=True)
    assert raw["config"]["features"] == 16
    with pytest.raises(ValueError, match=r"hourglass.pt: checkpoint has n_keypoints=20, expected n_keypoints=8"):
        load_checkpoint(p, expect={"n_keypoints": 8})
    with pytest.raises(ValueError, match="holds a checkpoint of kind 'hourglass'; expected kind 'detector'"):
        load_checkpoint(p, kind="detector")
    raw["config"]["features"] = 32  # another configuration than the weights
    torch.save(raw, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=r"bad.pt: weight .* has shape"):
        load_checkpoint(tmp_path / "bad.pt")

    class Evil:
        def __reduce__(self):
            return (print, ("unpickled code ran",))

    torch.save({"kind": "hourglass", "x": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(ValueError, match="weights_only=True"):
        load_checkpoint(tmp_path / "evil.pt")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_checkpoint(tmp_path / "none.pt")
    with pytest.raises(FileExistsError):
        save_checkpoint(p, net, "hourglass")


def _ddp_rank(rank, world, port, dataset_factory, config, out):
    """One process of a two-process DDP run on the CPU, as ``torchrun`` would start it (gloo)."""
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    model = train_model_validated("hourglass", dataset_factory(), config=config, progress=False)["model"]
    torch.save(model.state_dict(), out.format(rank=rank))


def test_ddp_two_cpu_processes_end_identical(scenes, tmp_path):
    items = read_labelled_frames([scenes[0]])
    tiny = HourglassConfig(n_keypoints=20, features=8, depth=1, in_size=32, stride=4, sigma=1.0)
    factory = functools.partial(AugmentedKeypointDataset, items, tiny, 0)
    cfg = TrainConfig(steps=3, batch_size=4, val_every=100, threads=1)
    torch.multiprocessing.start_processes(_ddp_rank, args=(2, 29611, factory, cfg, str(tmp_path / "rank{rank}.pt")),
                                          nprocs=2, join=True, start_method="spawn")
    a = torch.load(tmp_path / "rank0.pt", weights_only=True)
    b = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    torch.manual_seed(0)
    init = StackedHourglass(tiny).state_dict()
    assert not torch.equal(init["outs.1.weight"], a["outs.1.weight"])  # they trained


def test_cli_train_predict_evaluate(scenes, tmp_path, capsys):
    out = tmp_path / "ckpt"
    rc = main(["--train", str(scenes[0]), "--val", str(scenes[1]), "--out", str(out), "--steps", "4",
               "--batch-size", "4", "--val-every", "2", "--threads", "1"])
    assert rc == 0 and {"detector.pt", "hourglass.pt", "detector_curves.csv", "hourglass_curves.csv"} <= {
        p.name for p in out.iterdir()}
    preds = predict_scene_refined(scenes[1], out)
    assert sorted(preds) == [0, 1, 2, 3]
    p0 = preds[0]
    assert p0["keypoints"].shape == (20, 3) and len(p0["bbox"]) == 4 and 0 <= p0["score"] <= 1
    paper = predict_scene(scenes[1], out)  # one detector pass, integer peaks, the same output layout
    assert sorted(paper) == sorted(preds) and paper[0].keys() == p0.keys()
    assert paper[0]["keypoints"].shape == (20, 3) and np.isfinite(paper[0]["keypoints"]).all()
    ev = evaluate_scene(scenes[1], preds)
    assert ev["iou"].shape == (4,) and 0 <= ev["pck5"] <= 1
    assert main_predict([str(scenes[1]), "--checkpoint", str(out / "hourglass.pt"), "--out", str(tmp_path)]) == 0
    kp = io.read_scene_kpts(tmp_path / "scene_kpts.json")
    assert sorted(kp) == [0, 1, 2, 3] and kp[0][0]["keypoints"].shape == (20, 3)
    raw = json.loads((tmp_path / "scene_kpts.json").read_text())["0"][0]
    assert len(raw["confidence"]) == 20 and len(raw["bbox"]) == 4 and "score" in raw
    with pytest.raises(FileExistsError):
        main_predict([str(scenes[1]), "--checkpoint", str(out), "--out", str(tmp_path)])
    with pytest.raises(ValueError, match="--train"):
        main(["--out", str(tmp_path / "x")])
    # existing checkpoints are kept unless --overwrite says to replace them (make checkpoints passes it)
    again = ["--train", str(scenes[0]), "--out", str(out), "--steps", "1", "--batch-size", "2", "--threads", "1"]
    with pytest.raises(FileExistsError, match=r"detector.pt exists; pass overwrite=True \(--overwrite\)"):
        main(again)
    assert main([*again, "--overwrite"]) == 0
    assert read_curves(out / "hourglass_curves.csv")[-1]["step"] == 1


def test_pck_hand_case():
    assert np.allclose(pck([0.5, 2.0, 6.0, 10.0], [1, 5, 10]), [0.25, 0.5, 1.0])
    assert np.allclose(pck([], [5]), [0.0])


def test_preset_phases_continue_from_the_best_weights(scenes, tmp_path):
    preset = {"hourglass": {"model": {k: v for k, v in HC.items() if k != "n_keypoints"},
                            "train": {"steps": 3, "batch_size": 4, "val_every": 3, "threads": 1},
                            "continue": [{"steps": 2, "lr": 1e-3, "val_every": 1}]}}
    hist = train_networks(["hourglass"], [scenes[0]], [], [scenes[1]], tmp_path, preset, device="cpu", quick=False)
    rows = read_curves(tmp_path / "hourglass_curves.csv")
    assert [r["step"] for r in rows] == [3, 4, 5] and [r["phase"] for r in rows] == [1, 2, 2]
    assert [r["step"] for r in hist["hourglass"]] == [3, 4, 5]
    load_checkpoint(tmp_path / "hourglass.pt", kind="hourglass")


# --------------------------------------------------------------------------- the shipped checkpoints


def _quick_sample_frames(n: int = 8) -> list:
    from helpers.core.config import GENERATED

    if not (GENERATED / "train_a" / "scene_kpts.json").is_file():
        pytest.skip(f"rendered samples {GENERATED / 'train_a'} absent (python -m helpers samples)")
    return read_labelled_frames([GENERATED / "train_a"])[:n]


@pytest.mark.parametrize("fg_weight, trains", [(TrainConfig.fg_weight, True), (0.0, False)])
def test_default_training_lifts_the_heatmaps_at_the_keypoints_above_the_background(fg_weight, trains):
    """40 steps with the default network and loss on 8 sample frames: the last stack's heatmaps stand out at the
    labelled keypoints (mean value where the target is > 0.8, minus the mean |value| where it is < 0.01; measured
    0.39 / 0.35 with seeds 0 / 1). Without the foreground weight (fg_weight 0) the maps stay background (0.09 /
    0.07), the collapse this test guards against."""
    ds = KeypointDataset(_quick_sample_frames(), HourglassConfig())
    cfg = TrainConfig(steps=40, batch_size=4, threads=1, fg_weight=fg_weight)
    model = train_model("hourglass", ds, cfg, progress=False)["model"]
    contrast = []
    with torch.no_grad():
        for i in range(len(ds)):
            s = ds[i]
            hm, target = model(s["image"][None])[0, -1].numpy(), s["target"].numpy()
            contrast.append(hm[target > 0.8].mean() - np.abs(hm[target < 0.01]).mean())
    assert (float(np.mean(contrast)) > 0.25) == trains, float(np.mean(contrast))


def _shipped_results():
    from helpers.core.config import DATA_SAMPLES, GENERATED

    ck = DATA_SAMPLES / "checkpoints"
    if not (GENERATED / ".complete").is_file() or not (ck / "hourglass.pt").is_file():
        pytest.skip(f"rendered samples {GENERATED / '.complete'} or shipped checkpoints in {ck} absent")
    out = {}
    for name in ("val_bg1", "val_bg2"):
        pred = predict_scene_refined(GENERATED / name, ck)
        out[name] = evaluate_scene(GENERATED / name, pred)
        r = out[name]
        print(f"{name}: PCK@5px {r['pck5']:.1%} of {len(r['errors'])} keypoints, IoU >= 0.8 on {r['iou80']:.0%} of "
              f"{len(r['iou'])} frames (median IoU {np.median(r['iou']):.3f})")
    return out


@functools.cache
def _shipped_cached():
    return _shipped_results()


def test_shipped_detector_meets_the_iou_target():
    """Target: IoU >= 0.8 on >= 95 % of the validation frames (BG1 and BG2 each), detector's two passes; measured
    100 % on both (quick and full samples)."""
    for name, r in _shipped_cached().items():
        assert r["iou80"] >= 0.95, (name, r["iou80"])


#: PCK@5px of the shipped networks (detector box -> hourglass), measured minus about 4 points: quick samples
#: 74.7 % (BG1) / 81.3 % (BG2), full samples 75.6 % / 79.4 %. The 95 % target is not reached (README).
SHIPPED_PCK5_FLOOR = {"val_bg1": 0.71, "val_bg2": 0.76}


def test_shipped_hourglass_keeps_its_measured_pck():
    for name, r in _shipped_cached().items():
        assert r["pck5"] >= SHIPPED_PCK5_FLOOR[name], (name, r["pck5"])
