"""Half-resolution residual refinement of the output flow (a variant beyond the paper;
docs/method.md, "Half-resolution refinement").

The decoder stops at 1/4 of the network input, and most of its error on small motions is
made there, not by the x4 upsampler (docs/results.md, "Precision on small motions"). This
block looks at the flow once more at 1/2 resolution, where the encoder's first pyramid
level already exists and the decoder never looks: it warps frame 2's level-1 features by
the upsampled flow, measures a local cost volume around it (radius 3, i.e. +-3 half-res
pixels) and predicts a residual, added to the full-resolution flow after bilinear x2
upsampling. Its last convolution starts at zero, so a network with a new, untrained
refiner gives exactly the flow of the network without one.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .correlation import correlation
from .layers import conv_block
from .warp import flow_warp

#: Search radius of the refiner's cost volume, in half-resolution pixels.
REFINER_RADIUS = 3


class HalfResRefiner(nn.Module):
    """In: the full-resolution flow B x 2 x H x W (network pixels) and the level-1
    features of both frames B x C x H/2 x W/2. Out: the refined flow, same shape."""

    def __init__(self, feat_ch: int, hidden: int = 48) -> None:
        super().__init__()
        dim_corr = (2 * REFINER_RADIUS + 1) ** 2
        self.convs = nn.Sequential(
            conv_block(dim_corr + feat_ch + 2, hidden),
            conv_block(hidden, hidden, dilation=2),
            conv_block(hidden, 32),
        )
        self.predict = nn.Conv2d(32, 2, 3, padding=1)
        self.leaky_relu = nn.LeakyReLU(0.1)

    def reset_output(self) -> None:
        """Zero the last layer: the refiner then leaves every flow unchanged."""
        nn.init.zeros_(self.predict.weight)
        nn.init.zeros_(self.predict.bias)

    def forward(self, flow: torch.Tensor, x1: torch.Tensor, x2: torch.Tensor) -> torch.Tensor:
        half = F.interpolate(flow, size=x1.shape[-2:], mode="bilinear",
                             align_corners=True) * 0.5
        corr = self.leaky_relu(correlation(x1, flow_warp(x2, half.to(x2.dtype)),
                                           radius=REFINER_RADIUS))
        res = self.predict(self.convs(torch.cat((corr, x1, half.to(x1.dtype)), dim=1)))
        up = F.interpolate(res.float(), size=flow.shape[-2:], mode="bilinear",
                           align_corners=True)
        return flow + 2.0 * up
