"""Small-motion training pairs: frame 2 made from frame 1 by a small known camera motion
(docs/training.md, "Small-motion pairs"; docs/results.md, "Precision on small motions").

Given identical frames the long-run model answers with about 0.3 network pixels of flow
(0.5 image pixels on real frames) where the true flow is zero: it has learned what flow a
street scene usually has, and adds it where the cost volume says nothing moved. Almost
every rendered training pair has a moving camera, so nothing taught it otherwise. A share
of the training stream therefore becomes pairs whose frame 2 is frame 1 resampled by a
small affine motion, zero included: a stop, a crawl, a sub-pixel drift or a slight zoom,
with the exact flow as ground truth. Frame 2 keeps its own sensor noise and photometric
differences (the stream's photometric augmentation runs afterwards).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from semarflow_core.errors import InputError
from semarflow_core.labels import IGNORE

Item = dict[str, torch.Tensor]


@dataclass(frozen=True)
class SmallMotion:
    """``data.small_motion``: the share of pairs replaced (0 = off, the stream unchanged),
    the share of those with no motion at all, and the largest translation (px per axis),
    zoom (relative) and rotation (degrees) of the others, each drawn uniformly."""

    fraction: float = 0.0
    static: float = 0.25
    shift_px: float = 2.0
    zoom: float = 0.015
    rotate_deg: float = 0.3

    def __post_init__(self) -> None:
        for key in ("fraction", "static"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise InputError(f"data.small_motion.{key} must be in [0, 1], got {v!r}")
        for key, top in (("shift_px", 16.0), ("zoom", 0.2), ("rotate_deg", 10.0)):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= top):
                raise InputError(f"data.small_motion.{key} must be in [0, {top:g}], got {v!r}")

    @property
    def enabled(self) -> bool:
        return self.fraction > 0


def draw_affine(cfg: SmallMotion, h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """A 2 x 3 forward map x -> A x + t of a small motion (identity for a static pair):
    zoom and rotation about a random centre in the frame, then a translation."""
    if rng.random() < cfg.static:
        return np.float64([[1, 0, 0], [0, 1, 0]])
    s = 1.0 + rng.uniform(-cfg.zoom, cfg.zoom)
    a = np.deg2rad(rng.uniform(-cfg.rotate_deg, cfg.rotate_deg))
    cx, cy = rng.uniform(0.2, 0.8) * (w - 1), rng.uniform(0.3, 0.7) * (h - 1)
    tx, ty = rng.uniform(-cfg.shift_px, cfg.shift_px, size=2)
    lin = s * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    t = np.array([cx, cy]) - lin @ np.array([cx, cy]) + np.array([tx, ty])
    return np.concatenate((lin, t[:, None]), axis=1)


def small_motion_pair(item: Item, cfg: SmallMotion, rng: np.random.Generator) -> Item:
    """Replace frame 2 (image and labels) by frame 1 under a drawn small motion; the flow
    becomes that motion exactly, valid where the moved pixel stays inside the frame."""
    img1 = np.ascontiguousarray(item["img1"].permute(1, 2, 0).numpy())
    h, w = img1.shape[:2]
    m = draw_affine(cfg, h, w, rng)
    img2 = cv2.warpAffine(img1, m, (w, h), flags=cv2.INTER_CUBIC,
                          borderMode=cv2.BORDER_REFLECT)
    sem1 = np.ascontiguousarray(item["sem1"].numpy())
    sem2 = cv2.warpAffine(sem1, m, (w, h), flags=cv2.INTER_NEAREST,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=IGNORE)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    tx = m[0, 0] * xs + m[0, 1] * ys + m[0, 2]
    ty = m[1, 0] * xs + m[1, 1] * ys + m[1, 2]
    flow = np.stack((tx - xs, ty - ys)).astype(np.float32)
    valid = (tx >= 0) & (tx <= w - 1) & (ty >= 0) & (ty <= h - 1)
    out = {**item, "img2": torch.from_numpy(np.ascontiguousarray(img2)).permute(2, 0, 1),
           "sem2": torch.from_numpy(np.ascontiguousarray(sem2))}
    if "flow" in item:
        out["flow"] = torch.from_numpy(flow)
        out["valid"] = torch.from_numpy(valid)
    return out
