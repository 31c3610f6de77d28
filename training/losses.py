"""The training objective: every loss term, their weights and their sum (`total_loss`).

Everything follows the SemARFlow / ARFlow recipe (docs/method.md, "Occlusion",
"Photometric loss", "AR self-supervision", "Schedule"):
- occlusion by forward-backward consistency (|F12 + F21(x + F12)|^2 > 0.01 (|F12|^2 +
  |F21(x + F12)|^2) + 0.5) or, early in training, by the backward "range map" test;
- photometric distances L1, SSIM (3x3) and census (3x3 soft ternary) between an image and
  the other image warped back by the flow (border padding), occlusion-masked and
  normalised by the mean visible fraction, summed over pyramid levels with weights
  (finest first) and averaged over both directions;
- optional 2nd-order edge-aware smoothness (ARFlow rows of the tables);
- the masked L1 of the AR and semantic-augmentation passes (`ar_loss`);
- the supervised multi-scale EPE on synthetic ground truth (this project's addition);
- which terms are on at an iteration (`terms_at`) and their weighted sum (`total_loss`).

All functions take batched NCHW tensors and are fully vectorised.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F

from semarflow_core.boundaries import occlusion_fb_torch
from semarflow_core.model.warp import pixel_grid, warp

RANGE_THRESHOLD = 0.2


def occlusion_fb(flow12: torch.Tensor, flow21: torch.Tensor) -> torch.Tensor:
    """Occlusion of frame 1 (B x 1 x H x W float, 1 = occluded) by fw-bw consistency
    (`semarflow_core.boundaries.fb_occluded`, the one home of the test)."""
    return occlusion_fb_torch(flow12, flow21).float()


def range_map(flow21: torch.Tensor) -> torch.Tensor:
    """Bilinear splat count in frame 1 of every frame-2 pixel moved by `flow21` (B x 1 x H x W)."""
    b, _, h, w = flow21.shape
    coords = pixel_grid(b, h, w, flow21.device, flow21.dtype) + flow21
    x, y = coords[:, 0].reshape(b, -1), coords[:, 1].reshape(b, -1)
    x0, y0 = torch.floor(x), torch.floor(y)
    out = torch.zeros(b, h * w, device=flow21.device, dtype=flow21.dtype)
    for dx in (0, 1):
        for dy in (0, 1):
            xi, yi = x0 + dx, y0 + dy
            wgt = (1 - (x - xi).abs()) * (1 - (y - yi).abs())
            inside = (xi >= 0) & (xi <= w - 1) & (yi >= 0) & (yi <= h - 1)
            idx = (yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)).long()
            out.scatter_add_(1, idx, torch.where(inside, wgt, torch.zeros_like(wgt)))
    return out.view(b, 1, h, w)


def occlusion_range(flow21: torch.Tensor, threshold: float = RANGE_THRESHOLD) -> torch.Tensor:
    """Occlusion of frame 1 (1 = occluded) where the splatted backward range map < threshold."""
    return (range_map(flow21) < threshold).float()


@torch.no_grad()
def visibility(flow12: torch.Tensor, flow21: torch.Tensor, mode: str = "fb") -> torch.Tensor:
    """Non-occlusion mask of frame 1 (1 = visible): fw-bw test ("fb") or range map ("range")."""
    if mode == "fb":
        return 1.0 - occlusion_fb(flow12, flow21)
    if mode == "range":
        return 1.0 - occlusion_range(flow21)
    raise ValueError(f"occlusion must be 'fb' or 'range', got {mode!r}")


def ssim_distance(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(1 - SSIM) / 2 on 3x3 windows (reflection padded), clamped to [0, 1]; same shape as x."""
    return ssim_distance_valid(F.pad(x, (1, 1, 1, 1), mode="reflect"),
                               F.pad(y, (1, 1, 1, 1), mode="reflect"))


def _census_transform(img: torch.Tensor) -> torch.Tensor:
    """Soft 3x3 census transform of RGB [0,1] images: B x 9 x H x W."""
    r, g, b = img[:, 0:1], img[:, 1:2], img[:, 2:3]
    gray = (0.2989 * r + 0.587 * g + 0.114 * b) * 255.0
    patches = F.unfold(F.pad(gray, (1, 1, 1, 1), mode="replicate"), 3)
    patches = patches.view(img.shape[0], 9, *img.shape[-2:])
    t = patches - gray
    return t / torch.sqrt(0.81 + t * t)


def census_distance(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Soft Hamming distance of 3x3 census transforms, B x 1 x H x W, 1-pixel border zeroed."""
    tx, ty = _census_transform(x), _census_transform(y)
    d = (tx - ty).pow(2)
    dist = (d / (0.1 + d)).mean(1, keepdim=True)
    border = torch.zeros_like(dist)
    border[..., 1:-1, 1:-1] = 1.0
    return dist * border


def smoothness_2nd(flow: torch.Tensor, image: torch.Tensor, alpha: float = 10.0) -> torch.Tensor:
    """ARFlow's 2nd-order edge-aware smoothness of `flow` guided by `image` (scalar)."""
    def dx(t: torch.Tensor) -> torch.Tensor:
        return t[..., :, 1:] - t[..., :, :-1]

    def dy(t: torch.Tensor) -> torch.Tensor:
        return t[..., 1:, :] - t[..., :-1, :]

    wx = torch.exp(-dx(image).abs().mean(1, keepdim=True) * alpha)
    wy = torch.exp(-dy(image).abs().mean(1, keepdim=True) * alpha)
    fxx = dx(dx(flow))
    fyy = dy(dy(flow))
    return (fxx.abs() * wx[..., :, 1:]).mean() / 2 + (fyy.abs() * wy[..., 1:, :]).mean() / 2


def resize_area(img: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Area-downsample `img` to `size` (identity when already that size)."""
    if tuple(img.shape[-2:]) == tuple(size):
        return img
    return F.interpolate(img, size=size, mode="area")


@dataclass
class PhotometricWeights:
    """Weights of the three photometric distances."""

    l1: float = 0.15
    ssim: float = 0.85
    census: float = 0.0


@dataclass
class PhotometricConfig:
    """Settings of `photometric_loss` (docs/method.md, "Photometric loss")."""

    level_weights: Sequence[float] = (1.0, 1.0, 1.0, 1.0, 0.0)
    smooth_weight: float = 0.0
    smooth_alpha: float = 10.0
    with_backward: bool = True
    weights: PhotometricWeights = field(default_factory=PhotometricWeights)
    # departures from the release (docs/method.md, "Occlusion" and "Photometric loss",
    # "Release:"): this code's value first, the release's second
    occlusion_levels: str = "each"      # each | finest_downsampled
    masking: str = "maps"               # maps | images

    @classmethod
    def from_loss_section(cls, loss: dict, stage1: bool) -> PhotometricConfig:
        """The config's ``loss`` section before (L1 + SSIM) or after stage 1 (census)."""
        distances = loss["weights_after" if stage1 else "weights_before"]
        return cls(level_weights=tuple(loss["level_weights"]),
                   smooth_weight=float(loss["smooth_weight"]),
                   smooth_alpha=float(loss["smooth_alpha"]),
                   with_backward=bool(loss["with_backward"]),
                   occlusion_levels=str(loss.get("occlusion_levels", "each")),
                   masking=str(loss.get("photometric_masking", "maps")),
                   weights=PhotometricWeights(float(distances["l1"]), float(distances["ssim"]),
                                              float(distances["census"])))


def masked_photometric(
    img: torch.Tensor, recon: torch.Tensor, visible: torch.Tensor, w: PhotometricWeights
) -> torch.Tensor:
    """Weighted sum of L1/SSIM/census maps, masked by `visible`, normalised by its mean."""
    total = img.new_zeros(())
    if w.l1:
        total = total + w.l1 * ((img - recon).abs() * visible).mean()
    if w.ssim:
        total = total + w.ssim * (ssim_distance(recon, img) * visible).mean()
    if w.census:
        total = total + w.census * (census_distance(recon, img) * visible).mean()
    return total / (visible.mean() + 1e-7)


def ssim_distance_valid(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(1 - SSIM) / 2 on 3x3 windows without padding (a map 2 px smaller), clamped to
    [0, 1]: the release's SSIM."""
    c1, c2 = 0.01**2, 0.03**2
    mu_x, mu_y = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sig_x = F.avg_pool2d(x * x, 3, 1) - mu_x * mu_x
    sig_y = F.avg_pool2d(y * y, 3, 1) - mu_y * mu_y
    sig_xy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    num = (2 * mu_x * mu_y + c1) * (2 * sig_xy + c2)
    den = (mu_x * mu_x + mu_y * mu_y + c1) * (sig_x + sig_y + c2)
    return torch.clamp((1 - num / den) / 2, 0, 1)


def masked_photometric_images(
    img: torch.Tensor, recon: torch.Tensor, visible: torch.Tensor, w: PhotometricWeights
) -> torch.Tensor:
    """The release's masking (docs/method.md, "Photometric loss", "Release:"): L1 map
    masked, SSIM (unpadded) and census computed on the masked images, each averaged over
    its elements, the sum divided by (mean of the mask + 1e-6)."""
    total = img.new_zeros(())
    if w.l1:
        total = total + (w.l1 * (img - recon).abs() * visible).mean()
    if w.ssim:
        total = total + (w.ssim * ssim_distance_valid(recon * visible, img * visible)).mean()
    if w.census:
        total = total + (w.census * census_distance(recon * visible, img * visible)).mean()
    return total / (visible.mean() + 1e-6)


def _masked_term(masking: str):
    if masking == "maps":
        return masked_photometric
    if masking == "images":
        return masked_photometric_images
    raise ValueError(f"loss.photometric_masking must be maps or images, got {masking!r}")


def level_visibility(f12: torch.Tensor, f21: torch.Tensor, occlusion: str, lvl: int,
                      cfg: PhotometricConfig, finest: tuple[torch.Tensor, torch.Tensor] | None
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """Both frames' masks at one output: the test on this output's flows (`each`), or the
    finest output's masks nearest-downsampled (`finest_downsampled`, the release)."""
    if cfg.occlusion_levels == "each" or lvl == 0:
        return visibility(f12, f21, occlusion), visibility(f21, f12, occlusion)
    if cfg.occlusion_levels != "finest_downsampled":
        raise ValueError("loss.occlusion_levels must be each or finest_downsampled, got "
                         f"{cfg.occlusion_levels!r}")
    size = tuple(f12.shape[-2:])
    return (F.interpolate(finest[0], size, mode="nearest"),
            F.interpolate(finest[1], size, mode="nearest"))


def photometric_loss(
    img1: torch.Tensor,
    img2: torch.Tensor,
    flows_fw: Sequence[torch.Tensor],
    flows_bw: Sequence[torch.Tensor],
    cfg: PhotometricConfig,
    occlusion: str = "fb",
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Multi-level photometric (+ optional smoothness) loss of one first pass.

    img1, img2: B x 3 x H x W in [0, 1]; flows_fw / flows_bw: lists of B x 2 x h x w,
    finest first. `occlusion` is "fb" (forward-backward test) or "range" (range map).
    Returns (loss, parts) where parts holds `photo`, `smooth` and the finest-level
    visibility masks `visible1`, `visible2` (B x 1 x H x W, 1 = visible).
    """
    if occlusion not in ("fb", "range"):
        raise ValueError(f"occlusion must be 'fb' or 'range', got {occlusion!r}")
    photo = img1.new_zeros(())
    smooth = img1.new_zeros(())
    parts: dict[str, torch.Tensor] = {}
    term_fn = _masked_term(cfg.masking)
    finest = None
    for lvl, (f12, f21) in enumerate(zip(flows_fw, flows_bw)):
        weight = cfg.level_weights[lvl] if lvl < len(cfg.level_weights) else 0.0
        need_smooth = lvl == 0 and cfg.smooth_weight > 0
        if weight == 0 and not need_smooth and lvl > 0:
            continue
        f12, f21 = f12.float(), f21.float()
        size = tuple(f12.shape[-2:])
        i1, i2 = resize_area(img1, size), resize_area(img2, size)
        vis1, vis2 = level_visibility(f12, f21, occlusion, lvl, cfg, finest)
        if lvl == 0:
            parts["visible1"], parts["visible2"] = vis1, vis2
            finest = (vis1, vis2)
        if weight:
            term = term_fn(i1, warp(i2, f12), vis1, cfg.weights)
            if cfg.with_backward:
                term = (term + term_fn(i2, warp(i1, f21), vis2, cfg.weights)) / 2
            photo = photo + weight * term
        if need_smooth:
            s = float(min(size))
            sm = smoothness_2nd(f12 / s, i1, cfg.smooth_alpha)
            if cfg.with_backward:
                sm = (sm + smoothness_2nd(f21 / s, i2, cfg.smooth_alpha)) / 2
            smooth = smooth + sm
    loss = photo + cfg.smooth_weight * smooth
    parts["photo"] = photo.detach()
    parts["smooth"] = smooth.detach()
    return loss, parts


def masked_flow_l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum over pixels of mask * |pred - target|_1 divided by the sum of the mask."""
    d = (pred.float() - target.float()).abs().sum(1, keepdim=True)
    return (d * mask).sum() / (mask.sum() + 1e-7)


def ar_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor,
            components: str = "sum") -> torch.Tensor:
    """l_ar (and l_aug) of docs/method.md, "AR self-supervision": sum(mask' |F' - U'|_1) /
    sum(mask') between the second (third) pass's output 0 `pred` and the transformed
    first-pass flow `target`, which is detached. `components` "mean" is the release's
    form, mean(|F' - U'| mask') / (mean(mask') + 1e-7) over both components, i.e. half
    the sum's value ("Release:" (a))."""
    if components == "sum":
        return masked_flow_l1(pred, target.detach(), valid)
    if components != "mean":
        raise ValueError(f"ar.flow_l1 must be sum or mean, got {components!r}")
    d = (pred.float() - target.detach().float()).abs()
    return (d * valid).mean() / (valid.mean() + 1e-7)


# ------------------------------------------------------------------ supervised loss
# PWC-Net's level weights (finest first) for per-level sums of the endpoint error in
# input-pixel units (docs/training.md, "Supervised pre-training on synthetic ground truth").
PWC_LEVEL_WEIGHTS = (0.005, 0.01, 0.02, 0.08, 0.32)


def downsample_flow_gt(flow: torch.Tensor, valid: torch.Tensor, factor: int
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """Ground truth (B x 2 x H x W, B x 1 x H x W) averaged over valid pixels of each
    factor x factor block; values stay in input pixels; a block is valid when more than
    half of its pixels are."""
    if factor == 1:
        return flow, valid
    m = F.avg_pool2d(valid, factor)
    f = F.avg_pool2d(flow * valid, factor) / m.clamp_min(1e-6)
    return f, (m > 0.5).to(flow.dtype)


def supervised_flow_loss(flows: Sequence[torch.Tensor], gt: torch.Tensor, valid: torch.Tensor,
                         level_weights: Sequence[float] = PWC_LEVEL_WEIGHTS,
                         norm: str = "robust", q: float = 0.4, eps: float = 0.01
                         ) -> torch.Tensor:
    """Multi-scale endpoint-error loss against dense ground truth (PWC-Net style).

    flows: network outputs, finest (input resolution) first, each in its own pixel units;
    gt, valid: B x 2 x H x W flow in input pixels and B x 1 x H x W validity. Per level,
    the error is measured in input pixels on the valid pixels of the block-averaged ground
    truth: ``epe`` = |e|_2, ``robust`` = (|e|_1 + eps)^q (PWC-Net's fine-tuning loss).
    Level sums are weighted by `level_weights` and divided by weight 0 times the valid
    count of level 0, so the value is a mean per finest-level pixel.
    """
    if norm not in ("epe", "robust"):
        raise ValueError(f"supervised norm must be 'epe' or 'robust', got {norm!r}")
    gt, valid = gt.float(), valid.float()
    h = gt.shape[-2]
    total = gt.new_zeros(())
    count0 = valid.sum().clamp_min(1.0)
    w0 = float(level_weights[0])
    for lvl, flow in enumerate(flows):
        weight = float(level_weights[lvl]) if lvl < len(level_weights) else 0.0
        if weight == 0:
            continue
        factor = h // flow.shape[-2]
        g, m = downsample_flow_gt(gt, valid, factor)
        err = flow.float() * factor - g
        if norm == "epe":
            d = err.pow(2).sum(1, keepdim=True).add(1e-8).sqrt()
        else:
            d = (err.abs().sum(1, keepdim=True) + eps).pow(q)
        total = total + weight * (d * m).sum()
    return total / (w0 * count0)


# ------------------------------------------------------------------------ the objective
LOSS_TERMS = ("photometric", "supervised", "distill", "ar", "aug")
DISTILL_REGIONS = ("occluded", "all")


@dataclass(frozen=True)
class LossWeights:
    """Weights of the terms of `total_loss`. The defaults are the paper's (docs/method.md,
    "Semantic augmentation and the occluder cache": l = l_ph + 0.02 (l_ar + l_aug));
    `supervised` and `distill` are this project's additions, 0 in every paper config."""

    photometric: float = 1.0
    supervised: float = 0.0
    distill: float = 0.0
    ar: float = 0.02
    aug: float = 0.02

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> LossWeights:
        """The weights of a resolved training config (loss.photometric.weight,
        loss.supervised.weight, ar.weight, sem_aug.weight)."""
        return cls(photometric=float(cfg["loss"]["photometric"]["weight"]),
                   supervised=float(cfg["loss"]["supervised"]["weight"]),
                   distill=float(cfg["loss"]["distill"]["weight"]),
                   ar=float(cfg["ar"]["weight"]), aug=float(cfg["sem_aug"]["weight"]))


def total_loss(terms: Mapping[str, torch.Tensor], weights: LossWeights,
               zero: torch.Tensor) -> torch.Tensor:
    """The objective of one iteration (docs/method.md, "Schedule"):

        l = w_ph l_ph + w_sup l_sup + w_dist l_dist + lambda_ar l_ar + lambda_aug l_aug

    `terms` holds the terms computed at this iteration under the names of `LOSS_TERMS`
    (`terms_at` says which are on); a term left out adds nothing. The sum starts from
    `zero` (a 0-d tensor on the training device) and adds in the order above."""
    unknown = sorted(set(terms) - set(LOSS_TERMS))
    if unknown:
        raise ValueError(f"unknown loss terms {unknown}; expected {LOSS_TERMS}")
    total = zero
    for name in LOSS_TERMS:
        if name in terms:
            total = total + getattr(weights, name) * terms[name]
    return total


@dataclass(frozen=True)
class ActiveTerms:
    """What one iteration computes (docs/method.md, "Schedule"): before `loss.stage1` the
    first pass's photometric term is L1 + SSIM with range-map occlusion, from it census
    with forward-backward occlusion; the AR pass from `ar.start`, semantic augmentation
    from `sem_aug.start`; photometric and supervised terms by their weight, start, stop."""

    stage1: bool
    photometric: bool
    supervised: bool
    ar: bool
    aug: bool
    occlusion: str  # "range" or "fb": the first pass's occlusion test
    distill: bool = False

    @property
    def needs_backward(self) -> bool:
        """The backward flow serves the photometric term and the masks of the AR / aug /
        distillation passes."""
        return self.photometric or self.ar or self.aug or self.distill

    @property
    def stage(self) -> int:
        """0 before stage 1, 1 from stage 1 (census + AR), 2 from semantic augmentation."""
        return 2 if self.aug else 1 if self.stage1 else 0


def _term_on(term: Mapping[str, Any], it: int) -> bool:
    stop = term.get("stop")
    return (float(term["weight"]) > 0 and it >= int(term["start"])
            and (stop is None or it < int(stop)))


def terms_at(cfg: Mapping[str, Any], it: int) -> ActiveTerms:
    """The terms a resolved training config turns on at iteration `it`."""
    stage1 = it >= int(cfg["loss"]["stage1"])
    return ActiveTerms(
        stage1=stage1,
        photometric=_term_on(cfg["loss"]["photometric"], it),
        supervised=_term_on(cfg["loss"]["supervised"], it),
        ar=bool(cfg["ar"]["enabled"]) and it >= int(cfg["ar"]["start"]),
        aug=bool(cfg["sem_aug"]["enabled"]) and it >= int(cfg["sem_aug"]["start"]),
        occlusion=cfg["loss"]["occlusion_after" if stage1 else "occlusion_before"],
        distill=_term_on(cfg["loss"]["distill"], it))


def distill_loss(flow: torch.Tensor, teacher: torch.Tensor, visible: torch.Tensor,
                 region: str) -> torch.Tensor:
    """l_dist: the L1 distance of output 0 `flow` from the frozen starting model's output 0
    `teacher` (detached), averaged over frame 1's occluded pixels (1 - `visible`, the first
    pass's occlusion mask) or over all pixels. The unsupervised terms give no signal where
    frame 1 is occluded; this keeps what the starting model knew there."""
    if region not in DISTILL_REGIONS:
        raise ValueError(f"distill region must be one of {DISTILL_REGIONS}, got {region!r}")
    mask = (1.0 - visible.float()) if region == "occluded" else torch.ones_like(visible)
    return masked_flow_l1(flow, teacher.detach(), mask.detach())
