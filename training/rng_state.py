"""Every random stream a training run draws from (Python, NumPy, torch CPU/CUDA and the
trainer's own generator), saved into and restored from the trainer state, so that a
resumed run continues exactly."""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import torch


def capture_rng(gen: torch.Generator) -> dict[str, Any]:
    """The current state of every stream, as tensors and plain values (weights_only-safe)."""
    np_state = np.random.get_state()
    rng = {
        "python": random.getstate(),
        "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)),
                  int(np_state[2]), int(np_state[3]), float(np_state[4])],
        "torch": torch.get_rng_state(),
        "gen": gen.get_state(),
    }
    if torch.cuda.is_available():
        rng["cuda"] = torch.cuda.get_rng_state_all()
    return rng


def restore_rng(rng: dict[str, Any], gen: torch.Generator) -> None:
    """Put every stream back to a state `capture_rng` saved."""
    random.setstate(rng["python"])
    n = rng["numpy"]
    np.random.set_state((n[0], n[1].numpy().astype(np.uint32), n[2], n[3], n[4]))
    torch.set_rng_state(rng["torch"])
    gen.set_state(rng["gen"])
    if "cuda" in rng and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(rng["cuda"])


def reseed(seed: int, gen: torch.Generator, rank: int = 0) -> None:
    """Fresh streams from one seed (a run continued from a weights-only snapshot)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    gen.manual_seed(seed * 1000 + rank + 1)
