"""Output flow upsampling x4: learned convex combination (SemARFlow) or bilinear (ARFlow)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .layers import conv_block

SCALE = 4


class ConvexUpsampler(nn.Module):
    """Learned x4 upsampler (RAFT-style convex combination).

    In: flow B x 2 x h x w (pixels at h x w), feature B x 96 x h x w (context network).
    Out: B x 2 x 4h x 4w, each fine pixel a softmax-weighted mix of the 3 x 3 coarse
    neighbourhood of 4 * flow. The mask logits are scaled by 0.25 (as released).
    """

    def __init__(self, in_ch: int = 96) -> None:
        super().__init__()
        self.convs = nn.Sequential(conv_block(in_ch, 128), conv_block(128, SCALE * SCALE * 9))

    def forward(self, flow: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        b, _, h, w = flow.shape
        mask = 0.25 * self.convs(feat)
        mask = torch.softmax(mask.view(b, 1, 9, SCALE, SCALE, h, w).float(), dim=2)
        nbr = F.unfold(SCALE * flow.float(), [3, 3], padding=1).view(b, 2, 9, 1, 1, h, w)
        up = (mask * nbr).sum(dim=2)  # b, 2, 4, 4, h, w
        return up.permute(0, 1, 4, 2, 5, 3).reshape(b, 2, SCALE * h, SCALE * w)


def bilinear_upsample(flow: torch.Tensor, scale: int = SCALE) -> torch.Tensor:
    """Flow x `scale` in size and value (bilinear, align_corners=True)."""
    return F.interpolate(flow * scale, scale_factor=scale, mode="bilinear", align_corners=True)
