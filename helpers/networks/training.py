"""The training loop of the detector and the hourglass (Section III-D), on one device or under ``torchrun``.

:func:`train_model` is one loop: AdamW with a short warm-up and a cosine decay, a validation every
``val_every`` steps (loss; PCK@5px on ground-truth boxes for the hourglass, IoU for the detector), the curves
written to CSV and the best checkpoint kept. On one CPU or GPU it runs as it reads; started by ``torchrun``
(environment ``WORLD_SIZE`` > 1) it wraps the model in DistributedDataParallel (gloo on CPUs, nccl on GPUs),
gives each rank a slice of every global batch, and lets rank 0 validate, log and save.
"""

from __future__ import annotations

import csv
import io as stdio
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from ..core import io
from .checkpoint import KINDS, build_model, save_checkpoint
from .detector import box_iou, crop_to_frame, detect, detector_loss
from .hourglass import decode_heatmaps, heatmap_loss, heatmap_to_crop

__all__ = [
    "TrainConfig",
    "select_device",
    "train_model",
    "write_curves",
    "read_curves",
    "plot_curves",
]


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


def _dist_info() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0"))


def _collate(samples: list[dict]) -> dict:
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}


def _step_loss(kind: str, model: nn.Module, batch: dict, device, cfg: TrainConfig) -> torch.Tensor:
    """The training loss of one batch: weighted heatmap loss (hourglass) or CenterNet loss (detector)."""
    out = model(batch["image"].to(device))
    if kind == "hourglass":
        return heatmap_loss(out, batch["target"].to(device), fg_weight=cfg.fg_weight)
    return detector_loss(out, *(batch[k].to(device) for k in ("heatmap", "size", "offset", "index", "valid")),
                         size_weight=cfg.size_weight)


@torch.no_grad()
def _validate(kind: str, model: nn.Module, ds, device, batch_size: int = 32) -> dict:
    """Mean loss (unweighted: heatmap loss with fg_weight 0, detector loss with size_weight 1) and the task
    metric: PCK@5px (hourglass, ground-truth boxes) or mean IoU / IoU>=0.8 rate (detector)."""
    model.eval()
    losses, metrics = [], []
    for s in range(0, len(ds), batch_size):
        batch = _collate([ds[i] for i in range(s, min(s + batch_size, len(ds)))])
        if kind == "hourglass":
            out = model(batch["image"].to(device))  # one pass for both the loss and the keypoints
            loss = heatmap_loss(out, batch["target"].to(device))
            losses.append(float(loss) * len(batch["image"]))
            xyc = decode_heatmaps(out[:, -1], blur_sigma=1.0)
            cfg = ds.config
            for j in range(xyc.shape[0]):
                uv = crop_to_frame(heatmap_to_crop(xyc[j, :, :2], cfg.stride), batch["A"][j].numpy())
                kp = batch["keypoints"][j].numpy()
                vis = kp[:, 2] > 0
                metrics += list(np.linalg.norm(uv[vis] - kp[vis, :2], axis=1))
            continue
        out = model(batch["image"].to(device))
        loss = detector_loss(out, *(batch[k].to(device) for k in ("heatmap", "size", "offset", "index", "valid")))
        losses.append(float(loss) * len(batch["image"]))
        for j in range(len(batch["image"])):  # the boxes as predict_frame finds them (both passes)
            base, i = (ds.dataset, int(ds.indices[s + j])) if hasattr(ds, "indices") else (ds, s + j)
            metrics.append(box_iou(detect(base.frame(i), model, device)["bbox"], batch["bbox"][j].numpy()))
    model.train()
    m = np.asarray(metrics, dtype=np.float64)
    res = {"val_loss": float(np.sum(losses) / len(ds))}
    if kind == "hourglass":
        res.update(val_pck5=float(np.mean(m <= 5.0)) if m.size else 0.0,
                   val_err_px=float(np.median(m)) if m.size else 0.0)
    else:
        res.update(val_iou=float(np.mean(m)), val_iou80=float(np.mean(m >= 0.8)))
    return res


def write_curves(path, rows: list[dict]) -> None:
    """Write history rows (dicts of numbers) as a ``<kind>_curves.csv`` (the union of their keys as columns)."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = stdio.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    io.atomic_write_text(Path(path), buf.getvalue(), overwrite=True)


def train_model(kind: str, train_ds, val_ds=None, config: TrainConfig | None = None, out_dir=None,
                model: nn.Module | None = None, device=None, progress: bool = True, overwrite: bool = False) -> dict:
    """Train the detector or the hourglass; returns {"model", "history" (list of dicts), "best", "checkpoint"}.

    Parameters
    ----------
    kind : "detector" (train_ds a DetectionDataset) or "hourglass" (a KeypointDataset).
    val_ds : validated every ``config.val_every`` steps and at the end (rank 0); the best checkpoint (by
        PCK@5px or by the IoU>=0.8 rate, then mean IoU) is saved as ``out_dir/<kind>.pt``.
    out_dir : where ``<kind>.pt`` and ``<kind>_curves.csv`` go (None: nothing written).
    model : start from these weights (default: a fresh model from the dataset's config).

    Under ``torchrun`` (WORLD_SIZE > 1) the process group is set up here (gloo on CPU, nccl on CUDA) and
    every global batch of ``config.batch_size`` is split among the ranks.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}; got {kind!r}")
    cfg = config or TrainConfig()
    rank, world, local_rank = _dist_info()
    distributed = world > 1
    if distributed and not torch.distributed.is_initialized():
        use_cuda = torch.cuda.is_available() and (device is None or str(device).startswith("cuda"))
        torch.distributed.init_process_group("nccl" if use_cuda else "gloo")
    dev = select_device(device)
    if distributed and dev.type == "cuda":
        dev = torch.device("cuda", local_rank)
        torch.cuda.set_device(dev)
    if dev.type == "cpu" and cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    torch.manual_seed(cfg.seed)
    if model is None:
        model = build_model(kind, train_ds.config.to_dict())
    model.to(dev).train()
    if cfg.channels_last:
        model.to(memory_format=torch.channels_last)
    net = model
    if distributed:
        net = nn.parallel.DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda" else None)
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
    val_sub = None
    if val_ds is not None and len(val_ds) > cfg.max_val:
        val_sub = torch.utils.data.Subset(val_ds, np.linspace(0, len(val_ds) - 1, cfg.max_val).astype(int))
        val_sub.config = val_ds.config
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
        batch = _collate([train_ds[int(i)] for i in idx[rank * local_bs:(rank + 1) * local_bs]])
        for g in opt.param_groups:
            g["lr"] = lr_at(step)
        loss = _step_loss(kind, net, batch, dev, cfg)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        running.append(float(loss.detach()))
        last = step == cfg.steps - 1
        if (step + 1) % cfg.val_every == 0 or last:
            row = {"step": step + 1, "epoch": epoch, "lr": lr_at(step), "train_loss": float(np.mean(running)),
                   "time_s": round(time.perf_counter() - t0, 2)}
            running = []
            if rank == 0 and val_ds is not None:
                row.update(_validate(kind, model, val_sub or val_ds, dev))
                key = (row["val_pck5"], -row["val_loss"]) if kind == "hourglass" else (row["val_iou80"], row["val_iou"])
                if best_key is None or key > best_key:
                    best_key, best = key, dict(row)
                    if ckpt_path is not None:
                        save_checkpoint(ckpt_path, model, kind, meta={"best": best, "train": vars(cfg)}, overwrite=True)
            history.append(row)
            if rank == 0 and csv_path is not None:
                write_curves(csv_path, history)
            bar.set_postfix({k: round(v, 4) for k, v in row.items() if k.startswith(("train_loss", "val_"))})
    if distributed:
        # BatchNorm running statistics are per process; give every rank rank 0's
        for b in model.buffers():
            torch.distributed.broadcast(b, 0)
        torch.distributed.barrier()
    if rank == 0 and ckpt_path is not None and val_ds is None:
        save_checkpoint(ckpt_path, model, kind, meta={"last": history[-1], "train": vars(cfg)}, overwrite=True)
    if distributed:
        torch.distributed.destroy_process_group()
    model.eval()
    return {"model": model, "history": history, "best": best, "checkpoint": ckpt_path}


# --------------------------------------------------------------------------- curves


def read_curves(path) -> list[dict]:
    """Rows of a ``<kind>_curves.csv`` as dicts of floats."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(f)]


def plot_curves(rows: list[dict], ax=None, metric: str | None = None):
    """Training and validation loss against the step (log scale) and, on a twin axis, the validation metric."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    steps = [r["step"] for r in rows]
    ax.plot(steps, [r["train_loss"] for r in rows], label="train loss")
    if any("val_loss" in r for r in rows):
        ax.plot(steps, [r.get("val_loss", np.nan) for r in rows], label="val loss")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    metric = metric or next((m for m in ("val_pck5", "val_iou80") if any(m in r for r in rows)), None)
    if metric:
        ax2 = ax.twinx()
        ax2.plot(steps, [r.get(metric, np.nan) for r in rows], "k--", label=metric)
        ax2.set_ylim(0, 1.02)
        ax2.set_ylabel(metric)
        ax2.legend(loc="center right")
    ax.legend(loc="upper right")
    return ax
