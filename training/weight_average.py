"""An exponential moving average of the trained weights (``optim.ema_decay``).

At a high learning rate consecutive checkpoints of one run differ by 1-2 px of EPE on the
same pairs; the average of two of them 100 iterations apart scored better than either
(docs/history.md, "Weight averaging"). With ``optim.ema_decay`` > 0 the trainer keeps
the average of the weights after every Adam step, w_ema <- d w_ema + (1 - d) w, and
validates and exports *it* (``last.pt``, ``best.pt``, ``iter_*.pt``), while the
optimiser goes on with the raw weights; both are in the trainer state, so ``--resume``
continues exactly. 1 / (1 - d) iterations is the averaging window (0.995: 200).
torch's own ``AveragedModel`` does the arithmetic.
"""

from __future__ import annotations

import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn


class WeightEMA:
    """The moving average of `model`'s parameters and buffers."""

    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        if not 0.0 < decay < 1.0:
            raise ValueError(f"EMA decay must be in (0, 1), got {decay}")
        self.decay = decay
        self.averaged = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay),
                                      use_buffers=True)

    @property
    def module(self) -> torch.nn.Module:
        """The network holding the averaged weights (what is validated and exported)."""
        return self.averaged.module

    @property
    def updates(self) -> int:
        """Steps averaged so far (0: the next update copies the weights)."""
        return int(self.averaged.n_averaged)

    def update(self, model: torch.nn.Module) -> None:
        """Fold `model`'s current weights into the average (the first call copies them)."""
        self.averaged.update_parameters(model)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The averaged weights and the update count (for the trainer state)."""
        return {k: v.detach().cpu() for k, v in self.averaged.state_dict().items()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore what `state_dict` returned."""
        self.averaged.load_state_dict(state)
