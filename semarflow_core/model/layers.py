"""The one building block of PWC-lite: Conv2d (size-keeping padding, bias) + LeakyReLU(0.1)."""

from __future__ import annotations

from torch import nn


def conv_block(
    in_ch: int, out_ch: int, kernel: int = 3, stride: int = 1, dilation: int = 1, relu: bool = True
) -> nn.Sequential:
    """`Sequential(Conv2d[, LeakyReLU(0.1)])`; index 0 is the conv (checkpoint key `.0.`)."""
    conv = nn.Conv2d(in_ch, out_ch, kernel, stride=stride, dilation=dilation,
                     padding=((kernel - 1) * dilation) // 2, bias=True)
    if not relu:
        return nn.Sequential(conv)
    return nn.Sequential(conv, nn.LeakyReLU(0.1, inplace=True))
