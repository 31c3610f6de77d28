"""Colour statistics transfer for the synthetic anchor of an adaptation.

An anchored adaptation (docs/training.md, "Adapting to your camera") mixes a user's
unlabelled frames with rendered pairs that carry exact flow. The renderer's daylight
colours differ from a fleet camera's (colour cast, exposure, dusk), so the supervised term
teaches flow on images unlike the ones the model must work on. With ``match_appearance``
on a ``concat`` dataset, every labelled pair is moved to the colour statistics of the
unlabelled frames, without any label: the per-channel mean and standard deviation of the
pair's first frame are mapped onto those of the user's frames (Reinhard et al., "Color
transfer between images", 2001, here per RGB channel), and the same affine map is applied
to both frames, so brightness constancy between them — which the photometric losses rely
on — and the flow are unchanged.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from semarflow_core.errors import DatasetError

STAT_SAMPLES = 64     # frames of the target parts measured for their colour statistics
MIN_STD = 1.0         # grey levels: a channel flatter than this is only shifted, not scaled


def channel_stats(images: list[torch.Tensor]) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and standard deviation (grey levels) over uint8 CHW images."""
    if not images:
        raise DatasetError("match_appearance: no frames to measure colour statistics on")
    pix = np.concatenate([np.asarray(im, np.float64).reshape(im.shape[0], -1) for im in images],
                         axis=1)
    return pix.mean(axis=1), pix.std(axis=1)


def target_stats(parts: list[Dataset], samples: int = STAT_SAMPLES
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Colour statistics of `parts` (the unlabelled frames) from up to `samples` first
    frames spread evenly over them."""
    index = [(p, i) for p in parts for i in range(len(p))]
    if not index:
        raise DatasetError("match_appearance: the unlabelled parts hold no pairs")
    picks = np.unique(np.linspace(0, len(index) - 1, min(samples, len(index))).round()
                      .astype(int))
    return channel_stats([index[k][0][index[k][1]]["img1"] for k in picks])


def match_pair(img1: torch.Tensor, img2: torch.Tensor, mean: np.ndarray, std: np.ndarray
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """Both uint8 CHW frames under the one affine per-channel map that gives `img1` the
    target `mean` / `std`."""
    src_mean, src_std = channel_stats([img1])
    scale = np.where(src_std >= MIN_STD, std / np.maximum(src_std, MIN_STD), 1.0)
    shift = mean - scale * src_mean
    scale_t = torch.from_numpy(scale.astype(np.float32))[:, None, None]
    shift_t = torch.from_numpy(shift.astype(np.float32))[:, None, None]

    def apply(img: torch.Tensor) -> torch.Tensor:
        out = img.to(torch.float32) * scale_t + shift_t
        return out.round_().clamp_(0, 255).to(torch.uint8)

    return apply(img1), apply(img2)


class AppearanceMatched(Dataset):
    """A labelled dataset whose pairs are colour-matched to given statistics (`match_pair`);
    ground truth and semantic maps pass through unchanged."""

    def __init__(self, dataset: Dataset, mean: np.ndarray, std: np.ndarray) -> None:
        self.dataset = dataset
        self.mean = np.asarray(mean, np.float64)
        self.std = np.asarray(std, np.float64)
        self.has_semantics = getattr(dataset, "has_semantics", False)
        self.name = f"{getattr(dataset, 'name', '?')} (colour-matched)"

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        item = dict(self.dataset[idx])
        item["img1"], item["img2"] = match_pair(item["img1"], item["img2"], self.mean, self.std)
        return item
