"""Backward warping by a flow field (bilinear, align_corners=True, border padding)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def flow_warp(x: torch.Tensor, flow: torch.Tensor, padding_mode: str = "border") -> torch.Tensor:
    """Sample `x` (B x C x H x W) at p + flow(p) (flow B x 2 x H x W in pixels, u then v).

    Returns B x C x H x W. Out-of-frame samples repeat the border (`padding_mode`
    "border", as the release) or are zero ("zeros", used by occlusion estimation).
    """
    _, _, h, w = x.shape
    flow = flow.float()
    ys = torch.arange(h, device=x.device, dtype=flow.dtype).view(1, h, 1)
    xs = torch.arange(w, device=x.device, dtype=flow.dtype).view(1, 1, w)
    gx = 2.0 * (xs + flow[:, 0]) / max(w - 1, 1) - 1.0
    gy = 2.0 * (ys + flow[:, 1]) / max(h - 1, 1) - 1.0
    grid = torch.stack((gx, gy), dim=-1)
    # sample in the grid's precision: a bf16/fp16 grid would be off by up to ~0.5 px
    out = F.grid_sample(x.to(grid.dtype), grid, mode="bilinear", padding_mode=padding_mode,
                        align_corners=True)
    return out.to(x.dtype)
