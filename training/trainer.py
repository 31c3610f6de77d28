"""The SemARFlow trainer: one run's model, optimiser, data streams and caches.

`Trainer` is put together from parts with one job each:

- this module: building the run (model, teacher, optimiser, augmentation, datasets) and the
  data stream of the current stage, and `run_training`, the entry point of `semarflow
  train`;
- `training.trainer_passes`: one iteration (docs/method.md, "Schedule"): the first pass,
  the AR pass, the semantic-augmentation pass, the loss and the Adam step;
- `training.trainer_loop`: the run loop, ``train.log`` / ``metrics.jsonl`` / TensorBoard,
  validation, the graceful stop;
- `training.trainer_state`: ``checkpoints/``: ``last.pt`` / ``best.pt`` in the project's
  checkpoint format (semarflow_core.checkpoint) and ``state_rank<r>.pt`` with the complete
  trainer state (model, optimiser, RNG states, iteration, occluder cache) that `--resume`
  continues from exactly.

The run directory also holds ``config.yaml`` (resolved).
"""

from __future__ import annotations

import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from semarflow_core.errors import InputError
from semarflow_core.model import build_model
from training import distributed as dist_utils
from training.augment import ARConfig
from training.config import save_config, section_kwargs
from training.datasets import build_dataset
from training.graceful_stop import ignore_in_worker
from training.losses import LossWeights, terms_at
from training.optimizer import build_adam
from training.run_setup import (
    freeze_all_but,
    load_init_weights,
    model_config,
    resolve_amp,
    resolve_device,
    stream_augment,
)
from training.schedule import lr_at
from training.semantic_aug import OccluderCache, SemAugConfig
from training.train_stream import CounterSampler, TrainView
from training.trainer_loop import TrainerLoop
from training.trainer_passes import TrainerPasses
from training.trainer_state import STATE_VERSION, TrainerState
from training.validation import build_val_set
from training.weight_average import WeightEMA

__all__ = ["STATE_VERSION", "Trainer", "run_training"]


class Trainer(TrainerPasses, TrainerLoop, TrainerState):
    """Owns model, optimiser, data streams, caches and logs of one run."""

    def __init__(self, cfg: dict[str, Any], run_dir: str | Path, resume: bool = False,
                 max_iters: int | None = None) -> None:
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.dist = dist_utils.init_from_env(cfg["run"]["device"])
        self.rank, self.world = self.dist.rank, self.dist.world_size
        self.is_main = self.rank == 0
        self.device = self.dist.device or resolve_device(cfg["run"]["device"])
        if cfg["run"]["threads"]:
            torch.set_num_threads(int(cfg["run"]["threads"]))
        if cfg["run"]["deterministic"]:
            torch.use_deterministic_algorithms(True, warn_only=True)
        # the schedule follows optim.iters; --max-iters only stops earlier (or later)
        self.schedule_iters = int(cfg["optim"]["iters"])
        self.total_iters = int(max_iters if max_iters is not None else self.schedule_iters)
        self.batch = int(cfg["optim"]["batch_size"])
        self.size = tuple(int(v) for v in cfg["data"]["size"])
        self.iteration = 0
        self.best: float | None = None
        self.last_val: dict[str, Any] = {}

        # the order of these steps is the order of the random draws a run starts with
        self._build_model(resume)
        self._build_augmentation()
        self._set_precision()
        self._build_data()
        self.ckpt_dir = self.run_dir / "checkpoints"
        if resume:
            self._load_state()
        if self.is_main:  # on resume too: --set overrides given then are kept for the next
            self.run_dir.mkdir(parents=True, exist_ok=True)
            save_config(cfg, self.run_dir / "config.yaml")
        self.writer = None
        if self.is_main and cfg["run"]["tensorboard"]:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=self.iteration)
        self._loader_stage = -1
        self._loader_iter = None

    # ------------------------------------------------------------------- construction
    def _build_model(self, resume: bool) -> None:
        """Seeded model (from model.init unless resuming), teacher, DDP wrapper, moving
        average, Adam and the augmentation's generator."""
        cfg = self.cfg
        seed = int(cfg["seed"])
        torch.manual_seed(seed)
        np.random.seed(seed % 2**32)
        random.seed(seed)
        self.mcfg = model_config(cfg)
        self.model = build_model(self.mcfg).to(self.device)
        if cfg["model"].get("init") and not resume:
            self._init_weights(Path(cfg["model"]["init"]))
        freeze_all_but(self.model, cfg["model"].get("train_only") or [])
        self.teacher = self._build_teacher() if float(cfg["loss"]["distill"]["weight"]) > 0 \
            else None
        self.net = dist_utils.wrap_model(self.model, self.dist)
        o = cfg["optim"]
        # the moving average of the weights that is validated and exported (weight_average.py)
        self.ema = WeightEMA(self.model, float(o["ema_decay"])) if o["ema_decay"] else None
        self.optimizer = build_adam(self.model, o, lr_at(0, o["lr"], self.schedule_iters))
        self.gen = torch.Generator(device=self.device)
        self.gen.manual_seed(seed * 1000 + self.rank + 1)

    def _build_augmentation(self) -> None:
        """The AR and semantic-augmentation settings, the occluder cache, loss weights."""
        cfg = self.cfg
        self.ar_cfg = ARConfig.from_dict(section_kwargs(cfg["ar"], ARConfig))
        self.aug_cfg = SemAugConfig.from_dict(section_kwargs(cfg["sem_aug"], SemAugConfig))
        self.cache = OccluderCache(self.aug_cfg.classes, self.aug_cfg.cache_size, self.device)
        # sem_aug.background: jittered (the release): the AR pass's jittered, unwarped frames
        self._jittered_background = self.aug_cfg.background == "jittered"
        self.loss_weights = LossWeights.from_config(cfg)

    def _set_precision(self) -> None:
        """run.amp: the autocast dtype and the fp16 grad scaler."""
        amp = resolve_amp(self.cfg["run"]["amp"], self.device)
        self.amp = amp
        if amp == "fp16" and self.device.type != "cuda":
            raise InputError("run.amp fp16 needs CUDA (use bf16 or none on CPU)")
        self.amp_dtype = {"none": None, "bf16": torch.bfloat16, "fp16": torch.float16}[amp]
        self.scaler = torch.amp.GradScaler("cuda", enabled=amp == "fp16")

    def _build_data(self) -> None:
        """The training set of every stage and (rank 0) the validation sets, built now so
        that a bad dataset fails at start."""
        cfg = self.cfg
        self.semantics = ("required" if self.mcfg.uses_semantics or cfg["sem_aug"]["enabled"]
                          else "optional")
        self.stages = sorted(cfg["data"]["stages"], key=lambda s: int(s.get("start", 0)))
        self.flow_gt = float(cfg["loss"]["supervised"]["weight"]) > 0
        self.train_sets = [build_dataset(s["dataset"], self.size, self.semantics,
                                         flow_gt=self.flow_gt) for s in self.stages]
        self.augment = stream_augment(cfg["data"], self.flow_gt)
        self.val_sets = []
        if self.is_main:
            for i, spec in enumerate(cfg["data"]["val"]):
                name = spec.get("name", f"val{i}")
                spec = {k: v for k, v in spec.items() if k != "name"}
                self.val_sets.append((name, build_val_set(spec, self.size)))

    def _init_weights(self, path: Path) -> None:
        """Start from the weights of a checkpoint of the same variant (fine-tuning, a new
        schedule); optimiser, schedule and caches start fresh."""
        from semarflow_core.checkpoint import load_checkpoint

        ckpt = load_checkpoint(path)
        load_init_weights(self.model, self.mcfg, ckpt, path)

    def _build_teacher(self) -> torch.nn.Module:
        """The frozen starting model of loss.distill: model.init's weights (on a resume too,
        so the teacher never moves), without gradients."""
        from semarflow_core.checkpoint import load_checkpoint

        init = self.cfg["model"].get("init")
        if not init:
            raise InputError("loss.distill needs model.init: the model it distils from")
        ckpt = load_checkpoint(Path(init))
        if ckpt.config != self.mcfg:
            raise InputError(f"{init}: model.init is a {ckpt.config} checkpoint, the config "
                             f"trains {self.mcfg}")
        teacher = build_model(self.mcfg).to(self.device)
        teacher.load_state_dict(ckpt.state_dict)
        teacher.requires_grad_(False)
        return teacher.eval()

    # --------------------------------------------------------------------- data stream
    def _stage_index(self, it: int) -> int:
        """The data stage iteration `it` trains on (the last one started)."""
        idx = 0
        for i, s in enumerate(self.stages):
            if it >= int(s.get("start", 0)):
                idx = i
        return idx

    def _next_batch(self) -> dict[str, torch.Tensor]:
        """The next batch of the current stage's stream; a new stage starts a new loader
        at the stage's sample counter (training.train_stream)."""
        st = self._stage_index(self.iteration)
        if st != self._loader_stage:
            self._loader_stage = st
            start = self.iteration - int(self.stages[st].get("start", 0))
            view = TrainView(self.train_sets[st], seed=int(self.cfg["seed"]) * 7919 + st,
                             augment=self.augment)
            workers = int(self.cfg["data"]["workers"])
            loader = DataLoader(
                view, batch_size=self.batch,
                sampler=CounterSampler(start, self.batch, self.rank, self.world),
                num_workers=workers, pin_memory=self.device.type == "cuda",
                persistent_workers=False, prefetch_factor=2 if workers else None,
                worker_init_fn=ignore_in_worker if workers else None,
                generator=torch.Generator().manual_seed(0))
            self._loader_iter = iter(loader)
        return next(self._loader_iter)

    def stage_of(self, it: int) -> int:
        """0 before stage 1, 1 from stage 1 (census + AR), 2 from semantic augmentation."""
        return terms_at(self.cfg, it).stage


def _check_run_dir(path: Path) -> None:
    if not (path / "config.yaml").is_file():
        raise InputError(f"{path}: not a run directory (config.yaml expected)")


def run_training(config: dict[str, Any] | None, out: str | Path | None = None,
                 resume: str | Path | None = None, max_iters: int | None = None,
                 overrides: list[str] | None = None, force: bool = False) -> dict[str, Any]:
    """Entry point of `semarflow train` (and of torchrun workers). A new run never writes
    into an earlier one (`training.run_dir.claim_new_run_dir`; `force` moves it aside)."""
    from training.config import load_config
    from training.run_dir import lock_run_dir

    if resume is not None:
        run_dir = Path(resume)
        _check_run_dir(run_dir)
        cfg = load_config(run_dir / "config.yaml", overrides)
    else:
        if config is None:
            raise InputError("a config is required")
        cfg = config
        stamp = time.strftime("%Y%m%d-%H%M%S")
        run_dir = Path(out) if out else Path("runs") / f"{cfg['name']}-{stamp}"
    with lock_run_dir(run_dir):  # one process trains in a run at a time (run_dir.py)
        return _train_locked(cfg, run_dir, resume, max_iters, overrides, force)


def _train_locked(cfg: dict[str, Any], run_dir: Path, resume: str | Path | None,
                  max_iters: int | None, overrides: list[str] | None,
                  force: bool) -> dict[str, Any]:
    from training.run_dir import claim_new_run_dir

    if resume is None:
        claim_new_run_dir(run_dir, force)
    trainer = Trainer(cfg, run_dir, resume=resume is not None, max_iters=max_iters)
    if resume is not None and overrides and trainer.is_main:
        # a resumed run's config can change (e.g. its training data): say where, in its log
        with open(run_dir / "train.log", "a") as fh:
            fh.write(f"# resumed at iteration {trainer.iteration} with --set "
                     f"{' --set '.join(overrides)}\n")
    try:
        result = trainer.train()
    finally:
        dist_utils.cleanup()
    return {"run_dir": str(run_dir), "iteration": trainer.iteration, "validation": result}
