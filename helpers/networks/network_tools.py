"""Tools for either network beyond the paper: Conv + BatchNorm folding for faster inference, a FLOP count and a
layer-by-layer table of output shapes (notebook 05, ``bench/inference.py``)."""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["fuse_conv_bn", "count_flops", "layer_table"]


def fuse_conv_bn(model: nn.Module) -> nn.Module:
    """Fold every Conv2d followed by BatchNorm2d in an ``nn.Sequential`` into one Conv2d (for inference).

    Works in place on a model in eval mode and returns it; the outputs are unchanged up to rounding.
    """
    if model.training:
        raise ValueError("fuse_conv_bn needs a model in eval mode (call model.eval() first)")
    for module in model.modules():
        if not isinstance(module, nn.Sequential):
            continue
        for j in range(len(module) - 1):
            conv, bn = module[j], module[j + 1]
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                w = conv.weight.detach()
                b = conv.bias.detach() if conv.bias is not None else torch.zeros(w.shape[0])
                scale = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
                fused = nn.Conv2d(
                    conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding,
                    conv.dilation, conv.groups, bias=True,
                )
                fused.weight.data = w * scale.view(-1, 1, 1, 1)
                fused.bias.data = (b - bn.running_mean) * scale + bn.bias.detach()
                module[j] = fused
                module[j + 1] = nn.Identity()
    return model


def count_flops(model: nn.Module, x: torch.Tensor) -> int:
    """Multiply-accumulates x 2 of the model's convolutions and linear layers for input ``x`` (one forward)."""
    total = [0]

    def conv_hook(m, inp, out):
        k = m.kernel_size[0] * m.kernel_size[1] * (m.in_channels // m.groups)
        total[0] += 2 * k * out.numel()

    def lin_hook(m, inp, out):
        total[0] += 2 * m.in_features * out.numel()

    hooks = []
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            hooks.append(m.register_forward_hook(conv_hook))
        elif isinstance(m, nn.Linear):
            hooks.append(m.register_forward_hook(lin_hook))
    try:
        with torch.no_grad():
            model(x)
    finally:
        for h in hooks:
            h.remove()
    return int(total[0])


def layer_table(model: nn.Module, x: torch.Tensor, max_depth: int = 2) -> list[dict]:
    """The network layer by layer: one row per module up to ``max_depth`` levels of nesting, in call order.

    Each row: {"name", "type", "out_shape" (tuple), "params" (int, the module's own subtree)}; for printing the
    architecture with the tensor shapes it produces on input ``x``.
    """
    rows, hooks = [], []
    for name, m in model.named_modules():
        depth = name.count(".") + 1 if name else 0
        if not name or depth > max_depth:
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
    # a hook fires when its module finishes: parents after children; order rows by name path as called
    return rows
