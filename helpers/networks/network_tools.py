"""Tools for either network beyond the paper: Conv + BatchNorm folding and channels-last weights for faster
inference, a FLOP count and a layer-by-layer table of output shapes (notebook 05, ``bench/inference.py``)."""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

__all__ = ["fold_conv_bn", "fuse_conv_bn", "for_inference", "count_flops", "layer_table"]


def fold_conv_bn(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    """One Conv2d that computes ``bn(conv(x))`` of an eval-mode BatchNorm2d (its running statistics)."""
    # w' = w * gamma / sqrt(var + eps), b' = (b - mean) * gamma / sqrt(var + eps) + beta
    w = conv.weight.detach()
    b = conv.bias.detach() if conv.bias is not None else torch.zeros(w.shape[0], device=w.device)
    scale = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
    fused = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding,
                      conv.dilation, conv.groups, bias=True, device=w.device)
    fused.weight.data = w * scale.view(-1, 1, 1, 1)
    fused.bias.data = (b - bn.running_mean) * scale + bn.bias.detach()
    return fused


def fuse_conv_bn(model: nn.Module) -> nn.Module:
    """Fold every Conv2d followed by BatchNorm2d into one Conv2d (for inference): each such pair in an
    ``nn.Sequential``, and each (conv, bn) attribute pair that a module names in its ``conv_bn_pairs`` (a block
    whose ``forward`` calls the conv, then the bn, as the EfficientNet's do).

    Works in place on a model in eval mode and returns it; the outputs are unchanged up to rounding.
    """
    if model.training:
        raise ValueError("fuse_conv_bn needs a model in eval mode (call model.eval() first)")
    for module in model.modules():
        if isinstance(module, nn.Sequential):
            for j in range(len(module) - 1):
                conv, bn = module[j], module[j + 1]
                if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                    module[j], module[j + 1] = fold_conv_bn(conv, bn), nn.Identity()
        for conv_name, bn_name in getattr(module, "conv_bn_pairs", ()):
            conv, bn = getattr(module, conv_name, None), getattr(module, bn_name, None)
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                setattr(module, conv_name, fold_conv_bn(conv, bn))
                setattr(module, bn_name, nn.Identity())
    return model


def for_inference(model: nn.Module) -> nn.Module:
    """A model ready to predict on the CPU, in place: eval mode, Conv+BN folded (:func:`fuse_conv_bn`), weights
    stored channels-last (NHWC), the layout that oneDNN's CPU convolutions run fastest (``bench/inference.py``).
    The inputs may stay (B, 3, H, W) contiguous; the outputs are the same tensors up to rounding."""
    return fuse_conv_bn(model.eval()).to(memory_format=torch.channels_last)


def count_flops(model: nn.Module, x: torch.Tensor) -> int:
    """Floating-point operations (2 per multiply-accumulate) of one forward pass on input ``x``."""
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        model(x)
    return int(counter.get_total_flops())


def layer_table(model: nn.Module, x: torch.Tensor, max_depth: int = 2) -> list[dict]:
    """The network layer by layer: one row per module up to ``max_depth`` levels of nesting, in the order the
    modules finish (children before their parent).

    Each row: {"name", "type", "out_shape" (tuple), "params" (int, the module's own subtree)}: the architecture
    with the tensor shapes it produces on input ``x``.
    """
    rows, hooks = [], []
    for name, m in model.named_modules():
        if not name or name.count(".") + 1 > max_depth:
            continue

        def hook(mod, inp, out, name=name):
            shape = tuple(out.shape) if isinstance(out, torch.Tensor) else None
            rows.append({"name": name, "type": type(mod).__name__, "out_shape": shape,
                         "params": sum(p.numel() for p in mod.parameters())})

        hooks.append(m.register_forward_hook(hook))
    try:
        with torch.no_grad():
            model(x)
    finally:
        for h in hooks:
            h.remove()
    return rows
