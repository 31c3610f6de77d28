"""The trainer's Adam: parameter groups and the reset at a data-stage switch.

docs/method.md, "Schedule", "Release:" (b), (c): the release builds a new Adam when it moves
to the next training set (`optim.reset_at_stage_switch: true`), exempts biases from weight
decay (`optim.decay_biases: false`; parameters named neither weight nor bias form a third
group without decay, as there) and uses eps 1e-7 (`optim.eps`). This code's defaults keep
one group with weight decay on every parameter, eps 1e-8 and the moments across stages.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch


def param_groups(model: torch.nn.Module, weight_decay: float,
                 decay_biases: bool) -> list[dict[str, Any]]:
    """One group with `weight_decay` on all parameters, or the release's three groups:
    biases (no decay), weights (decay), the rest (no decay), by parameter name."""
    if decay_biases:
        return [{"params": list(model.parameters()), "weight_decay": weight_decay}]
    named = list(model.named_parameters())
    return [
        {"params": [p for n, p in named if ".bias" in n], "weight_decay": 0.0},
        {"params": [p for n, p in named if ".weight" in n], "weight_decay": weight_decay},
        {"params": [p for n, p in named if ".bias" not in n and ".weight" not in n],
         "weight_decay": 0.0},
    ]


def build_adam(model: torch.nn.Module, optim: Mapping[str, Any], lr: float
               ) -> torch.optim.Adam:
    """Adam of a resolved config's `optim` section at learning rate `lr`."""
    return torch.optim.Adam(
        param_groups(model, float(optim["weight_decay"]), bool(optim.get("decay_biases", True))),
        lr=lr, betas=tuple(optim["betas"]), eps=float(optim.get("eps", 1.0e-8)))


def resets_at(optim: Mapping[str, Any], stage_starts: list[int], iteration: int) -> bool:
    """True where a new Adam replaces the old one: at the start of every data stage after
    the first, when `optim.reset_at_stage_switch` is on."""
    return bool(optim.get("reset_at_stage_switch", False)) and iteration in [
        s for s in stage_starts if s > 0]
