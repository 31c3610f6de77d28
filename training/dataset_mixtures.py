"""Training sets made of several datasets (``type: concat``): one after the other
(`ConcatPairs`), drawn in fixed shares (`MixedPairs`), and `Unlabelled`, a set without
ground truth inside a supervised mixture."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from semarflow_core.errors import DatasetError


class Unlabelled(Dataset):
    """A training set without ground truth inside a supervised mixture: its items get zero
    flow marked invalid everywhere (``flow``, ``valid_occ``), which the supervised loss
    ignores (it averages over valid pixels)."""

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset
        self.has_semantics = getattr(dataset, "has_semantics", False)
        self.name = getattr(dataset, "name", "?")

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        item = dict(self.dataset[idx])
        h, w = item["img1"].shape[-2:]
        item.update(flow=np.zeros((h, w, 2), np.float32), valid_occ=np.zeros((h, w), bool))
        return item


class ConcatPairs(torch.utils.data.ConcatDataset):
    """Several training datasets as one (``type: concat``, ``datasets: [...]``)."""

    def __init__(self, parts: list[Dataset]) -> None:
        super().__init__(parts)
        self.has_semantics = all(getattr(p, "has_semantics", False) for p in parts)
        self.name = "+".join(getattr(p, "name", "?") for p in parts)


class MixedPairs(Dataset):
    """Several training datasets drawn in fixed shares (``concat`` with ``fractions``).

    An epoch of the training stream is a permutation of this set, so part i supplies
    ``fractions[i]`` of every epoch whatever its length: each part gets a virtual length
    in proportion to its share, long enough that the part whose pairs run out first is
    seen whole once, and virtual index j of part i is its pair ``j % len(part)``.
    """

    def __init__(self, parts: list[Dataset], fractions: list[float]) -> None:
        try:
            shares = [float(f) for f in fractions]
        except (TypeError, ValueError):
            raise DatasetError(f"dataset 'concat': fractions must be numbers, got {fractions!r}"
                               ) from None
        if len(shares) != len(parts) or any(f <= 0 for f in shares):
            raise DatasetError(f"dataset 'concat': fractions needs one positive share per "
                               f"dataset ({len(parts)}), got {fractions!r}")
        total = sum(shares)
        shares = [f / total for f in shares]
        epoch = max(len(p) / f for p, f in zip(parts, shares))
        self.parts = parts
        self.lengths = [max(1, round(f * epoch)) for f in shares]
        self.offsets = np.cumsum([0, *self.lengths])
        self.has_semantics = all(getattr(p, "has_semantics", False) for p in parts)
        self.name = "+".join(f"{getattr(p, 'name', '?')} ({f:.0%})"
                             for p, f in zip(parts, shares))

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def part_of(self, idx: int) -> tuple[int, int]:
        """(part, index within the part) of virtual index `idx`."""
        if not 0 <= idx < len(self):
            raise IndexError(idx)
        part = int(np.searchsorted(self.offsets, idx, side="right")) - 1
        return part, (idx - int(self.offsets[part])) % len(self.parts[part])

    def __getitem__(self, idx: int) -> dict[str, Any]:
        part, j = self.part_of(int(idx))
        return self.parts[part][j]
