"""The random choices of semantic augmentation behind one interface.

Every random choice of the occluder cache and the third pass (docs/method.md, "Semantic
augmentation and the occluder cache") goes through `SemAugDraws`: by default
`TorchDraws` on the trainer's generator; `ReplayDraws` feeds recorded choices (e.g. the
release's, tests/test_release_sem_aug_fixtures.py) through the same code path.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any

import torch

if TYPE_CHECKING:
    from training.semantic_aug import SemAugConfig


class SemAugDraws(ABC):
    """The random choices of the cache and the third pass (docs/method.md, "Semantic
    augmentation and the occluder cache"). Subclasses return them; the functions of this
    module take one (or a torch.Generator, wrapped in `TorchDraws`)."""

    @abstractmethod
    def class_orders(self, ready: list[str], n: int) -> list[list[str]]:
        """`n` random orders of the ready classes (one per image, or one per batch)."""

    @abstractmethod
    def entry(self, cls: str, n_items: int) -> int:
        """One uniform index into a class cache of `n_items` (`entry_draw: independent`)."""

    @abstractmethod
    def distinct_entries(self, cls: str, n_items: int, k: int) -> list[int]:
        """`k` distinct indices into a class cache (`entry_draw: distinct`)."""

    @abstractmethod
    def motion(self, b: int, cfg: SemAugConfig) -> tuple[torch.Tensor, torch.Tensor]:
        """Per pasted object a motion scale U(scale_range) and a sign (+-1), B each."""

    @abstractmethod
    def replace_slot(self, cls: str, capacity: int) -> int:
        """The slot a push replaces once the class cache is full (`independent`)."""

    @abstractmethod
    def overwrite_slots(self, cls: str, pool: int, k: int) -> list[int]:
        """`k` distinct slots among the first `pool` that a batch's push overwrites
        (`entry_draw: distinct`, the release's push)."""

    @abstractmethod
    def vehicle(self, n: int) -> int:
        """Which of an image's `n` accepted vehicles is cached (`vehicles_cached:
        one_random`)."""


class TorchDraws(SemAugDraws):
    """The choices drawn from a torch.Generator (the trainer's; the order of the draws is
    that of the code before this interface, so seeded runs are unchanged)."""

    def __init__(self, gen: torch.Generator) -> None:
        self.gen = gen

    def _randint(self, n: int) -> int:
        return int(torch.randint(0, n, (1,), generator=self.gen, device=self.gen.device))

    def _perm(self, n: int) -> list[int]:
        return [int(i) for i in torch.randperm(n, generator=self.gen, device=self.gen.device)]

    def class_orders(self, ready: list[str], n: int) -> list[list[str]]:
        return [[ready[j] for j in self._perm(len(ready))] for _ in range(n)]

    def entry(self, cls: str, n_items: int) -> int:
        return self._randint(n_items)

    def distinct_entries(self, cls: str, n_items: int, k: int) -> list[int]:
        return self._perm(n_items)[:k]

    def motion(self, b: int, cfg: SemAugConfig) -> tuple[torch.Tensor, torch.Tensor]:
        lo, hi = cfg.scale_range
        scale = lo + (hi - lo) * torch.rand(b, generator=self.gen, device=self.gen.device)
        sign = torch.where(torch.rand(b, generator=self.gen, device=self.gen.device)
                           < cfg.reverse_prob, -1.0, 1.0)
        return scale, sign

    def replace_slot(self, cls: str, capacity: int) -> int:
        return self._randint(capacity)

    def overwrite_slots(self, cls: str, pool: int, k: int) -> list[int]:
        return self._perm(pool)[:k]

    def vehicle(self, n: int) -> int:
        return self._randint(n)


class ReplayDraws(SemAugDraws):
    """Recorded choices fed back in call order: `record` maps a method name of
    `SemAugDraws` to the list of its results (motion: pairs of scale and sign lists;
    class_orders: lists of orders). A call beyond the record is an error."""

    def __init__(self, record: dict[str, list]) -> None:
        self.record = {k: list(v) for k, v in record.items()}

    def _next(self, name: str) -> Any:
        queue = self.record.get(name)
        if not queue:
            raise LookupError(f"ReplayDraws: no recorded {name} left")
        return queue.pop(0)

    def class_orders(self, ready: list[str], n: int) -> list[list[str]]:
        orders = [[c for c in order if c in ready] for order in self._next("class_orders")]
        if len(orders) != n or any(sorted(o) != sorted(ready) for o in orders):
            raise ValueError(f"ReplayDraws: recorded orders {orders} do not fit {ready} x {n}")
        return orders

    def entry(self, cls: str, n_items: int) -> int:
        return int(self._next("entry"))

    def distinct_entries(self, cls: str, n_items: int, k: int) -> list[int]:
        idx = [int(i) for i in self._next("distinct_entries")]
        if len(idx) != k or len(set(idx)) != k or max(idx) >= n_items:
            raise ValueError(f"ReplayDraws: {idx} are not {k} distinct of {n_items}")
        return idx

    def motion(self, b: int, cfg: SemAugConfig) -> tuple[torch.Tensor, torch.Tensor]:
        scale, sign = self._next("motion")
        return (torch.as_tensor(scale, dtype=torch.float32),
                torch.as_tensor(sign, dtype=torch.float32))

    def replace_slot(self, cls: str, capacity: int) -> int:
        return int(self._next("replace_slot"))

    def overwrite_slots(self, cls: str, pool: int, k: int) -> list[int]:
        idx = [int(i) for i in self._next("overwrite_slots")]
        if len(idx) != k or max(idx, default=0) >= pool:
            raise ValueError(f"ReplayDraws: {idx} are not {k} slots of {pool}")
        return idx

    def vehicle(self, n: int) -> int:
        return int(self._next("vehicle"))

    def left(self) -> dict[str, int]:
        """How many recorded choices of each kind were not used."""
        return {k: len(v) for k, v in self.record.items() if v}


def as_draws(gen: torch.Generator | SemAugDraws) -> SemAugDraws:
    """A generator wrapped in `TorchDraws`; a `SemAugDraws` as it is."""
    return gen if isinstance(gen, SemAugDraws) else TorchDraws(gen)
