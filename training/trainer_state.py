"""The Trainer's checkpoints: model files for users, the complete state for `--resume`.

``checkpoints/last.pt`` / ``best.pt`` (and ``iter_NNNNNNN.pt`` with `run.keep_every`) are
in the project's checkpoint format (semarflow_core.checkpoint) and hold the exported
weights (the moving average when `optim.ema_decay` is on). ``state_rank<r>.pt`` holds the
complete trainer state of rank r (model, average, optimiser, grad scaler, RNG states,
iteration, best metric, occluder cache) that `--resume` continues from exactly; a
committed snapshot (training.run_snapshot) is a partial state with the weights only.

`TrainerState` is a part of `training.trainer.Trainer`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from semarflow_core.checkpoint import safe_torch_load, save_checkpoint
from semarflow_core.errors import CheckpointError
from semarflow_core.fileutil import atomic_write
from training.rng_state import capture_rng, reseed, restore_rng

STATE_VERSION = 1


class TrainerState:
    """Saving and loading the run's checkpoints and trainer state (a Trainer part)."""

    @property
    def exported_model(self) -> torch.nn.Module:
        """The weights validated and written to last.pt / best.pt: the moving average
        when optim.ema_decay is on, else the trained weights themselves."""
        return self.ema.module if self.ema is not None else self.model

    def _metadata(self) -> dict[str, Any]:
        """The metadata of a model checkpoint: where the run stands and what it measured."""
        meta = {"iteration": self.iteration, "stage": self.stage_of(self.iteration),
                "config_name": self.cfg["name"], "image_size": list(self.size),
                # the network size the run validates at: FlowEstimator's default for it
                "input_size": list(self.size),
                "validation": self.last_val, "trainer": "semarflow train"}
        if self.ema is not None:
            meta["weights"] = {"ema_decay": self.ema.decay, "ema_updates": self.ema.updates}
        return meta

    def _save_model(self, path: Path, extra: dict[str, Any] | None = None) -> None:
        meta = self._metadata()
        meta.update(extra or {})
        save_checkpoint(path, self.mcfg, self.exported_model.state_dict(), meta)

    def state_dict(self) -> dict[str, Any]:
        """The complete trainer state of this rank (what `_load_state` restores)."""
        return {
            "version": STATE_VERSION,
            "iteration": self.iteration,
            "world_size": self.world,
            "rank": self.rank,
            "best": self.best,
            "model": {k: v.detach().cpu() for k, v in self.model.state_dict().items()},
            **({"ema": self.ema.state_dict()} if self.ema is not None else {}),
            "optimizer": self.optimizer.state_dict(),
            "scaler": self.scaler.state_dict(),
            "rng": capture_rng(self.gen),
            "cache": self.cache.state_dict(),
            "model_config": self.mcfg.to_dict(),
        }

    def save(self) -> None:
        """Trainer state (every rank) + model checkpoint (rank 0), all atomic."""
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        state = self.state_dict()
        with atomic_write(self.ckpt_dir / f"state_rank{self.rank}.pt") as tmp:
            torch.save(state, tmp)
        if self.is_main:
            self._save_model(self.ckpt_dir / "last.pt")
            keep = int(self.cfg["run"]["keep_every"])
            if keep and self.iteration % keep == 0:
                self._save_model(self.ckpt_dir / f"iter_{self.iteration:07d}.pt")

    def _load_state(self) -> None:
        """Continue from ``state_rank<r>.pt``: refused (CheckpointError) for a missing or
        foreign file, another world size or another model config."""
        st = self._read_state(self.ckpt_dir / f"state_rank{self.rank}.pt")
        self.model.load_state_dict({k: v.float() for k, v in st["model"].items()})
        self.iteration = int(st["iteration"])
        self.best = st["best"]
        if self.ema is not None and "ema" in st:
            self.ema.load_state_dict(st["ema"])
        # else (a run that had no average, or a weights-only snapshot): the average starts
        # from the weights just loaded, at the next step
        if st.get("partial"):  # a committed snapshot (training.run_snapshot): weights only;
            # Adam's moments and the occluder cache start empty and refill within iterations
            reseed(int(self.cfg["seed"]) * 1_000_003 + self.iteration, self.gen, self.rank)
            return
        self.optimizer.load_state_dict(st["optimizer"])
        self.scaler.load_state_dict(st["scaler"])
        self.cache.load_state_dict(st["cache"])
        restore_rng(st["rng"], self.gen)

    def _read_state(self, path: Path) -> dict[str, Any]:
        """The trainer state at `path`, checked to belong to this run."""
        if not path.is_file():
            raise CheckpointError(f"{path}: missing (trainer state to resume from expected)")
        try:
            st = safe_torch_load(path)
        except CheckpointError as exc:
            raise CheckpointError(f"cannot load trainer state: {exc}") from None
        if not isinstance(st, dict):
            raise CheckpointError(f"{path}: cannot load trainer state: not a trainer state "
                                  f"(a {type(st).__name__})")
        if st.get("version") != STATE_VERSION or st.get("world_size") != self.world:
            raise CheckpointError(f"{path}: saved with world size {st.get('world_size')}, "
                                  f"resuming with {self.world} (or wrong version)")
        if st["model_config"] != self.mcfg.to_dict():
            raise CheckpointError(f"{path}: model config {st['model_config']} differs from "
                                  f"the run's {self.mcfg.to_dict()}")
        return st
