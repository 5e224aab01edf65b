"""The training loop the command line runs, beyond the paper's fixed-steps loop: a validation every ``val_every``
steps (:func:`~helpers.networks.evaluation.validate`) that keeps the best weights, the curves written to
``<kind>_curves.csv`` as it goes, and several processes under ``torchrun`` (:mod:`.distributed`). It is
:func:`~helpers.networks.training.train_model` (the same schedule, batches and steps) with these added.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from torch import nn
from tqdm.auto import tqdm

from . import distributed
from .checkpoint import KEYPOINT_KINDS, MODELS, save_checkpoint
from .evaluation import validate, write_curves
from .training import (
    Batches,
    TrainConfig,
    history_row,
    learning_rate,
    make_room,
    prepare_model,
    select_device,
    train_step,
    use_threads,
)

__all__ = ["train_model_validated"]


def train_model_validated(kind: str, train_ds, val_ds=None, config: TrainConfig | None = None, out_dir=None,
                          model: nn.Module | None = None, device=None, progress: bool = True, overwrite: bool = False,
                          meta: dict | None = None) -> dict:
    """Train the detector or the hourglass; returns {"model", "history" (list of dicts), "best", "checkpoint"}.

    Parameters
    ----------
    kind : "detector" (train_ds a DetectionDataset) or "hourglass" (a KeypointDataset).
    val_ds : validated every ``config.val_every`` steps and at the end (rank 0); the best checkpoint (by
        PCK@5px or by the IoU>=0.8 rate, then mean IoU) is saved as ``out_dir/<kind>.pt``. None: the last weights
        are saved, as :func:`~helpers.networks.training.train_model` does.
    out_dir : where ``<kind>.pt`` and ``<kind>_curves.csv`` go (None: nothing written).
    model : start from these weights (default: a fresh model from the dataset's config).
    meta : plain values stored in the checkpoint beside the scores (e.g. the 3D keypoints it predicts).

    Under ``torchrun`` (WORLD_SIZE > 1) every global batch of ``config.batch_size`` is split among the ranks.
    """
    if kind not in MODELS:
        raise ValueError(f"kind must be one of {sorted(MODELS)}; got {kind!r}")
    cfg = config or TrainConfig()
    rank, world, dev = distributed.setup(select_device(device))
    model = prepare_model(kind, train_ds, cfg, dev, model)
    net = distributed.wrap(model, world, dev)
    ckpt_path = Path(out_dir) / f"{kind}.pt" if out_dir is not None else None
    csv_path = Path(out_dir) / f"{kind}_curves.csv" if out_dir is not None else None
    if rank == 0:
        make_room(ckpt_path, overwrite)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    if cfg.batch_size % world:
        raise ValueError(f"batch_size {cfg.batch_size} must be divisible by the {world} processes")
    local_bs = cfg.batch_size // world
    batches = Batches(train_ds, cfg.batch_size, cfg.seed)
    history, best, best_key = [], None, None
    running, t0 = [], time.perf_counter()
    bar = tqdm(range(cfg.steps), desc=f"train {kind}", disable=not progress or rank != 0, leave=False)
    for step in bar:
        use_threads(step, cfg, dev)
        # every rank draws the same global batch and takes its slice, so no sampler state is needed
        idx = batches.next_indices()
        batch = batches.collate(idx[rank * local_bs:(rank + 1) * local_bs])
        running.append(train_step(kind, net, opt, batch, learning_rate(step, cfg), cfg, dev))
        if (step + 1) % cfg.val_every == 0 or step == cfg.steps - 1:
            row = history_row(step, batches.epoch, cfg, running, t0)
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
