"""ARFlow's augmentation self-supervision (the second pass).

Appearance transforms (colour jitter, Gaussian blur, additive noise) and one random affine
transform per frame, applied consistently to both images, both semantic maps (nearest
neighbour; one-hot happens later), the first-pass forward flow and its non-occlusion mask.

Each affine transform T_k maps an output pixel x to the source pixel T_k(x) (pixel
coordinates). Frame 1 uses the shared parameters, frame 2 the shared parameters combined
with small "between" parameters (as ARFlow). The flow is transformed as a correspondence
field:  F'(x) = T2^-1( T1(x) + F(T1(x)) ) - x,  valid where the source is valid, T1(x) lies
inside frame 1 and the corresponding point lies inside the transformed frame 2.
All operations are batched tensor ops on the flow's device.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from semarflow_core.model import one_hot_labels
from semarflow_core.model.warp import pixel_grid, sample_at

IGNORE = 255


@dataclass
class ARConfig:
    """Parameters of the AR pass (docs/method.md, "AR self-supervision"; ranges are
    half-widths unless a pair)."""

    brightness: float = 0.5          # factor U(1 - b, 1 + b), same for both frames
    contrast: float = 0.0
    saturation: float = 0.0
    blur_prob: float = 0.5           # Gaussian blur (3x3) with sigma U(blur_sigma)
    blur_sigma: tuple[float, float] = (0.1, 1.5)
    noise_std: float = 0.02          # additive Gaussian noise, std U(0, noise_std)
    zoom: tuple[float, float] = (1.0, 1.4)
    zoom_between: tuple[float, float] = (0.99, 1.01)
    rotate: float = 0.01             # radians
    rotate_between: float = 0.01
    translate: float = 0.04          # fraction of width / height
    translate_between: float = 0.005
    hflip: bool = True
    # departures from the release (docs/method.md, "AR self-supervision", "Release:"); the
    # first value is this code's, the second the release's
    flow_l1: str = "sum"                 # |du| + |dv| (sum) or their mean (mean)
    affine_space: str = "pixels"         # pixels | normalised (release ranges, re-draws)
    rotate_between_draw: str = "uniform"  # uniform in +-rotate_between | fixed_min (-it)
    mask_resample: str = "nearest"       # nearest | bilinear
    label_warp: str = "nearest"          # nearest (trainIds) | bilinear_onehot
    noise_draw: str = "per_image"        # per_image | per_batch (one std for the batch)

    @classmethod
    def from_dict(cls, d: dict | None) -> ARConfig:
        d = dict(d or {})
        for key in ("blur_sigma", "zoom", "zoom_between"):
            if key in d:
                d[key] = tuple(float(v) for v in d[key])
        return cls(**d)


def _uniform(gen: torch.Generator, n: int, lo: float, hi: float, device) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=gen, device=device)


def _affine(zoom: torch.Tensor, angle: torch.Tensor, tx: torch.Tensor, ty: torch.Tensor,
            flip: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """B x 3 x 3 matrices mapping output pixels to source pixels.

    Source = c + R(angle) / zoom * (flip(x) - c) + t, with c the image centre.
    """
    b = zoom.shape[0]
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    cos, sin = torch.cos(angle) / zoom, torch.sin(angle) / zoom
    m = torch.zeros(b, 3, 3, device=zoom.device, dtype=zoom.dtype)
    sx = torch.where(flip, -torch.ones_like(zoom), torch.ones_like(zoom))
    # linear part L = R/zoom @ diag(sx, 1); flip(x) - c = diag(sx,1) (x - c) for a centred flip
    m[:, 0, 0], m[:, 0, 1] = cos * sx, -sin
    m[:, 1, 0], m[:, 1, 1] = sin * sx, cos
    m[:, 0, 2] = cx + tx - (m[:, 0, 0] * cx + m[:, 0, 1] * cy)
    m[:, 1, 2] = cy + ty - (m[:, 1, 0] * cx + m[:, 1, 1] * cy)
    m[:, 2, 2] = 1.0
    return m


@dataclass
class ARParams:
    """Sampled parameters of one AR transform of a batch."""

    t1: torch.Tensor          # B x 3 x 3, output -> source, frame 1
    t2: torch.Tensor          # B x 3 x 3, frame 2
    brightness: torch.Tensor  # B
    contrast: torch.Tensor    # B
    saturation: torch.Tensor  # B
    blur: torch.Tensor        # B bool
    sigma: torch.Tensor       # B
    noise: torch.Tensor       # B (std)


def _rotation_between(u, cfg: ARConfig) -> torch.Tensor:
    """The between-frame rotation: U(+-rotate_between), or always -rotate_between as the
    release draws it (its range is passed with min = max)."""
    if cfg.rotate_between_draw == "fixed_min":
        return u(-cfg.rotate_between, -cfg.rotate_between)
    if cfg.rotate_between_draw != "uniform":
        raise ValueError(f"ar.rotate_between_draw must be uniform or fixed_min, got "
                         f"{cfg.rotate_between_draw!r}")
    return u(-cfg.rotate_between, cfg.rotate_between)


def sample_params(b: int, h: int, w: int, cfg: ARConfig, gen: torch.Generator,
                  device: torch.device | str) -> ARParams:
    """Draw the random parameters of the AR transform for a batch of B pairs."""
    u = lambda lo, hi: _uniform(gen, b, lo, hi, device)  # noqa: E731
    if cfg.affine_space == "normalised":
        from training.affine_release import sample_normalised

        t1, t2 = sample_normalised(b, h, w, cfg, gen, device, _rotation_between)
        return _appearance_params(b, cfg, gen, device, t1, t2)
    if cfg.affine_space != "pixels":
        raise ValueError(f"ar.affine_space must be pixels or normalised, got "
                         f"{cfg.affine_space!r}")
    zoom = u(*cfg.zoom)
    angle = u(-cfg.rotate, cfg.rotate)
    tx, ty = u(-cfg.translate, cfg.translate) * w, u(-cfg.translate, cfg.translate) * h
    if cfg.hflip:
        flip = torch.rand(b, generator=gen, device=device) < 0.5
    else:
        flip = torch.zeros(b, dtype=torch.bool, device=device)
    zoom2 = zoom * u(*cfg.zoom_between)
    angle2 = angle + _rotation_between(u, cfg)
    tx2 = tx + u(-cfg.translate_between, cfg.translate_between) * w
    ty2 = ty + u(-cfg.translate_between, cfg.translate_between) * h
    return _appearance_params(b, cfg, gen, device, _affine(zoom, angle, tx, ty, flip, h, w),
                              _affine(zoom2, angle2, tx2, ty2, flip, h, w))


def _appearance_params(b: int, cfg: ARConfig, gen: torch.Generator, device: torch.device | str,
                       t1: torch.Tensor, t2: torch.Tensor) -> ARParams:
    """The appearance draws after the spatial ones (the order keeps seeded runs as before)."""
    u = lambda lo, hi: _uniform(gen, b, lo, hi, device)  # noqa: E731
    return ARParams(
        t1=t1,
        t2=t2,
        brightness=u(1 - cfg.brightness, 1 + cfg.brightness),
        contrast=u(1 - cfg.contrast, 1 + cfg.contrast),
        saturation=u(1 - cfg.saturation, 1 + cfg.saturation),
        blur=torch.rand(b, generator=gen, device=device) < cfg.blur_prob,
        sigma=u(*cfg.blur_sigma),
        noise=_noise_std(u, cfg),
    )


def _noise_std(u, cfg: ARConfig) -> torch.Tensor:
    """The noise std of each pair: U(0, noise_std) per pair, or one draw for the whole
    batch as the release (`noise_draw: per_batch`)."""
    std = u(0.0, cfg.noise_std)
    if cfg.noise_draw == "per_batch":
        return std[:1].expand_as(std).clone()
    if cfg.noise_draw != "per_image":
        raise ValueError(f"ar.noise_draw must be per_image or per_batch, got {cfg.noise_draw!r}")
    return std


def apply_affine(m: torch.Tensor, pts: torch.Tensor) -> torch.Tensor:
    """Apply B x 3 x 3 affine matrices to B x 2 x H x W point fields."""
    b, _, h, w = pts.shape
    flat = pts.reshape(b, 2, -1)
    out = torch.bmm(m[:, :2, :2], flat) + m[:, :2, 2:3]
    return out.view(b, 2, h, w)


def _inside(pts: torch.Tensor, h: int, w: int) -> torch.Tensor:
    x, y = pts[:, 0:1], pts[:, 1:2]
    return ((x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)).float()


def transform_image(img: torch.Tensor, m: torch.Tensor, padding: str = "zeros") -> torch.Tensor:
    """Resample B x C x H x W images at the source points of transform m (bilinear; black
    outside, or the edge repeated with "border" as the release's sampler does within its
    last pixel)."""
    b, _, h, w = img.shape
    src = apply_affine(m, pixel_grid(b, h, w, img.device, img.dtype))
    return sample_at(img, src, mode="bilinear", padding=padding)


def transform_labels(labels: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """Resample B x H x W trainId maps (nearest); pixels from outside become IGNORE."""
    b, h, w = labels.shape
    src = apply_affine(m, pixel_grid(b, h, w, labels.device, torch.float32))
    shifted = labels.float().unsqueeze(1) + 1.0  # 0 = outside after zero padding
    out = sample_at(shifted, src, mode="nearest", padding="zeros").squeeze(1).round()
    out = torch.where(out == 0, torch.full_like(out, IGNORE + 1), out) - 1
    return out.to(labels.dtype)


def transform_flow(flow: torch.Tensor, valid: torch.Tensor, t1: torch.Tensor,
                   t2: torch.Tensor, mask_resample: str = "nearest",
                   clip_to_frames: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Transform a forward flow field and its validity mask as a correspondence field.

    flow: B x 2 x H x W (frame 1 -> frame 2), valid: B x 1 x H x W float (1 = valid).
    Returns (flow', valid') of the transformed pair. `mask_resample` "bilinear" resamples
    the mask as the release does (soft at its edges), "nearest" keeps it binary.
    `clip_to_frames` False (`affine_space: normalised`, the release: its views lie inside
    the frames) drops the inside-the-frames test and samples the mask with border padding.
    """
    b, _, h, w = flow.shape
    grid = pixel_grid(b, h, w, flow.device, flow.dtype)
    p = apply_affine(t1, grid)
    f = sample_at(flow, p, mode="bilinear", padding="border")
    if mask_resample not in ("nearest", "bilinear"):
        raise ValueError(f"ar.mask_resample must be nearest or bilinear, got {mask_resample!r}")
    v = sample_at(valid.float(), p, mode=mask_resample,
                  padding="zeros" if clip_to_frames else "border")
    q = apply_affine(torch.linalg.inv(t2), p + f)
    new_flow = q - grid
    if not clip_to_frames:
        return new_flow, v
    return new_flow, v * _inside(p, h, w) * _inside(q, h, w)


def _gaussian_blur(img: torch.Tensor, sigma: torch.Tensor, apply: torch.Tensor) -> torch.Tensor:
    """Per-sample 3x3 Gaussian blur (grouped convolution), only where `apply`."""
    b, c, h, w = img.shape
    x = torch.tensor([-1.0, 0.0, 1.0], device=img.device, dtype=img.dtype)
    g = torch.exp(-(x[None] ** 2) / (2 * sigma[:, None].to(img.dtype) ** 2))
    g = g / g.sum(1, keepdim=True)
    k2 = g[:, :, None] * g[:, None, :]  # B x 3 x 3
    ident = torch.zeros_like(k2)
    ident[:, 1, 1] = 1.0
    k2 = torch.where(apply[:, None, None], k2, ident)
    weight = k2.repeat_interleave(c, 0).unsqueeze(1)  # (B*C) x 1 x 3 x 3
    out = F.conv2d(F.pad(img.reshape(1, b * c, h, w), (1, 1, 1, 1), mode="replicate"),
                   weight, groups=b * c)
    return out.view(b, c, h, w)


def jitter(img: torch.Tensor, prm: ARParams) -> torch.Tensor:
    """Colour jitter and blur (B x 3 x H x W in [0, 1]), without the noise."""
    x = img * prm.brightness.view(-1, 1, 1, 1)
    gray = (0.299 * x[:, 0:1] + 0.587 * x[:, 1:2] + 0.114 * x[:, 2:3])
    x = (x - gray.mean((2, 3), keepdim=True)) * prm.contrast.view(-1, 1, 1, 1) + gray.mean(
        (2, 3), keepdim=True
    )
    gray = (0.299 * x[:, 0:1] + 0.587 * x[:, 1:2] + 0.114 * x[:, 2:3])
    x = (x - gray) * prm.saturation.view(-1, 1, 1, 1) + gray
    return _gaussian_blur(x.clamp(0, 1), prm.sigma, prm.blur)


RELEASE_BLUR_RADIUS = (0.0, 3.0)  # the release loader's GaussianBlur radius U(0, 3)


def _pil_blur_radius(radius: float, passes: int = 3) -> float:
    """PIL's box radius of one of `passes` box blurs for a Gaussian of `radius` (its C
    code's float32 arithmetic, the square root in double)."""
    f = np.float32
    sigma2 = f(radius) * f(radius) / f(passes)
    big_l = f(np.sqrt(12.0 * np.float64(sigma2) + 1.0))
    small_l = f(np.floor((np.float64(big_l) - 1.0) / 2.0))
    a = (f(2) * small_l + f(1)) * (small_l * (small_l + f(1)) - f(3) * sigma2)
    a = a / (f(6) * (sigma2 - (small_l + f(1)) * (small_l + f(1))))
    return float(small_l + a)


def _pil_box_pass(x: torch.Tensor, radius: float) -> torch.Tensor:
    """One of PIL's box blurs along the last axis of integer pixels (edges repeated, the
    fractional radius as a weight of the two next pixels, 8.24 fixed point, rounded)."""
    r = int(radius)
    ww = int(np.float32(1 << 24) / (np.float32(radius) * np.float32(2) + np.float32(1)))
    fw = ((1 << 24) - (2 * r + 1) * ww) // 2
    n = x.shape[-1]
    idx = torch.arange(-r - 1, n + r + 1, device=x.device).clamp(0, n - 1)
    padded = x[..., idx]
    csum = torch.nn.functional.pad(padded.cumsum(-1), (1, 0))
    acc = csum[..., 2 * r + 2:2 * r + 2 + n] - csum[..., 1:1 + n]  # in[x - r .. x + r]
    far = padded[..., :n] + padded[..., 2 * r + 2:]                 # in[x - r - 1], in[x + r + 1]
    return (acc * ww + far * fw + (1 << 23)) >> 24


def pil_gaussian_blur(u8: torch.Tensor, radius: float) -> torch.Tensor:
    """PIL's ImageFilter.GaussianBlur(radius) of C x H x W integer pixels: three box blurs
    along each row, then three along each column, every pass rounded to 8 bits."""
    box = _pil_blur_radius(radius)
    if box == 0:
        return u8.clone()
    x = u8.long()
    for _ in range(3):
        x = _pil_box_pass(x, box)
    x = x.transpose(-1, -2)
    for _ in range(3):
        x = _pil_box_pass(x, box)
    return x.transpose(-1, -2).to(u8.dtype)


def release_jitter(img: torch.Tensor, brightness: torch.Tensor, blur: torch.Tensor,
                   radius: torch.Tensor) -> torch.Tensor:
    """The release loader's appearance transform, as its torchvision / PIL pipeline
    computes it (docs/method.md, "Semantic augmentation", "Release:" (a)): each frame to
    8 bits by truncation (ToPILImage), brightness as PIL's blend with black (float32
    factor, truncated, clipped), PIL's GaussianBlur of the drawn radius where `blur`, back
    to [0, 1] (ToTensor). img B x 3 x H x W in [0, 1]; brightness, radius B; blur B bool."""
    u8 = img.detach().float().clamp(0, 1).mul(255).to(torch.uint8)
    out = []
    for i in range(img.shape[0]):
        x = (brightness[i].float().cpu() * u8[i].float()).floor().clamp(0, 255).to(torch.uint8)
        if bool(blur[i]):
            x = pil_gaussian_blur(x, float(radius[i]))
        out.append(x)
    return torch.stack(out).float().div(255).to(img.dtype)


def add_noise(x: torch.Tensor, prm: ARParams, gen: torch.Generator) -> torch.Tensor:
    """Additive Gaussian noise of the drawn std, clamped to [0, 1]."""
    noise = torch.randn(x.shape, generator=gen, device=x.device, dtype=x.dtype)
    return (x + noise * prm.noise.view(-1, 1, 1, 1).to(x.dtype)).clamp(0, 1)


def appearance(img: torch.Tensor, prm: ARParams, gen: torch.Generator) -> torch.Tensor:
    """Colour jitter, blur and additive noise (B x 3 x H x W in [0, 1])."""
    return add_noise(jitter(img, prm), prm, gen)


def transform_labels_onehot(labels: torch.Tensor, m: torch.Tensor,
                            padding: str = "zeros") -> torch.Tensor:
    """The release's label warp: one-hot maps (B x 19 x H x W) resampled bilinearly, so
    class edges become soft; all zeros outside the frame (docs/method.md, "Inputs and
    label maps", "Release:")."""
    b, h, w = labels.shape
    src = apply_affine(m, pixel_grid(b, h, w, labels.device, torch.float32))
    return sample_at(one_hot_labels(labels), src, mode="bilinear", padding=padding)


def _warp_labels(sem: torch.Tensor | None, m: torch.Tensor, mode: str,
                 padding: str) -> torch.Tensor | None:
    if sem is None:
        return None
    if mode == "nearest":
        return transform_labels(sem, m)
    if mode == "bilinear_onehot":
        return transform_labels_onehot(sem, m, padding)
    raise ValueError(f"ar.label_warp must be nearest or bilinear_onehot, got {mode!r}")


def ar_transform(img1: torch.Tensor, img2: torch.Tensor, sem1: torch.Tensor | None,
                 sem2: torch.Tensor | None, flow: torch.Tensor, valid: torch.Tensor,
                 cfg: ARConfig, gen: torch.Generator,
                 jitter_first: bool = False) -> dict[str, torch.Tensor | None]:
    """The full AR transform of a batch; returns img1, img2, sem1, sem2, flow, valid.

    sem1 / sem2 come back as trainId maps (`label_warp: nearest`) or as soft one-hot maps
    B x 19 x H x W (`bilinear_onehot`). `jitter_first` jitters and blurs the frames before
    the spatial warp, as the release's loader does, and also returns those unwarped frames
    as ``jittered1`` / ``jittered2`` (the semantic augmentation's background with
    `sem_aug.background: jittered`; `loader_jitter`, the release's 8-bit PIL pipeline); the
    noise is added after the warp either way.
    """
    b, _, h, w = img1.shape
    prm = sample_params(b, h, w, cfg, gen, img1.device)
    # the release's views lie inside the frames; its sampler repeats the last pixel
    inside = cfg.affine_space == "normalised"
    pad = "border" if inside else "zeros"
    out: dict[str, torch.Tensor | None] = {}
    if jitter_first:
        j1, j2 = loader_jitter(img1, img2, prm, cfg, gen)
        out["jittered1"], out["jittered2"] = j1, j2
        i1 = add_noise(transform_image(j1, prm.t1, pad), prm, gen)
        i2 = add_noise(transform_image(j2, prm.t2, pad), prm, gen)
    else:
        i1 = appearance(transform_image(img1, prm.t1, pad), prm, gen)
        i2 = appearance(transform_image(img2, prm.t2, pad), prm, gen)
    s1 = _warp_labels(sem1, prm.t1, cfg.label_warp, pad)
    s2 = _warp_labels(sem2, prm.t2, cfg.label_warp, pad)
    f, v = transform_flow(flow, valid, prm.t1, prm.t2, cfg.mask_resample, clip_to_frames=not inside)
    out.update({"img1": i1, "img2": i2, "sem1": s1, "sem2": s2, "flow": f, "valid": v})
    return out


def jitter_pair(img1: torch.Tensor, img2: torch.Tensor, cfg: ARConfig, gen: torch.Generator
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Both frames jittered and blurred as the release's loader, one draw per pair (the
    semantic augmentation's jittered background when no AR pass runs in the iteration)."""
    b, _, h, w = img1.shape
    prm = sample_params(b, h, w, cfg, gen, img1.device)
    return loader_jitter(img1, img2, prm, cfg, gen)


def loader_jitter(img1: torch.Tensor, img2: torch.Tensor, prm: ARParams, cfg: ARConfig,
                  gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Both frames as the release's loader jitters them (`release_jitter`): the pair's
    brightness factor and blur flag of `prm`, a blur radius U(RELEASE_BLUR_RADIUS) drawn
    here (after `prm`'s draws). Brightness only: the release's configs jitter nothing else
    (cj_con, cj_sat, cj_hue 0), so with one op the old ColorJitter's random op order is moot."""
    if cfg.contrast or cfg.saturation:
        raise ValueError("sem_aug.background jittered follows the release's loader, which "
                         "jitters brightness only: set ar.contrast and ar.saturation to 0")
    radius = _uniform(gen, img1.shape[0], *RELEASE_BLUR_RADIUS, prm.blur.device)
    return (release_jitter(img1, prm.brightness, prm.blur, radius),
            release_jitter(img2, prm.brightness, prm.blur, radius))
