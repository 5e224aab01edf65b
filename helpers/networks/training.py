"""The training loop of the detector and the hourglass (Section III-D): :func:`train_model`, a fixed number of
steps (:func:`train_step`, on the loss :func:`loss_of`) of AdamW with a warm-up and a cosine decay
(:func:`learning_rate`) on random batches (:class:`Batches`), the last weights kept. The command line's loop, which
validates and keeps the best weights, is :func:`~helpers.networks.validated_training.train_model_validated`.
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

from .checkpoint import KEYPOINT_KINDS, MODELS, build_model, save_checkpoint
from .detector import detector_loss
from .hourglass import heatmap_loss

__all__ = ["TrainConfig", "select_device", "learning_rate", "Batches", "loss_of", "train_step", "prepare_model",
           "use_threads", "make_room", "history_row", "train_model"]


@dataclass
class TrainConfig:
    """Plain training settings, defaults that train both networks for any object.

    steps: optimizer updates. batch_size: global batch. lr: peak learning rate (AdamW, cosine decay after
    ``warmup`` steps). val_every: a history row (and, when validating, a validation on at most ``max_val`` items)
    every that many steps. threads: torch's CPU threads. fg_weight (hourglass): extra weight of the heatmap loss on
    the target's foreground (:func:`~helpers.networks.hourglass.heatmap_loss`). size_weight (detector): weight of
    the box-size term. channels_last: NHWC memory layout (the same maths, about 10 % faster on a CPU).
    threads_later: ((step, threads), ...): from that 0-based step on, that many CPU threads (a network that shares
    the CPU with another takes the freed core once the other is done; at fixed steps, so a run repeats).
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
    threads_later: tuple = ()

    def __post_init__(self):
        for pair in self.threads_later:
            if len(pair) != 2 or int(pair[0]) < 0 or int(pair[1]) < 1:
                raise ValueError(f"threads_later takes (step >= 0, threads >= 1) pairs; got {pair!r}")


def select_device(device=None) -> torch.device:
    """``device`` if given, else CUDA when available, else the CPU."""
    if device is not None:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def learning_rate(step: int, config: TrainConfig) -> float:
    """The learning rate of ``step`` (0-based): a linear warm-up over ``warmup`` steps (at most a tenth of the run),
    then a cosine decay from ``lr`` to 2 % of it at the last step."""
    warmup = min(config.warmup, max(config.steps // 10, 1))
    if step < warmup:
        return config.lr * (step + 1) / warmup
    t = (step - warmup) / max(config.steps - warmup, 1)
    return config.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(t, 1.0))))


class Batches:
    """The global batches of a run: the items in a random order from ``seed``, a new order (and ``set_epoch``) each
    time the data runs out."""

    def __init__(self, dataset, batch_size: int, seed: int):
        self.dataset, self.batch_size = dataset, int(batch_size)
        self.rng = np.random.default_rng(seed)
        self.order, self.pos, self.epoch = self.rng.permutation(len(dataset)), 0, 0
        dataset.set_epoch(self.epoch)

    def next_indices(self) -> list[int]:
        """The item indices of the next global batch (``batch_size`` of them)."""
        n, idx = len(self.dataset), []
        while len(idx) < self.batch_size:
            if self.pos >= n:
                self.epoch += 1
                self.dataset.set_epoch(self.epoch)
                self.order, self.pos = self.rng.permutation(n), 0
            take = min(self.batch_size - len(idx), n - self.pos)
            idx += list(self.order[self.pos:self.pos + take])
            self.pos += take
        return idx

    def collate(self, indices) -> dict:
        """The samples of ``indices`` stacked into one batch of tensors."""
        return default_collate([self.dataset[int(i)] for i in indices])


def loss_of(kind: str, out: torch.Tensor, batch: dict, config: TrainConfig, device) -> torch.Tensor:
    """The training loss of a network's output ``out`` on ``batch``: the heatmap loss of a keypoint network, the
    CenterNet loss of the detector (weighted as ``config`` says)."""
    if kind in KEYPOINT_KINDS:
        return heatmap_loss(out, batch["target"].to(device), fg_weight=config.fg_weight)
    return detector_loss(out, *(batch[k].to(device) for k in ("heatmap", "size", "offset", "index", "valid")),
                         size_weight=config.size_weight)


def train_step(kind: str, net: nn.Module, optimizer: torch.optim.Optimizer, batch: dict, lr: float,
               config: TrainConfig, device) -> float:
    """One optimisation step of ``net`` on ``batch`` at learning rate ``lr``; returns the loss."""
    for g in optimizer.param_groups:
        g["lr"] = lr
    loss = loss_of(kind, net(batch["image"].to(device)), batch, config, device)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def prepare_model(kind: str, train_ds, config: TrainConfig, device: torch.device,
                  model: nn.Module | None = None) -> nn.Module:
    """The network to train on ``device`` in training mode: ``model``, or a fresh one of ``kind`` from the
    dataset's config (its initial weights drawn from ``config.seed``); channels-last when ``config`` says."""
    if device.type == "cpu" and config.threads:
        torch.set_num_threads(int(config.threads))
    torch.manual_seed(config.seed)
    if model is None:
        model = build_model(kind, train_ds.config.to_dict())
    model.to(device).train()
    if config.channels_last:
        model.to(memory_format=torch.channels_last)
    return model


def use_threads(step: int, config: TrainConfig, device: torch.device) -> None:
    """Set torch's CPU threads to what ``config.threads_later`` names for ``step`` (0-based), if it names it."""
    for at, threads in config.threads_later:
        if int(at) == step and device.type == "cpu":
            torch.set_num_threads(int(threads))


def make_room(path: Path | None, overwrite: bool) -> None:
    """Make the folder of a checkpoint ``path`` (None: nothing); FileExistsError if it exists, unless ``overwrite``."""
    if path is None:
        return
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True (--overwrite) to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)


def history_row(step: int, epoch: int, config: TrainConfig, losses: list[float], t0: float) -> dict:
    """The row after ``step`` (0-based): {"step", "epoch", "lr", "train_loss" (mean of ``losses``), "time_s"}."""
    return {"step": step + 1, "epoch": epoch, "lr": learning_rate(step, config), "train_loss": float(np.mean(losses)),
            "time_s": round(time.perf_counter() - t0, 2)}


def train_model(kind: str, train_ds, config: TrainConfig | None = None, out_dir=None, model: nn.Module | None = None,
                device=None, progress: bool = True, overwrite: bool = False, meta: dict | None = None) -> dict:
    """Train the ``kind`` "detector" (``train_ds`` a DetectionDataset) or "hourglass" (a KeypointDataset) for
    ``config.steps`` steps, from ``model``'s weights (default: fresh); returns {"model" (eval mode), "history" (a row
    every ``config.val_every`` steps and at the end), "checkpoint"}. The last weights go to ``out_dir/<kind>.pt``
    (None: nothing written) with ``meta`` (plain values, e.g. the 3D keypoints it predicts) and the last row.
    """
    if kind not in MODELS:
        raise ValueError(f"kind must be one of {sorted(MODELS)}; got {kind!r}")
    cfg = config or TrainConfig()
    dev = select_device(device)
    ckpt_path = Path(out_dir) / f"{kind}.pt" if out_dir is not None else None
    make_room(ckpt_path, overwrite)
    model = prepare_model(kind, train_ds, cfg, dev, model)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    batches = Batches(train_ds, cfg.batch_size, cfg.seed)
    history, losses, t0 = [], [], time.perf_counter()
    bar = tqdm(range(cfg.steps), desc=f"train {kind}", disable=not progress, leave=False)
    for step in bar:
        use_threads(step, cfg, dev)
        batch = batches.collate(batches.next_indices())
        losses.append(train_step(kind, model, opt, batch, learning_rate(step, cfg), cfg, dev))
        if (step + 1) % cfg.val_every == 0 or step == cfg.steps - 1:
            history.append(history_row(step, batches.epoch, cfg, losses, t0))
            losses = []
            bar.set_postfix(train_loss=round(history[-1]["train_loss"], 4))
    if ckpt_path is not None:
        save_checkpoint(ckpt_path, model, kind, meta={**(meta or {}), "last": history[-1], "train": vars(cfg)},
                        overwrite=True)
    model.eval()
    return {"model": model, "history": history, "checkpoint": ckpt_path}
