"""Load-time augmentation of training pairs: scale + random crop, photometric differences
between the two frames, blanked label maps (docs/training.md, "Training at the inference
pixel scale" and "Photometric augmentation").

All functions act on one item (dict of CPU tensors: ``img1``/``img2`` 3 x H x W uint8,
``sem1``/``sem2`` H x W uint8 trainIds, optional ``flow`` 2 x H x W float32 and ``valid``
H x W bool ground truth) and draw their randomness from a numpy Generator, so that the
training stream stays a pure function of the sample counter (TrainView).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from semarflow_core.labels import IGNORE

Item = dict[str, torch.Tensor]


# ---------------------------------------------------------------------- geometry
def _resize_item(item: Item, scale_y: float, scale_x: float) -> Item:
    """Images bilinear, labels and validity nearest, flow bilinear with its values scaled."""
    h, w = item["img1"].shape[-2:]
    nh, nw = max(1, round(h * scale_y)), max(1, round(w * scale_x))
    if (nh, nw) == (h, w):
        return item
    out = dict(item)
    for k in ("img1", "img2"):
        x = F.interpolate(item[k][None].float(), size=(nh, nw), mode="bilinear",
                          align_corners=False)
        out[k] = x[0].round().clamp(0, 255).to(torch.uint8)
    for k in ("sem1", "sem2"):
        out[k] = F.interpolate(item[k][None, None].float(), size=(nh, nw),
                               mode="nearest")[0, 0].to(torch.uint8)
    if "flow" in item:
        f = F.interpolate(item["flow"][None], size=(nh, nw), mode="bilinear",
                          align_corners=False)[0]
        f = f * torch.tensor([nw / w, nh / h], dtype=f.dtype).view(2, 1, 1)
        v = F.interpolate(item["valid"][None, None].float(), size=(nh, nw), mode="nearest")
        out["flow"], out["valid"] = f, v[0, 0] > 0.5
    return out


def scale_and_crop(item: Item, crop: tuple[int, int] | None, scale_range: tuple[float, float],
                   rng: np.random.Generator) -> Item:
    """Rescale by a log-uniform factor from `scale_range` (never below the crop size), then
    cut a random `crop` (h, w); flow values follow the scale, crops leave them unchanged."""
    lo, hi = scale_range
    h, w = item["img1"].shape[-2:]
    s = math.exp(rng.uniform(math.log(lo), math.log(hi))) if hi > lo else float(lo)
    if crop is not None:
        s = max(s, crop[0] / h, crop[1] / w)
    if abs(s - 1.0) > 1e-6:
        item = _resize_item(item, s, s)
    if crop is None:
        return item
    ch, cw = crop
    h, w = item["img1"].shape[-2:]
    y0 = int(rng.integers(0, h - ch + 1))
    x0 = int(rng.integers(0, w - cw + 1))
    return {k: v[..., y0:y0 + ch, x0:x0 + cw] for k, v in item.items()}


def hflip(item: Item) -> Item:
    """Mirror left-right; the flow's u component changes sign."""
    out = {k: v.flip(-1) for k, v in item.items()}
    if "flow" in out:
        out["flow"] = out["flow"] * torch.tensor([-1.0, 1.0]).view(2, 1, 1)
    return out


def swap_frames(item: Item) -> Item:
    """Frame 2 first (only for items without ground truth: the backward flow is unknown)."""
    return {**item, "img1": item["img2"], "img2": item["img1"],
            "sem1": item["sem2"], "sem2": item["sem1"]}


def blank_semantics(item: Item) -> Item:
    """Both label maps all ignore (255): the model must also work without segmentation."""
    return {**item, "sem1": torch.full_like(item["sem1"], IGNORE),
            "sem2": torch.full_like(item["sem2"], IGNORE)}


# -------------------------------------------------------------------- photometry
@dataclass(frozen=True)
class FramePhotometrics:
    """Camera-like differences between and within the two frames (probabilities per pair).

    gain: exposure of frame 1, log-uniform in [1/gain, gain]; frame_gain: extra change of
    frame 2 (auto-exposure between frames); gamma and colour (per-channel gain) shared by
    both frames; vignetting strength up to `vignette` (shared: a lens property); Gaussian
    noise sigma up to `noise` grey levels per frame; blur (Gaussian or a short motion-blur
    line) with probability `blur_p`; JPEG re-compression at quality 30..90 with
    probability `jpeg_p`; grey frames (as KITTI 2012's grey camera) with probability
    `gray_p`.
    """

    enabled: bool = False
    gain: float = 1.4
    frame_gain: float = 1.08
    gamma: float = 1.25
    colour: float = 0.08
    vignette: float = 0.35
    noise: float = 4.0
    blur_p: float = 0.25
    jpeg_p: float = 0.3
    gray_p: float = 0.15


def _vignette_map(h: int, w: int, strength: float) -> np.ndarray:
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xs - w / 2) / (w / 2)) ** 2 + ((ys - h / 2) / (w / 2)) ** 2
    return (1.0 - strength * np.clip(r2, 0, 1.5) / 1.5)[..., None]


def _blur(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    if rng.random() < 0.5:
        return cv2.GaussianBlur(img, (0, 0), sigmaX=float(rng.uniform(0.4, 1.2)))
    length = int(rng.integers(3, 8))
    kernel = np.zeros((length, length), np.float32)
    kernel[length // 2, :] = 1.0 / length
    rot = cv2.getRotationMatrix2D(((length - 1) / 2, (length - 1) / 2),
                                  float(rng.uniform(-30, 30)), 1.0)
    kernel = cv2.warpAffine(kernel, rot, (length, length))
    kernel /= max(kernel.sum(), 1e-6)
    return cv2.filter2D(img, -1, kernel)


def _jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB) if ok else rgb


def photometric_pair(img1: torch.Tensor, img2: torch.Tensor, cfg: FramePhotometrics,
                     rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Apply one draw of `cfg` to two 3 x H x W uint8 frames; returns new uint8 tensors."""
    h, w = img1.shape[-2:]
    log_gain = math.log(cfg.gain)
    g1 = math.exp(rng.uniform(-log_gain, log_gain))
    g2 = g1 * math.exp(rng.uniform(-math.log(cfg.frame_gain), math.log(cfg.frame_gain)))
    gamma = math.exp(rng.uniform(-math.log(cfg.gamma), math.log(cfg.gamma)))
    colour = rng.uniform(1 - cfg.colour, 1 + cfg.colour, size=3).astype(np.float32)
    vig = _vignette_map(h, w, float(rng.uniform(0, cfg.vignette)))
    gray = rng.random() < cfg.gray_p
    jpeg_q = int(rng.integers(30, 91)) if rng.random() < cfg.jpeg_p else 0
    out = []
    for img, gain in ((img1, g1), (img2, g2)):
        x = img.permute(1, 2, 0).numpy().astype(np.float32) / 255.0
        x = np.power(np.clip(x, 0, 1), gamma) * (gain * colour) * vig
        if gray:
            x = np.repeat(x @ np.array([[0.299], [0.587], [0.114]], np.float32), 3, axis=2)
        sigma = float(rng.uniform(0, cfg.noise)) / 255.0
        if sigma > 0:
            x = x + rng.normal(0.0, sigma, size=x.shape).astype(np.float32)
        x8 = np.clip(x * 255.0 + 0.5, 0, 255).astype(np.uint8)
        if rng.random() < cfg.blur_p:
            x8 = _blur(x8, rng)
        if jpeg_q:
            x8 = _jpeg(x8, jpeg_q)
        out.append(torch.from_numpy(np.ascontiguousarray(x8)).permute(2, 0, 1).contiguous())
    return out[0], out[1]
