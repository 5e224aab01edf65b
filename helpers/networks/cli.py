"""``python -m helpers train`` (``main``): the detector and the hourglass trained on labelled scene folders (on
augmented samples, :mod:`.augment`, validated as they train, :mod:`.validated_training`), with the configs'
defaults (any object) or ``--preset samples`` (:data:`SAMPLE_PRESET`: the shipped checkpoints' data and step
counts); ``--jobs 2`` trains both at once in two processes of one thread each, which uses a 2-core CPU
better than one process of two threads (a preset kind may take more threads from a fixed step,
``threads_later``: the pretrained keypoint network takes the second core once the detector is done).
``python -m helpers predict`` (``main_predict``): run them on a scene (the refined prediction, :mod:`.inference`).
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

from ..core import io
from ..core.config import DATA_SAMPLES, GENERATED, QUICK
from .augment import AugmentedDetectionDataset, AugmentedKeypointDataset, CropAugment
from .checkpoint import KEYPOINT_KINDS, MODELS, load_checkpoint
from .data import DetectionDataset, KeypointDataset, mix_items, read_labelled_frames
from .evaluation import write_curves
from .inference import predict_scene_refined
from .predict import write_predictions
from .pretrained import load_imagenet_weights
from .training import TrainConfig
from .validated_training import train_model_validated

__all__ = ["SAMPLE_PRESET", "preset_items", "train_networks", "main", "main_predict"]

#: What the shipped checkpoints add to the defaults (``--preset samples``): data, step counts, threads. Quick
#: mode shrinks the step counts only (and runs no "continue" phase). Each "continue" phase restarts warm-up +
#: cosine decay from the previous phase's best weights.
SAMPLE_PRESET = {
    # 4 800 steps of batch 8: what fits the 30 minutes on one core beside the detector. Wider turns (45 or 180 deg)
    # with shear and stretch, or stride-2 heatmaps from an upsampling head, scored no better on BG1 + BG2 (README).
    "hourglass": {"train": {"steps": 4800, "batch_size": 8, "val_every": 500, "threads": 1}},
    # the detector learns from the real frames and 600 of the composites: with all 2 000 its boxes on BG2 were
    # worse (IoU >= 0.8 on 91 % of frames instead of 99 %)
    "detector": {"n_composites": 600, "train": {"steps": 1200, "val_every": 200, "threads": 1},
                 "continue": [{"steps": 2000, "lr": 1.5e-3}, {"steps": 2200, "lr": 1e-3}]},
    # beyond the paper (--detector-net efficientnet_detector --keypoint-net efficientnet, into checkpoints/pretrained):
    # EfficientNet-Lite0 from ImageNet on look-alike composites (1-3 pieces of the object's own pixels beside it)
    # and renders of the tool in random settings (python -m helpers renders), chosen on held-out photos and
    # look-alike textures (docs/results.md). The detector takes the first 15 render videos (600 views; n_composites
    # counts per folder): IoU >= 0.8 on 100 / 100 % of val_bg1 / val_bg2 for seed 0 (97 / 100 % without), the first
    # seeded recipe to pass on two seeds; taken from the look-alike renders (6 of the 15 on a table in the tool's
    # palette), it boxes all 200 frames of 10 tuning look-alike videos on both seeds (192 with the plain renders)
    "efficientnet_detector": {"n_composites": 600, "composites_from": ("lookalikes",), "render_videos": 15,
                              "render_lookalikes": 0.5,
                              "train": {"steps": 1500, "val_every": 250, "batch_size": 16, "threads": 1}},
    # a 160 px crop (heatmaps 40 x 40): on the held-out tuning videos PCK@5px 85.7 % against 80.9 % at 128 px;
    # 3 000 steps (about 42 min on one core): on the 12 tuning videos 82.8 % against 80.7 % for 2 000
    # (docs/results.md); with the 2 000 renders of the tool in random poses, lights and orbits: 96.1 % against 82.8 %;
    # with look-alike tables in half of them (renders --lookalikes 0.5): 98.3 % against 95.4 %
    "efficientnet": {"composites_from": ("lookalikes",), "render_videos": 50, "render_lookalikes": 0.5,
                     "model": {"in_size": 160},
                     # the second core from step 1 400, when the detector beside it is done (about 21 min)
                     "train": {"steps": 3000, "val_every": 250, "batch_size": 16, "threads": 1,
                               "threads_later": ((1400, 2),)}},
    "quick_steps": 6,
    "train_scenes": ["train_a", "train_b", "train_c"],
    "val_scenes": ["val_bg1", "val_bg2"],
    # composites (python -m helpers composite): count (the paper's 2 000), background source, cut-outs drawn from
    # (every training frame of the full samples: each composite can show any of their views)
    "composites": {"n": 2000, "n_quick": 24, "backgrounds": "skimage", "max_cutouts": 900},
    # renders of the samples' tool in random settings (python -m helpers renders): a kind's "render_videos" takes
    # the first n of these videos
    "renders": {"videos": 50, "frames": 40, "videos_quick": 2, "frames_quick": 4, "seed": 11},
}
#: the composites a preset kind may learn from (its "composites_from"; default plain): ``python -m helpers
#: composite`` without and with ``--lookalikes``
COMPOSITE_SOURCES = ("plain", "lookalikes")

#: TrainConfig fields the command line can set
OVERRIDES = ("steps", "batch_size", "lr", "val_every", "seed", "threads")


def preset_items(real: list, dr: list, n_composites: int) -> list:
    """All real items and the first ``n_composites`` of each composite scene folder (all of a folder's items when
    it has fewer; items without a ``scene`` count as one folder), for a network that learns from fewer composites
    than the other while keeping every render video (40 frames each) it is given (``--dr-fraction`` overrides it)."""
    if int(n_composites) < 0:
        raise ValueError(f"n_composites must be >= 0; got {n_composites}")
    taken: dict = {}
    kept = []
    for item in dr:
        folder = getattr(item, "scene", None)
        taken[folder] = taken.get(folder, 0) + 1
        if taken[folder] <= int(n_composites):
            kept.append(item)
    return list(real) + kept


def train_networks(kinds, train_scenes, composite_scenes=(), val_scenes=(), out=None, preset: dict | None = None,
                   overrides: dict | None = None, obj_id: int = 1, dr_fraction: float | None = None,
                   n_total: int | None = None, device=None, overwrite: bool = False, init=None,
                   quick: bool = QUICK, keypoints: io.Keypoints | None = None, model_config: dict | None = None,
                   pretrained: bool = True) -> dict:
    """Train each network of ``kinds`` ("detector", "hourglass", "efficientnet", "efficientnet_detector") on
    labelled scene folders (real frames, composites, validation) into ``out`` (``<kind>.pt``,
    ``<kind>_curves.csv``); returns {kind: history}.

    ``preset``: per kind {"model": config values, "train": TrainConfig values, "n_composites" (the first n of the
    composites), "continue": later phases}, e.g. :data:`SAMPLE_PRESET` (None: the defaults; its "composites_from"
    tells ``main`` which composites to give each kind); ``overrides``: TrainConfig values that win over both;
    ``dr_fraction``, ``n_total``: the real:DR mix (``data.mix_items``; None: every frame of both); ``init``: a
    checkpoint folder or file to start from; ``quick``: a preset runs ``quick_steps`` steps and one phase.
    ``keypoints``: the 3D keypoints (model frame) the labels project, recorded in the keypoint network's checkpoint
    (``meta["keypoints_mm"]``, ``meta["obj_id"]``) so that pose estimation finds them; their count must be the
    labels'. ``model_config``: keypoint-network config values (e.g. {"in_size": 192}); ``pretrained``: an
    "efficientnet" or "efficientnet_detector" starts from the ImageNet weights (:mod:`.pretrained`).
    """
    _refuse_to_replace(out, kinds, overwrite)
    preset, overrides = preset or {}, {k: v for k, v in (overrides or {}).items() if v is not None}
    seed = overrides.get("seed", 0)
    real = read_labelled_frames(train_scenes, obj_id=obj_id)
    K = real[0].keypoints.shape[0]
    dr = read_labelled_frames(composite_scenes, n_keypoints=K, obj_id=obj_id) if composite_scenes else []
    items = mix_items(real, dr, dr_fraction, n_total, seed=seed)
    val = read_labelled_frames(val_scenes, n_keypoints=K, obj_id=obj_id) if val_scenes else None
    meta = {"obj_id": int(obj_id)}
    if keypoints is not None:
        if len(keypoints.points) != K:
            raise ValueError(f"the keypoints file has {len(keypoints.points)} keypoints but the labels of "
                             f"{train_scenes[0]} have {K}")
        meta["keypoints_mm"] = [[round(1000.0 * float(c), 4) for c in p] for p in keypoints.points]
        meta["keypoint_names"] = [str(n) for n in keypoints.names]
    print(f"training on {len(items)} frames ({len(real)} real, {len(dr)} composites available), "
          f"validating on {len(val) if val else 0}")
    histories = {}
    for kind in kinds:
        p = preset.get(kind, {})
        kind_items = items
        if "n_composites" in p and dr_fraction is None:
            kind_items = preset_items(real, dr, p["n_composites"])
            print(f"{kind}: {len(real)} real frames + {len(kind_items) - len(real)} of the composites")
        tc = {**p.get("train", {}), **overrides}
        if quick and preset and "steps" not in overrides:
            tc["steps"] = tc["val_every"] = preset.get("quick_steps", 6)
        tcfg = TrainConfig(**tc)
        mc = dict(p.get("model", {}), obj_id=obj_id)
        if kind in KEYPOINT_KINDS:
            extra = dict(model_config or {}, **({"pretrained": pretrained} if kind == "efficientnet" else {}))
            hc = MODELS[kind][1](n_keypoints=K, **{**mc, **extra})  # the command line's (--in-size) win
            tr = AugmentedKeypointDataset(kind_items, hc, seed=tcfg.seed, progress=True,
                                          geometry=CropAugment(**p.get("augment", {})))
            va = KeypointDataset(val, hc, progress=True) if val else None
        else:
            dc = MODELS[kind][1](**mc, **({"pretrained": pretrained} if kind == "efficientnet_detector" else {}))
            tr = AugmentedDetectionDataset(kind_items, dc, seed=tcfg.seed, progress=True)
            va = DetectionDataset(val, dc, progress=True) if val else None
        model = None
        if init is not None:
            src = Path(init) / f"{kind}.pt" if Path(init).is_dir() else Path(init)
            model, _ = load_checkpoint(src, kind=kind, expect=tr.config.to_dict())
            print(f"{kind}: starting from the weights of {src}")
        elif kind in ("efficientnet", "efficientnet_detector") and pretrained:
            torch.manual_seed(tcfg.seed)  # the new head's weights, as a fresh model's (training.prepare_model)
            model = MODELS[kind][0](tr.config)
            load_imagenet_weights(model.backbone)
            print(f"{kind}: the backbone starts from the ImageNet weights")
        # a preset's later phases restart the schedule from the previous phase's best weights (warm restarts)
        phases = [tcfg]
        if preset and "steps" not in overrides and not quick:
            phases += [replace(tcfg, **ph) for ph in p.get("continue", [])]
        history, t_all = [], time.perf_counter()
        for i, ph in enumerate(phases):
            if i:
                model, _ = load_checkpoint(Path(out) / f"{kind}.pt", kind=kind)
            if model is not None:
                model.train()
            res = train_model_validated(kind, tr, va, ph, out_dir=out, model=model, device=device,
                                        overwrite=overwrite or i > 0,
                                        meta=meta if kind in KEYPOINT_KINDS else {"obj_id": int(obj_id)})
            step0 = history[-1]["step"] if history else 0
            t0 = history[-1]["time_s"] if history else 0.0
            history += [dict(r, step=r["step"] + step0, time_s=round(r["time_s"] + t0, 2), phase=i + 1)
                        for r in res["history"]]
            print(f"{kind} phase {i + 1}/{len(phases)}: {ph.steps} steps; best {res['best']}")
        if len(phases) > 1 and out is not None:
            write_curves(Path(out) / f"{kind}_curves.csv", history)
        print(f"{kind}: {sum(ph.steps for ph in phases)} steps in {time.perf_counter() - t_all:.0f} s -> "
              f"{res['checkpoint']}")
        histories[kind] = history
    return histories


def main(argv: list[str] | None = None) -> int:
    """``python -m helpers train``: train the detector and/or the hourglass on labelled scene folders."""
    ap = argparse.ArgumentParser(prog="python -m helpers train", description=main.__doc__)
    ap.add_argument("--preset", choices=["samples"], help="samples: the shipped models, on data_samples/generated")
    ap.add_argument("--kind", choices=["detector", "efficientnet_detector", "hourglass", "efficientnet", "both"],
                    default="both", help="both: the --detector-net and the --keypoint-net")
    ap.add_argument("--detector-net", choices=["detector", "efficientnet_detector"], default="detector",
                    help="the detector of --kind both: the paper's small CenterNet trained from scratch, or "
                    "CenterNet's head on EfficientNet-Lite0 with a feature pyramid (helpers.networks.pretrained)")
    ap.add_argument("--keypoint-net", choices=["hourglass", "efficientnet"], default="hourglass",
                    help="the keypoint network of --kind both: the paper's 2-stack hourglass, or EfficientNet-Lite0 "
                    "with a feature pyramid (helpers.networks.pretrained)")
    ap.add_argument("--no-pretrained", action="store_true", help="efficientnet, efficientnet_detector: start from "
                    "random weights")
    ap.add_argument("--in-size", type=int, help="the keypoint network's square crop side, px (default 128)")
    ap.add_argument("--keypoints", type=Path, help="3D keypoints file (JSON or .pp, mm) that the labels project, "
                    "recorded in the keypoint network's checkpoint for pose estimation")
    ap.add_argument("--train", nargs="+", type=Path, help="labelled scene folders (real frames)")
    ap.add_argument("--composites", nargs="+", type=Path, help="composite (domain-randomized) scene folders")
    ap.add_argument("--no-composites", action="store_true", help="--preset samples: train on real frames only")
    ap.add_argument("--dr-fraction", type=float, help="fraction of composites in the mix (default: all of both)")
    ap.add_argument("--n-total", type=int, help="dataset size with --dr-fraction")
    ap.add_argument("--val", nargs="+", type=Path, help="validation scene folders")
    ap.add_argument("--out", type=Path, required=True, help="folder for <kind>.pt and <kind>_curves.csv")
    for flag, kind in (("--steps", int), ("--batch-size", int), ("--lr", float), ("--val-every", int), ("--seed", int)):
        ap.add_argument(flag, type=kind)
    ap.add_argument("--threads", type=int, help="torch CPU threads (default 2; 1 per process with --jobs 2); a "
                    "preset's threads_later still sets the threads from its step on")
    ap.add_argument("--device", help="cpu, cuda, cuda:1 (default: CUDA when available)")
    ap.add_argument("--obj-id", type=int, default=1)
    ap.add_argument("--jobs", type=int, choices=[1, 2], help="with both kinds, 2 trains the two networks at once "
                    "in two processes (the default with --preset)")
    ap.add_argument("--init", type=Path, help="start from these weights (a checkpoint folder or file) of the same "
                    "configuration, e.g. to train a shipped model further")
    ap.add_argument("--overwrite", action="store_true", help="replace existing checkpoints in --out")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = ap.parse_args(argv)
    kinds = [args.detector_net, args.keypoint_net] if args.kind == "both" else [args.kind]
    _refuse_to_replace(args.out, kinds, args.overwrite)
    preset, train, val, comps = None, args.train, args.val or [], list(args.composites or [])
    per_kind = {k: comps for k in kinds}  # each network's composites
    if args.preset == "samples":
        missing = [GENERATED / s for s in SAMPLE_PRESET["train_scenes"] + SAMPLE_PRESET["val_scenes"]
                   if not (GENERATED / s).is_dir()]
        if missing:
            raise FileNotFoundError(f"{missing[0]} does not exist: run `python -m helpers samples` first")
        preset = SAMPLE_PRESET
        train = train or [GENERATED / s for s in SAMPLE_PRESET["train_scenes"]]
        val = args.val or [GENERATED / s for s in SAMPLE_PRESET["val_scenes"]]
        if not comps and not args.no_composites:
            per_kind = {k: _preset_composites(train, k) for k in kinds}
    if not train:
        raise ValueError("give --train SCENE [SCENE ...] (or --preset samples)")
    if len(kinds) > 1 and (args.jobs or (2 if preset else 1)) == 2:
        # argparse keeps the last value of a repeated option: the appended ones set each process's own
        child = [*argv, "--threads", str(args.threads or 1), "--jobs", "1"]
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-m", "helpers.networks.cli", *child, *_composite_args(per_kind[k]),
                                   "--kind", k]) for k in kinds]
        codes = [p.wait() for p in procs]
        print(f"trained {', '.join(kinds)} in two processes in {time.perf_counter() - t0:.0f} s; exit codes {codes}")
        return max(codes)
    groups: dict[tuple, list[str]] = {}  # the networks that learn from the same composites train together
    for k in kinds:
        groups.setdefault(tuple(per_kind[k]), []).append(k)
    for kind_comps, group in groups.items():
        train_networks(group, train, list(kind_comps), val, args.out, preset, {k: getattr(args, k) for k in OVERRIDES},
                       obj_id=args.obj_id, dr_fraction=args.dr_fraction, n_total=args.n_total, device=args.device,
                       overwrite=args.overwrite, init=args.init,
                       keypoints=io.read_keypoints(args.keypoints, obj_id=args.obj_id) if args.keypoints else None,
                       model_config={"in_size": args.in_size} if args.in_size else None,
                       pretrained=not args.no_pretrained)
    return 0


def _composite_args(comps: list) -> list[str]:
    """A child process's own composites: these, or none (its preset then makes none either)."""
    return ["--composites", *map(str, comps)] if comps else ["--no-composites"]


def _preset_composites(train_scenes, kind: str) -> list[Path]:
    """The composite scenes ``--preset samples`` gives ``kind``: those its ``composites_from`` names (default
    plain), made beside the samples on first use (:func:`_sample_composites`)."""
    sources = SAMPLE_PRESET.get(kind, {}).get("composites_from", ("plain",))
    bad = [s for s in sources if s not in COMPOSITE_SOURCES]
    if bad:
        raise ValueError(f"SAMPLE_PRESET[{kind!r}] names composites {bad[0]!r}; choose from {COMPOSITE_SOURCES}")
    comps = [c for s in sources for c in _sample_composites(train_scenes, lookalikes=s == "lookalikes")]
    p = SAMPLE_PRESET.get(kind, {})
    n_videos = p.get("render_videos", 0)
    return comps + (_sample_renders(n_videos, p.get("render_lookalikes", 0.0)) if n_videos else [])


def main_predict(argv: list[str] | None = None) -> int:
    """``python -m helpers predict SCENE --checkpoint C --out OUT``: boxes and keypoints for every frame, written
    as a predictions file (scene_kpts.json format with confidences)."""
    ap = argparse.ArgumentParser(prog="python -m helpers predict", description=main_predict.__doc__)
    ap.add_argument("scene", type=Path, help="scene folder with rgb/")
    ap.add_argument("--checkpoint", type=Path, required=True,
                    help="folder with a detector and a keypoint network (detector.pt and hourglass.pt, or their "
                    "pretrained kinds)")
    ap.add_argument("--out", type=Path, required=True, help="output .json file, or a folder for scene_kpts.json")
    ap.add_argument("--min-confidence", type=float, default=0.3)
    ap.add_argument("--device")
    ap.add_argument("--overwrite", action="store_true")
    args = ap.parse_args(argv)
    out = args.out if args.out.suffix == ".json" else args.out / "scene_kpts.json"
    if out.exists() and not args.overwrite:
        raise FileExistsError(f"{out} exists; pass --overwrite to replace it")
    preds = predict_scene_refined(args.scene, args.checkpoint, device=args.device, progress=True)
    write_predictions(out, preds, args.min_confidence, overwrite=args.overwrite)
    print(f"wrote {out} ({len(preds)} frames)")
    return 0


def _refuse_to_replace(out, kinds, overwrite: bool) -> None:
    """Stop before any work when a checkpoint would be replaced without ``overwrite``."""
    for kind in kinds if out is not None and not overwrite else []:
        if (Path(out) / f"{kind}.pt").exists():
            raise FileExistsError(f"{Path(out) / f'{kind}.pt'} exists; pass overwrite=True (--overwrite) to replace it")


def _sample_composites(train_scenes, lookalikes: bool = False) -> list[Path]:
    """Composite scene for the preset: an existing ``GENERATED/composites`` or one made by the composite step
    (``lookalikes``: with pieces of the object's own pixels beside it, ``composite --lookalikes``).

    The composite step runs as its own command line (``python -m helpers composite``), so this module does not
    import it; when that step is not available the preset trains on the real frames alone and says so.
    """
    c = SAMPLE_PRESET["composites"]
    n = c["n_quick"] if QUICK else c["n"]
    # beside the rendered videos, also git-ignored
    out = GENERATED.parent / f"composites_{GENERATED.name}{'_lookalikes' if lookalikes else ''}"
    # made from these renders (their manifest), so re-rendered videos get new composites
    done = GENERATED / ".complete"
    made_from = {"n": n, "max_cutouts": c["max_cutouts"], "samples": io.read_json(done) if done.is_file() else None,
                 "scenes": [Path(s).name for s in train_scenes], **({"lookalikes": True} if lookalikes else {})}
    stamp = out / ".made_from.json"
    if (out / "scene_kpts.json").is_file() and stamp.is_file() and io.read_json(stamp) == made_from:
        return [out]
    cmd = [sys.executable, "-m", "helpers", "composite", *map(str, train_scenes), "--backgrounds", c["backgrounds"],
           "--n", str(n), "--max-cutouts", str(c["max_cutouts"]), "--seed", "0", "--out", str(out), "--overwrite",
           *(["--lookalikes"] if lookalikes else [])]
    if not _run_step(cmd, "composites", "training on real frames only", lambda: (out / "scene_kpts.json").is_file()):
        return []
    io.write_json(stamp, made_from, overwrite=True)
    return [out]


def _sample_renders(n_videos: int, lookalikes: float = 0.0) -> list[Path]:
    """The first ``n_videos`` of the preset's renders of the samples' tool (``GENERATED/../renders_<mode>``), made
    by the renders step on first use (``python -m helpers renders`` on data_samples/models, seeded, so every run
    makes the same ones); quick mode makes a few short videos. Read like the composites: labelled scene folders.
    ``lookalikes`` > 0 (a kind's "render_lookalikes"): renders with look-alike tables (``renders --lookalikes``),
    in a folder of their own (``..._lookalikes``).
    The renders step runs as its own command line, as the composite step does; when it is not available the
    network trains without renders and says so.
    """
    c = SAMPLE_PRESET["renders"]
    videos, frames = (c["videos_quick"], c["frames_quick"]) if QUICK else (c["videos"], c["frames"])
    if not 0 < int(n_videos) <= c["videos"]:
        raise ValueError(f"render_videos must be in 1..{c['videos']} (the preset's renders); got {n_videos}")
    if not 0.0 <= float(lookalikes) <= 1.0:
        raise ValueError(f"render_lookalikes must be a probability in [0, 1]; got {lookalikes}")
    out = GENERATED.parent / f"renders_{GENERATED.name}{'_lookalikes' if lookalikes else ''}"
    models = DATA_SAMPLES / "models"
    made_from = {"videos": videos, "frames": frames, "seed": c["seed"],
                 "model": hashlib.sha256((models / "obj_000001.ply").read_bytes()).hexdigest()[:16]
                 if (models / "obj_000001.ply").is_file() else None,
                 **({"lookalikes": lookalikes} if lookalikes else {})}
    scenes = [out / f"render_{i:02d}" for i in range(min(int(n_videos), videos))]
    stamp = out / ".made_from.json"
    if stamp.is_file() and io.read_json(stamp) == made_from and all((s / "scene_kpts.json").is_file() for s in scenes):
        return scenes
    cmd = [sys.executable, "-m", "helpers", "renders", "--mesh", str(models / "obj_000001.ply"), "--keypoints",
           str(models / "obj_000001_keypoints.json"), "--out", str(out), "--videos", str(videos), "--frames",
           str(frames), "--seed", str(c["seed"]), "--overwrite",
           *(["--lookalikes", str(lookalikes)] if lookalikes else [])]
    if not _run_step(cmd, "renders", "training without them",
                     lambda: all((s / "scene_kpts.json").is_file() for s in scenes)):
        return []
    io.write_json(stamp, made_from, overwrite=True)
    return scenes


def _run_step(cmd: list[str], what: str, instead: str, made) -> bool:
    """Run another stage's command line ``cmd`` (``python -m helpers ...``) that makes ``what``; False, having said
    what happens ``instead``, when it is not available, fails, or leaves ``made()`` false."""
    print(f"making {what}: " + " ".join(cmd[1:]))
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    except (OSError, subprocess.TimeoutExpired) as e:
        print(f"{what} not made ({e}); {instead}")
        return False
    if r.returncode != 0 or not made():
        print(f"{what} not made (`{' '.join(cmd[1:])}` exited {r.returncode}: {r.stderr.strip()[-300:]}); {instead}")
        return False
    return True


if __name__ == "__main__":  # the processes of --jobs 2; report bad input as python -m helpers does
    try:
        sys.exit(main(sys.argv[1:]))
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1)
