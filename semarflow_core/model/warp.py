"""Sampling at pixel coordinates: the one home of bilinear / nearest lookups by position.

- `pixel_grid`, `sample_at`, `warp`: sample at absolute pixel coordinates (or at p + flow(p))
  with grid_sample, align_corners=True; used by the training losses and transforms
  (docs/method.md, "Photometric loss", "AR self-supervision") and by the torch path of
  `semarflow_core.boundaries.occlusion_from_fb`.
- `flow_warp`: the network's feature warp (docs/method.md, "Decoder", step 2).

Both map a pixel coordinate x of a W-pixel axis to grid_sample's [-1, 1], but with the
rounding each was written with: `sample_at` computes x * (2 / (W - 1)) - 1, `flow_warp` the
release's 2 x / (W - 1) - 1. The two differ in the last bit, and the released weights and
the training runs rely on each staying bit-stable, so neither is rewritten as the other.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def pixel_grid(b: int, h: int, w: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """B x 2 x H x W pixel coordinates (x, y) of every pixel."""
    ys, xs = torch.meshgrid(
        torch.arange(h, device=device, dtype=dtype),
        torch.arange(w, device=device, dtype=dtype),
        indexing="ij",
    )
    return torch.stack((xs, ys), 0).unsqueeze(0).expand(b, 2, h, w)


def sample_at(
    x: torch.Tensor, coords: torch.Tensor, mode: str = "bilinear", padding: str = "border"
) -> torch.Tensor:
    """Sample `x` (B x C x H x W) at absolute pixel coordinates `coords` (B x 2 x h x w,
    x then y); B x C x h x w. `padding`: "border" repeats the edge, "zeros" is 0 outside."""
    h, w = x.shape[-2:]
    gx = coords[:, 0] * (2.0 / max(w - 1, 1)) - 1.0
    gy = coords[:, 1] * (2.0 / max(h - 1, 1)) - 1.0
    grid = torch.stack((gx, gy), dim=-1)
    return F.grid_sample(x, grid, mode=mode, padding_mode=padding, align_corners=True)


def warp(x: torch.Tensor, flow: torch.Tensor, padding: str = "border") -> torch.Tensor:
    """Backward-warp `x` by `flow`: out(p) = x(p + flow(p)), bilinear (`sample_at`)."""
    b, _, h, w = flow.shape
    coords = pixel_grid(b, h, w, flow.device, flow.dtype) + flow
    return sample_at(x, coords, padding=padding)


def flow_warp(x: torch.Tensor, flow: torch.Tensor, padding_mode: str = "border") -> torch.Tensor:
    """The network's warp: sample `x` (B x C x H x W) at p + flow(p) (flow B x 2 x H x W in
    pixels, u then v), in fp32 whatever the dtype of `x`.

    Returns B x C x H x W. Out-of-frame samples repeat the border (`padding_mode`
    "border", as the release) or are zero ("zeros").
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
