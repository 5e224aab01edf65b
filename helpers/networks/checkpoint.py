"""Checkpoints: ``torch.save`` of a dict of tensors and plain config, read back with ``torch.load(weights_only=True)``
(a checkpoint cannot run code when loaded)."""

from __future__ import annotations

import io as stdio
from pathlib import Path

import torch
from torch import nn

from ..core import io
from .detector import CenterNet, DetectorConfig
from .hourglass import HourglassConfig, StackedHourglass

__all__ = ["CHECKPOINT_FORMAT", "KINDS", "KEYPOINT_KINDS", "DETECTOR_KINDS", "MODELS", "register_kind", "build_model",
           "save_checkpoint", "load_checkpoint", "keypoint_network_file", "detector_network_file", "load_models"]

CHECKPOINT_FORMAT = 1
#: the networks a checkpoint may hold: kind -> (model class, config class). The paper's two; a module that adds
#: a network beyond the paper adds its kind with ``register_kind``.
MODELS: dict[str, tuple[type, type]] = {"detector": (CenterNet, DetectorConfig),
                                        "hourglass": (StackedHourglass, HourglassConfig)}
#: the paper's kinds, in training order
KINDS = ("detector", "hourglass")
#: the kinds that predict keypoint heatmaps (B, S, K, h, h) from a square crop; a folder holds one as <kind>.pt
KEYPOINT_KINDS = ["hourglass"]
#: the kinds that detect the object in a whole frame as :class:`CenterNet` does (its config and output); a folder
#: holds one as <kind>.pt
DETECTOR_KINDS = ["detector"]


def register_kind(kind: str, model_class: type, config_class: type, keypoints: bool = True) -> None:
    """Make ``kind`` a network that checkpoints save and load. ``keypoints`` True: it predicts keypoint heatmaps in
    the hourglass's format; False: it is a detector in :class:`CenterNet`'s format. Training, prediction and
    ``load_models`` then treat it as that network."""
    MODELS[kind] = (model_class, config_class)
    kinds = KEYPOINT_KINDS if keypoints else DETECTOR_KINDS
    if kind not in kinds:
        kinds.append(kind)


def build_model(kind: str, config: dict) -> nn.Module:
    """A fresh network of ``kind`` (:class:`CenterNet`, :class:`StackedHourglass`, ...) from a config dict."""
    if kind not in MODELS:
        raise ValueError(f"kind must be one of {sorted(MODELS)}; got {kind!r}")
    model_class, config_class = MODELS[kind]
    return model_class(config_class(**config))


def save_checkpoint(path, model: nn.Module, kind: str, meta: dict | None = None, overwrite: bool = False) -> Path:
    """Write ``{"format", "kind", "config", "state_dict", "meta"}`` (tensors and plain values) atomically."""
    model = getattr(model, "module", model)  # unwrap DDP
    if kind not in MODELS:
        raise ValueError(f"kind must be one of {sorted(MODELS)}; got {kind!r}")
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "kind": kind,
        "config": model.config.to_dict(),
        # contiguous: a model trained channels-last stores its weights in the usual layout
        "state_dict": {k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()},
        "meta": meta or {},
    }
    buf = stdio.BytesIO()
    torch.save(ckpt, buf)
    return io.atomic_write_bytes(Path(path), buf.getvalue(), overwrite=overwrite)


def load_checkpoint(path, kind: str | None = None, expect: dict | None = None, device=None):
    """(model in eval mode, meta dict) from a checkpoint file.

    kind : "detector", "hourglass" (or another registered kind), checked when given. expect : config values the
    caller needs (e.g. {"n_keypoints": 20}); any difference, or weights that do not fit the stored config, is a
    ValueError naming the file and the mismatch.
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
        raise ValueError(f"{path} holds a checkpoint of kind {ckpt['kind']!r}; expected kind {kind!r}")
    config, weights = ckpt["config"], ckpt["state_dict"]
    for k, v in (expect or {}).items():
        if config.get(k) != v:
            raise ValueError(f"{path}: checkpoint has {k}={config.get(k)!r}, expected {k}={v!r}")
    try:
        model = build_model(ckpt["kind"], config)
    except TypeError as e:
        raise ValueError(f"{path}: checkpoint config {config} does not fit this code's {ckpt['kind']}: {e}") from e
    own = model.state_dict()
    # weights a model declares unused (e.g. a pretrained backbone's classifier head in older checkpoints): left out
    unused = tuple(getattr(model, "unused_weight_prefixes", ()))
    weights = {k: v for k, v in weights.items() if k in own or not k.startswith(unused)}
    if set(own) != set(weights):
        raise ValueError(f"{path}: weights do not match the {ckpt['kind']} config {config}: missing "
                         f"{sorted(set(own) - set(weights))[:3]}, unexpected {sorted(set(weights) - set(own))[:3]}")
    for k, v in weights.items():
        if v.shape != own[k].shape:
            raise ValueError(f"{path}: weight {k} has shape {tuple(v.shape)}, the config gives {tuple(own[k].shape)}")
    model.load_state_dict(weights)
    model.eval()
    if device is not None:
        model.to(device)
    return model, dict(ckpt.get("meta", {}))


def _network_file(checkpoint, kinds: list[str], default: str, what: str) -> Path:
    """The one <kind>.pt of ``kinds`` in a checkpoint folder, or ``checkpoint`` itself when it is such a file."""
    p = Path(checkpoint)
    if p.is_file() and p.stem in kinds:
        return p
    folder = p if p.is_dir() else p.parent
    found = [folder / f"{k}.pt" for k in kinds if (folder / f"{k}.pt").is_file()]
    if len(found) > 1:
        raise ValueError(f"{folder} holds {len(found)} {what} ({', '.join(f.name for f in found)}); "
                         "name the one to use")
    return found[0] if found else folder / f"{default}.pt"


def keypoint_network_file(checkpoint) -> Path:
    """The keypoint network's file of a checkpoint folder (the one <kind>.pt of ``KEYPOINT_KINDS`` there, e.g.
    hourglass.pt), or ``checkpoint`` itself when it is such a file. A folder with two is a ValueError naming them;
    a folder with none gives its hourglass.pt, which the loader then reports missing."""
    return _network_file(checkpoint, KEYPOINT_KINDS, "hourglass", "keypoint networks")


def detector_network_file(checkpoint) -> Path:
    """The detector's file of a checkpoint folder (the one <kind>.pt of ``DETECTOR_KINDS`` there, e.g.
    detector.pt), or ``checkpoint`` itself when it is such a file; as :func:`keypoint_network_file`."""
    return _network_file(checkpoint, DETECTOR_KINDS, "detector", "detectors")


def load_models(checkpoint, device=None) -> tuple[nn.Module, nn.Module]:
    """(detector, keypoint network) from a checkpoint folder (one <kind>.pt of ``DETECTOR_KINDS``, e.g.
    detector.pt, and one of ``KEYPOINT_KINDS``, e.g. hourglass.pt) or one of those files (naming a file chooses
    it; the other network is the folder's)."""
    p = Path(checkpoint)
    if not p.exists():
        raise FileNotFoundError(f"checkpoint {p} does not exist")
    folder = p if p.is_dir() else p.parent
    det_path = p if p.is_file() and p.stem in DETECTOR_KINDS else detector_network_file(folder)
    det, _ = load_checkpoint(det_path, kind=det_path.stem, device=device)
    path = keypoint_network_file(p if p.is_file() and p.stem in KEYPOINT_KINDS else folder)
    net, _ = load_checkpoint(path, kind=path.stem, device=device)
    return det, net
