"""The training loop of the detector and the hourglass (Section III-D).

:func:`train_model` is one loop: AdamW with a short warm-up and a cosine decay, a validation every ``val_every``
steps (:func:`~helpers.networks.evaluation.validate`), the curves written to CSV and the best checkpoint kept.
Under ``torchrun`` it runs on several processes (:mod:`.distributed`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import default_collate
from tqdm.auto import tqdm

from . import distributed
from .checkpoint import KEYPOINT_KINDS, MODELS, build_model, save_checkpoint
from .detector import detector_loss
from .evaluation import validate, write_curves
from .hourglass import heatmap_loss

__all__ = ["TrainConfig", "select_device", "train_model"]


@dataclass
class TrainConfig:
    """Plain training settings, defaults that train both networks for any object.

    steps: optimizer updates. batch_size: global batch. lr: peak learning rate (AdamW, cosine decay after
    ``warmup`` steps). val_every: validate every that many steps, on at most ``max_val`` items. threads: torch's
    CPU threads. fg_weight (hourglass): extra weight of the heatmap loss on the target's foreground
    (:func:`~helpers.networks.hourglass.heatmap_loss`). size_weight (detector): weight of the box-size term.
    channels_last: NHWC memory layout (the same maths, about 10 % faster on a CPU).
    """

    steps: int = 2000
    batch_size: int = 16
    lr: float = 3e-3
    weight_decay: float = 1e-4
    warmup: int = 50
    val_every: int = 100
    seed: int = 0
    threads: int = 2
    max_val: int = 100
    fg_weight: float = 10.0
    size_weight: float = 5.0
    channels_last: bool = True


def select_device(device=None) -> torch.device:
    """``device`` if given, else CUDA when available, else the CPU."""
    if device is not None:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def train_model(kind: str, train_ds, val_ds=None, config: TrainConfig | None = None, out_dir=None,
                model: nn.Module | None = None, device=None, progress: bool = True, overwrite: bool = False,
                meta: dict | None = None) -> dict:
    """Train the detector or the hourglass; returns {"model", "history" (list of dicts), "best", "checkpoint"}.

    Parameters
    ----------
    kind : "detector" (train_ds a DetectionDataset) or "hourglass" (a KeypointDataset).
    val_ds : validated every ``config.val_every`` steps and at the end (rank 0); the best checkpoint (by
        PCK@5px or by the IoU>=0.8 rate, then mean IoU) is saved as ``out_dir/<kind>.pt``.
    out_dir : where ``<kind>.pt`` and ``<kind>_curves.csv`` go (None: nothing written).
    model : start from these weights (default: a fresh model from the dataset's config).
    meta : plain values stored in the checkpoint beside the scores (e.g. the 3D keypoints it predicts).

    Under ``torchrun`` (WORLD_SIZE > 1) every global batch of ``config.batch_size`` is split among the ranks.
    """
    if kind not in MODELS:
        raise ValueError(f"kind must be one of {sorted(MODELS)}; got {kind!r}")
    cfg = config or TrainConfig()
    rank, world, dev = distributed.setup(select_device(device))
    if dev.type == "cpu" and cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    torch.manual_seed(cfg.seed)
    if model is None:
        model = build_model(kind, train_ds.config.to_dict())
    model.to(dev).train()
    if cfg.channels_last:
        model.to(memory_format=torch.channels_last)
    net = distributed.wrap(model, world, dev)
    out_dir = Path(out_dir) if out_dir is not None else None
    ckpt_path = out_dir / f"{kind}.pt" if out_dir else None
    csv_path = out_dir / f"{kind}_curves.csv" if out_dir else None
    if ckpt_path is not None and rank == 0:
        if ckpt_path.exists() and not overwrite:
            raise FileExistsError(f"{ckpt_path} exists; pass overwrite=True (--overwrite) to replace it")
        out_dir.mkdir(parents=True, exist_ok=True)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)

    warmup = min(cfg.warmup, max(cfg.steps // 10, 1))

    def lr_at(step):
        if step < warmup:
            return cfg.lr * (step + 1) / warmup
        t = (step - warmup) / max(cfg.steps - warmup, 1)
        return cfg.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(t, 1.0))))

    if cfg.batch_size % world:
        raise ValueError(f"batch_size {cfg.batch_size} must be divisible by the {world} processes")
    local_bs = cfg.batch_size // world
    n = len(train_ds)
    order_rng = np.random.default_rng(cfg.seed)
    order, pos, epoch = order_rng.permutation(n), 0, 0
    train_ds.set_epoch(epoch)
    history, best, best_key = [], None, None
    running, t0 = [], time.perf_counter()
    bar = tqdm(range(cfg.steps), desc=f"train {kind}", disable=not progress or rank != 0, leave=False)
    for step in bar:
        # every rank draws the same global batch and takes its slice, so no sampler state is needed
        idx = []
        while len(idx) < cfg.batch_size:
            if pos >= n:
                epoch += 1
                train_ds.set_epoch(epoch)
                order, pos = order_rng.permutation(n), 0
            take = min(cfg.batch_size - len(idx), n - pos)
            idx += list(order[pos:pos + take])
            pos += take
        batch = default_collate([train_ds[int(i)] for i in idx[rank * local_bs:(rank + 1) * local_bs]])
        for g in opt.param_groups:
            g["lr"] = lr_at(step)
        out = net(batch["image"].to(dev))
        if kind in KEYPOINT_KINDS:
            loss = heatmap_loss(out, batch["target"].to(dev), fg_weight=cfg.fg_weight)
        else:
            loss = detector_loss(out, *(batch[k].to(dev) for k in ("heatmap", "size", "offset", "index", "valid")),
                                 size_weight=cfg.size_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        running.append(float(loss.detach()))
        if (step + 1) % cfg.val_every == 0 or step == cfg.steps - 1:
            row = {"step": step + 1, "epoch": epoch, "lr": lr_at(step), "train_loss": float(np.mean(running)),
                   "time_s": round(time.perf_counter() - t0, 2)}
            running = []
            if rank == 0 and val_ds is not None:
                row.update(validate(kind, model, val_ds, dev, cfg.max_val))
                keypoints = kind in KEYPOINT_KINDS
                key = (row["val_pck5"], -row["val_loss"]) if keypoints else (row["val_iou80"], row["val_iou"])
                if best_key is None or key > best_key:
                    best_key, best = key, dict(row)
                    if ckpt_path is not None:
                        save_checkpoint(ckpt_path, model, kind, meta={**(meta or {}), "best": best, "train": vars(cfg)},
                                        overwrite=True)
            history.append(row)
            if rank == 0 and csv_path is not None:
                write_curves(csv_path, history)
            bar.set_postfix({k: round(v, 4) for k, v in row.items() if k.startswith(("train_loss", "val_"))})
    distributed.finish(model, world)
    if rank == 0 and ckpt_path is not None and val_ds is None:
        save_checkpoint(ckpt_path, model, kind, meta={**(meta or {}), "last": history[-1], "train": vars(cfg)},
                        overwrite=True)
    model.eval()
    return {"model": model, "history": history, "best": best, "checkpoint": ckpt_path}
