"""The training stream: an infinite, resumable sequence of augmented pairs, and the sampler
that hands each rank its sample counters."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from training.pair_augment import (
    FramePhotometrics,
    blank_semantics,
    hflip,
    photometric_pair,
    scale_and_crop,
    swap_frames,
)
from training.small_motion_pairs import SmallMotion, small_motion_pair

PAIR_KEYS = ("img1", "img2", "sem1", "sem2")


@dataclass(frozen=True)
class StreamAugment:
    """Load-time augmentation of the training stream (config ``data``; docs/training.md).

    crop: (h, w) random crop after scaling (None = the whole frame); scale: log-uniform
    rescale range; blank_semantics: fraction of pairs whose label maps become all-ignore;
    photometric: camera-like differences between the frames; flow_gt: keep the dataset's
    ground truth (``flow``, ``valid``) for the supervised loss — swapped frames would need
    the backward flow, so `swap` is not applied to such items.
    """

    hflip: bool = True
    swap: bool = True
    crop: tuple[int, int] | None = None
    scale: tuple[float, float] = (1.0, 1.0)
    blank_semantics: float = 0.0
    photometric: FramePhotometrics = field(default_factory=FramePhotometrics)
    small_motion: SmallMotion = field(default_factory=SmallMotion)
    flow_gt: bool = False


class TrainView(Dataset):
    """Infinite, resumable training stream over a dataset.

    Item ``n`` (the global sample counter) is pair ``perm_e[n % N]`` of epoch
    ``e = n // N`` with a random horizontal flip, frame swap and the other augmentations of
    `augment` drawn from a generator seeded by (seed, n): the stream is a pure function of
    n, so resuming at any counter (and any number of workers or ranks) reproduces it.
    """

    def __init__(self, dataset: Dataset, seed: int, hflip: bool = True, swap: bool = True,
                 augment: StreamAugment | None = None):
        self.dataset = dataset
        self.seed = int(seed)
        self.aug = augment or StreamAugment(hflip=hflip, swap=swap)
        self._perm_epoch = -1
        self._perm: np.ndarray | None = None

    def __len__(self) -> int:  # nominal; the sampler decides what is drawn
        return len(self.dataset)

    def index_of(self, n: int) -> int:
        """The dataset index of sample counter `n`."""
        size = len(self.dataset)
        epoch = n // size
        if epoch != self._perm_epoch:
            self._perm = np.random.default_rng([self.seed, epoch, 7]).permutation(size)
            self._perm_epoch = epoch
        return int(self._perm[n % size])

    def __getitem__(self, n: int) -> dict[str, torch.Tensor]:
        a = self.aug
        raw = self.dataset[self.index_of(int(n))]
        item = {k: raw[k] for k in PAIR_KEYS}
        if a.flow_gt:
            item["flow"] = torch.as_tensor(raw["flow"]).permute(2, 0, 1).float()
            item["valid"] = torch.as_tensor(raw["valid_occ"]).bool()
        rng = np.random.default_rng([self.seed, int(n), 11])
        flip, swap = rng.random() < 0.5, rng.random() < 0.5  # first draws: as before
        if a.hflip and flip:
            item = hflip(item)
        if a.swap and swap and not a.flow_gt:
            item = swap_frames(item)
        if a.crop is not None or a.scale != (1.0, 1.0):
            item = scale_and_crop(item, a.crop, a.scale, rng)
        if a.small_motion.enabled:  # its own generator: the pair's other draws stay as they were
            sm_rng = np.random.default_rng([self.seed, int(n), 13])
            if sm_rng.random() < a.small_motion.fraction:
                item = small_motion_pair(item, a.small_motion, sm_rng)
        if a.photometric.enabled:
            item["img1"], item["img2"] = photometric_pair(item["img1"], item["img2"],
                                                          a.photometric, rng)
        if a.blank_semantics > 0 and rng.random() < a.blank_semantics:
            item = blank_semantics(item)
        return {k: v.contiguous() for k, v in item.items()}


class CounterSampler(Sampler):
    """Yields global sample counters for one rank: batches of `batch` consecutive counters,
    rank r taking the r-th block of each global batch, starting at global batch `start`."""

    def __init__(self, start_batch: int, batch: int, rank: int = 0, world: int = 1) -> None:
        self.start_batch, self.batch, self.rank, self.world = start_batch, batch, rank, world

    def __iter__(self):
        it = self.start_batch
        while True:
            base = (it * self.world + self.rank) * self.batch
            yield from range(base, base + self.batch)
            it += 1

    def __len__(self) -> int:  # pragma: no cover - infinite
        return 2**62
