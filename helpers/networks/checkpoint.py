"""Checkpoints: ``torch.save`` of a dict of tensors and plain config, read back with ``torch.load(weights_only=True)``
(a checkpoint cannot run code when loaded)."""

from __future__ import annotations

import io as stdio
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..core import io
from .detector import CenterNet, DetectorConfig
from .hourglass import HourglassConfig, StackedHourglass

__all__ = ["CHECKPOINT_FORMAT", "KINDS", "build_model", "save_checkpoint", "load_checkpoint", "load_models"]

CHECKPOINT_FORMAT = 1
KINDS = ("detector", "hourglass")


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, int | float | str | bool) or x is None:
        return x
    return str(x)


def build_model(kind: str, config: dict) -> nn.Module:
    """A fresh detector (:class:`CenterNet`) or hourglass (:class:`StackedHourglass`) from a config dict."""
    if kind == "hourglass":
        return StackedHourglass(HourglassConfig(**config))
    if kind == "detector":
        return CenterNet(DetectorConfig(**config))
    raise ValueError(f"kind must be one of {KINDS}; got {kind!r}")


def save_checkpoint(path, model: nn.Module, kind: str, meta: dict | None = None, overwrite: bool = False) -> Path:
    """Write ``{"format", "kind", "config", "state_dict", "meta"}`` (tensors and plain values) atomically."""
    model = getattr(model, "module", model)  # unwrap DDP
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}; got {kind!r}")
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "kind": kind,
        "config": _plain(model.config.to_dict()),
        # contiguous: a model trained channels-last stores its weights in the usual layout
        "state_dict": {k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()},
        "meta": _plain(meta or {}),
    }
    buf = stdio.BytesIO()
    torch.save(ckpt, buf)
    return io.atomic_write_bytes(Path(path), buf.getvalue(), overwrite=overwrite)


def load_checkpoint(path, kind: str | None = None, expect: dict | None = None, device=None):
    """Load a checkpoint with ``torch.load(weights_only=True)``: returns (model in eval mode, meta dict).

    kind : "detector" / "hourglass", checked when given. expect : config values the caller needs (e.g.
    {"n_keypoints": 20}); any difference, or weights that do not fit the stored config, is a ValueError naming
    the file and the mismatch.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a pickle with code, or not a torch file at all
        raise ValueError(f"{path} is not a workbook checkpoint readable with weights_only=True: {e}") from e
    if not isinstance(ckpt, dict) or not {"kind", "config", "state_dict"} <= set(ckpt):
        raise ValueError(f"{path} is not a workbook checkpoint (expected keys kind, config, state_dict)")
    if ckpt.get("format", 0) != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: checkpoint format {ckpt.get('format')} (this code reads {CHECKPOINT_FORMAT})")
    if kind is not None and ckpt["kind"] != kind:
        raise ValueError(f"{path} holds a {ckpt['kind']} checkpoint; expected a {kind}")
    config = dict(ckpt["config"])
    # settings added to the code after the checkpoint was written take their defaults
    defaults = {"hourglass": HourglassConfig, "detector": DetectorConfig}.get(ckpt["kind"])
    if defaults is not None:
        config = {**defaults().to_dict(), **config}
    for k, v in (expect or {}).items():
        if config.get(k) != v:
            raise ValueError(f"{path}: checkpoint has {k}={config.get(k)!r}, expected {k}={v!r}")
    try:
        model = build_model(ckpt["kind"], config)
    except TypeError as e:
        raise ValueError(f"{path}: checkpoint config {config} does not fit this code's {ckpt['kind']}: {e}") from e
    own = model.state_dict()
    missing = sorted(set(own) - set(ckpt["state_dict"]))
    extra = sorted(set(ckpt["state_dict"]) - set(own))
    if missing or extra:
        raise ValueError(
            f"{path}: weights do not match the {ckpt['kind']} config {config}: missing {missing[:3]}, unexpected "
            f"{extra[:3]}"
        )
    for k, v in ckpt["state_dict"].items():
        if tuple(v.shape) != tuple(own[k].shape):
            raise ValueError(f"{path}: weight {k} has shape {tuple(v.shape)}, the config gives {tuple(own[k].shape)}")
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    if device is not None:
        model.to(device)
    return model, dict(ckpt.get("meta", {}))


def load_models(checkpoint, device=None) -> tuple[nn.Module, nn.Module]:
    """(detector, hourglass) from a checkpoint folder (detector.pt, hourglass.pt) or one of those files."""
    p = Path(checkpoint)
    folder = p if p.is_dir() else p.parent
    if not p.exists():
        raise FileNotFoundError(f"checkpoint {p} does not exist")
    det, _ = load_checkpoint(folder / "detector.pt", kind="detector", device=device)
    hg, _ = load_checkpoint(folder / "hourglass.pt", kind="hourglass", device=device)
    return det, hg
