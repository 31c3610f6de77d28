"""Local correlation (cost volume) between two feature maps, search radius 4.

Definition (the release's): for every displacement (dy, dx) in [-r, r]^2, row-major
with dy outer and dx inner, out[d](p) = mean_c f1_c(p) * f2_c(p + d), f2 zero-padded.

Instead of looping over the 81 displacements (81 full-size products and reductions),
pixels are processed in tiles of T along x: one batched matmul per tile computes the
dot products of the T feature vectors of f1 with the (2r+1) x (T+2r) neighbourhood
vectors of f2, and the diagonal band of each T x (T+2r) block holds the 2r+1 wanted
dx values. The band is cut out with pad + reshape only, so the same code runs on CPU
and CUDA, is differentiable, and exports to ONNX.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

RADIUS = 4
TILE = 16


def correlation(f1: torch.Tensor, f2: torch.Tensor, radius: int = RADIUS,
                tile: int = TILE) -> torch.Tensor:
    """Cost volume B x (2r+1)^2 x H x W of f1, f2 (B x C x H x W); see module docstring."""
    b, c, h, w = f1.shape
    d, r = 2 * radius + 1, radius
    t = max(tile, 2 * r)
    wp = -(-w // t) * t  # width padded to a multiple of the tile
    nt = wp // t
    a = f1.permute(0, 2, 3, 1)  # B H W C (free when f1 is channels_last)
    if wp != w:
        a = F.pad(a, (0, 0, 0, wp - w))
    a = a.reshape(b, h, nt, t, c)
    # f2 zero-padded by r (plus the tile padding and t - 2r spare columns), B H' W' C
    p = F.pad(f2, (r, r + wp - w + t - 2 * r, r, r)).permute(0, 2, 3, 1)
    rows = torch.stack([p[:, i:i + h] for i in range(d)], dim=2)  # B H d W' C
    main = rows[:, :, :, :wp].reshape(b, h, d, nt, t, c)
    nxt = rows[:, :, :, t:wp + t].reshape(b, h, d, nt, t, c)[:, :, :, :, : 2 * r]
    tiles = torch.cat((main, nxt), dim=4)  # B H d nt (t+2r) C
    tiles = tiles.permute(0, 1, 3, 2, 4, 5).reshape(b, h, nt, d * (t + 2 * r), c)
    m = torch.matmul(a, tiles.transpose(-1, -2))  # B H nt t d*(t+2r)
    m = m.reshape(b, h, nt, t, d, t + 2 * r).transpose(3, 4)  # B H nt d t (t+2r)
    # band m[..., k, k + dx]: flat index k * (t + 2r + 1) + dx
    flat = F.pad(m.reshape(b, h, nt, d, t * (t + 2 * r)), (0, t))
    band = flat.reshape(b, h, nt, d, t, t + 2 * r + 1)[..., :d]  # B H nt dy t dx
    out = band.permute(0, 3, 5, 1, 2, 4).reshape(b, d * d, h, wp)
    if wp != w:
        out = out[..., :w]
    return out * (1.0 / c)
