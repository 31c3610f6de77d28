"""The release's way of drawing the AR pass's affine maps (`ar.affine_space: normalised`).

docs/method.md, "AR self-supervision", "Release:" (b): the parameters act in normalised
[-1, 1] image coordinates, the translation ranges are halved, and a map is drawn again until
the four corners of the output view land inside the source frame. Frame 2's map is frame 1's
followed by a small between-frame map drawn the same way; the horizontal flip negates the
x row of both maps after the draws. The result is returned as this module's callers use it:
B x 3 x 3 matrices from output pixels to source pixels (`training.augment.apply_affine`).
"""

from __future__ import annotations

from collections.abc import Callable

import torch


def _uniform(gen: torch.Generator, n: int, lo: float, hi: float, device) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=gen, device=device)


def _similarity(zoom: torch.Tensor, phi: torch.Tensor, tx: torch.Tensor,
                ty: torch.Tensor) -> torch.Tensor:
    """B x 3 x 3 maps of normalised source points to normalised output points:
    [[z cos, z sin, tx], [-z sin, z cos, ty]] (the release's parametrisation)."""
    m = torch.zeros(zoom.shape[0], 3, 3, device=zoom.device, dtype=zoom.dtype)
    c, s = torch.cos(phi) * zoom, torch.sin(phi) * zoom
    m[:, 0, 0], m[:, 0, 1], m[:, 0, 2] = c, s, tx
    m[:, 1, 0], m[:, 1, 1], m[:, 1, 2] = -s, c, ty
    m[:, 2, 2] = 1.0
    return m


def _corners_outside(theta: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """True where a corner of the output view maps outside the source frame (B bool); the
    bounds are the release's: pixel x in [0, w), y in [0, h)."""
    corners = torch.tensor([[-1.0, -1.0, 1.0, 1.0], [-1.0, 1.0, -1.0, 1.0], [1.0] * 4],
                           device=theta.device, dtype=theta.dtype)
    src = torch.linalg.inv(theta) @ corners
    x = 0.5 * (w - 1.0) * (src[:, 0] + 1.0)
    y = 0.5 * (h - 1.0) * (src[:, 1] + 1.0)
    return ((x < 0) | (y < 0) | (x >= w) | (y >= h)).any(1)


def _draw_inside(base: torch.Tensor, h: int, w: int, gen: torch.Generator,
                 zoom: tuple[float, float], translate: float,
                 rotate: Callable[[Callable], torch.Tensor]) -> torch.Tensor:
    """base followed by a random similarity, drawn again where the view leaves the frame."""
    b = base.shape[0]
    dev = base.device
    out = base.clone()
    todo = torch.ones(b, dtype=torch.bool, device=dev)
    half = translate * 0.5
    for _ in range(10000):
        u = lambda lo, hi: _uniform(gen, b, lo, hi, dev)  # noqa: E731
        z = u(*zoom)
        tx, ty = u(-half, half), u(-half, half)
        phi = rotate(u)
        trial = _similarity(z, phi, tx, ty) @ base
        out = torch.where(todo[:, None, None], trial, out)
        todo = _corners_outside(out, h, w)
        if not bool(todo.any()):
            return out
    raise RuntimeError("ar: no affine view inside the frame in 10000 draws (check ar.zoom)")


def _to_pixels(theta: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Output pixel -> source pixel: denormalise(theta^-1(normalise(x)))."""
    n = torch.tensor([[2.0 / (w - 1), 0.0, -1.0], [0.0, 2.0 / (h - 1), -1.0], [0.0, 0.0, 1.0]],
                     device=theta.device, dtype=theta.dtype)
    return torch.linalg.inv(n) @ torch.linalg.inv(theta) @ n


def sample_normalised(b: int, h: int, w: int, cfg, gen: torch.Generator, device,
                      rotation_between: Callable) -> tuple[torch.Tensor, torch.Tensor]:
    """The release's draws of both frames' maps (cfg: `training.augment.ARConfig`);
    returns (T1, T2), B x 3 x 3 output-pixel -> source-pixel matrices."""
    eye = torch.eye(3, device=device).expand(b, 3, 3)
    theta1 = _draw_inside(eye, h, w, gen, cfg.zoom, cfg.translate,
                          lambda u: u(-cfg.rotate, cfg.rotate))
    theta2 = _draw_inside(theta1, h, w, gen, cfg.zoom_between, cfg.translate_between,
                          lambda u: rotation_between(u, cfg))
    if cfg.hflip:
        flip = torch.rand(b, generator=gen, device=device) < 0.5
        sign = torch.ones(b, 3, 1, device=device)
        sign[:, 0, 0] = torch.where(flip, -1.0, 1.0)
        theta1, theta2 = theta1 * sign, theta2 * sign
    return _to_pixels(theta1, h, w), _to_pixels(theta2, h, w)
