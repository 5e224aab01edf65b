"""Training on several processes under ``torchrun`` (DistributedDataParallel), beyond the paper's one-device
training. With ``WORLD_SIZE`` > 1 in the environment,
:func:`~helpers.networks.validated_training.train_model_validated` sets up the process group here (gloo on CPUs,
nccl on GPUs), wraps the model, gives each rank a slice of every global batch and lets rank 0 validate, log and
save."""

from __future__ import annotations

import os

import torch
from torch import nn

__all__ = ["setup", "wrap", "finish"]


def setup(device: torch.device) -> tuple[int, int, torch.device]:
    """(rank, world size, this process's device); (0, 1, device) outside ``torchrun``. Under it the process group
    is initialised (nccl for a CUDA device, else gloo) and a CUDA device becomes ``cuda:LOCAL_RANK``."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return 0, 1, device
    if not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if device.type == "cuda":
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    return int(os.environ.get("RANK", "0")), world, device


def wrap(model: nn.Module, world: int, device: torch.device) -> nn.Module:
    """``model`` in DistributedDataParallel when ``world`` > 1 (it averages the gradients); else ``model``."""
    if world == 1:
        return model
    return nn.parallel.DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)


def finish(model: nn.Module, world: int) -> None:
    """End a run of ``world`` > 1 processes: every rank takes rank 0's buffers, then the process group closes."""
    if world == 1:
        return
    # BatchNorm running statistics are per process; give every rank rank 0's
    for b in model.buffers():
        torch.distributed.broadcast(b, 0)
    torch.distributed.barrier()
    torch.distributed.destroy_process_group()
