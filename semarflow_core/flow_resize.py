"""Resizing a flow field: bilinear sampling of the field with its values rescaled, so that
a flow estimated at the network size is expressed in the pixels of another size."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def resize_flow(flow: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """B x 2 x h x w flow -> B x 2 x H x W (align_corners=True, as the network upsamples),
    u scaled by W / w and v by H / h."""
    h, w = flow.shape[-2:]
    if (h, w) == tuple(size):
        return flow
    out = F.interpolate(flow, size=tuple(size), mode="bilinear", align_corners=True)
    scale = torch.tensor([size[1] / w, size[0] / h], device=flow.device, dtype=flow.dtype)
    return out * scale.view(1, 2, 1, 1)
