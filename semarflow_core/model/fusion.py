"""Inference-only operator fusion on CPU: Conv2d + LeakyReLU as one oneDNN call.

`fuse_conv_leaky_relu(model)` swaps every `Sequential(Conv2d[, LeakyReLU])` block for a
module that runs oneDNN's convolution with a LeakyReLU post-op (no second pass over the
output). Convs without activation also go to oneDNN directly: PyTorch's own heuristic
sends small maps (the coarse pyramid levels) to a slow fallback kernel, which is very
slow with channels-last memory. The conv stays registered under the same name, so
state-dict keys do not change.
Falls back to the unfused computation when oneDNN's pointwise op is unavailable, the
input is not on the CPU, gradients are needed, or the input is bf16 on a CPU whose oneDNN
has no bf16 convolution (it needs AVX512-BW/VL/DQ or AVX-NE-CONVERT; plain PyTorch
convolution still runs bf16 there).
"""

from __future__ import annotations

from functools import cache

import torch
import torch.nn.functional as F
from torch import nn


def fused_op_available() -> bool:
    """True when this PyTorch build has oneDNN's fused convolution (CPU)."""
    try:
        return torch.backends.mkldnn.is_available() and hasattr(
            torch.ops.mkldnn, "_convolution_pointwise")
    except (AttributeError, RuntimeError):
        return False


@cache
def fused_bf16_available() -> bool:
    """True when oneDNN on this CPU runs bf16 convolutions (else its fused op raises)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def _fusable_dtype(dtype: torch.dtype) -> bool:
    return dtype == torch.float32 or (dtype == torch.bfloat16 and fused_bf16_available())


class FusedConvLeakyReLU(nn.Module):
    """Same parameters and output as `Sequential(conv, LeakyReLU(slope))` (or the bare conv
    when `slope` is None), in one oneDNN kernel."""

    def __init__(self, conv: nn.Conv2d, slope: float | None) -> None:
        super().__init__()
        self.add_module("0", conv)
        self.slope = None if slope is None else float(slope)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        conv: nn.Conv2d = getattr(self, "0")
        if x.device.type == "cpu" and not torch.is_grad_enabled() and \
                _fusable_dtype(x.dtype) and x.dtype == conv.weight.dtype:
            attr, scalars = ("none", []) if self.slope is None else ("leaky_relu", [self.slope])
            return torch.ops.mkldnn._convolution_pointwise(
                x, conv.weight, conv.bias, list(conv.padding), list(conv.stride),
                list(conv.dilation), conv.groups, attr, scalars, "")
        y = conv(x)
        return y if self.slope is None else F.leaky_relu(y, self.slope)


def fuse_conv_leaky_relu(model: nn.Module) -> int:
    """Replace conv + LeakyReLU blocks in place; returns how many were fused (0 if no op)."""
    if not fused_op_available():
        return 0
    count = 0
    for module in list(model.modules()):
        for name, child in list(module.named_children()):
            if not (isinstance(child, nn.Sequential) and isinstance(child[0], nn.Conv2d)
                    and child[0].padding_mode == "zeros"):
                continue
            if len(child) == 1:
                setattr(module, name, FusedConvLeakyReLU(child[0], None))
                count += 1
            elif len(child) == 2 and isinstance(child[1], nn.LeakyReLU):
                setattr(module, name, FusedConvLeakyReLU(child[0], child[1].negative_slope))
                count += 1
    return count
