"""The SemARFlow trainer: schedule, three passes, checkpoints, exact resume, validation, DDP.

One iteration (docs/method.md, "Schedule"):
1. first pass on (img1, img2, sem1, sem2), forward and backward flow; photometric loss
   (L1 + SSIM before `loss.stage1`, census after; range-map occlusion before, fw-bw after);
2. from `ar.start`: the AR pass (training.augment) on the transformed sample, masked L1
   against the transformed first-pass flow;
3. from `sem_aug.start`: the semantic-augmentation pass (training.semantic_aug) with the
   occluder cache, then the batch's objects are pushed into the cache;
4. `training.losses.total_loss` of the terms that are on (`terms_at`): l = l_ph + w_sup
   l_sup + w_ar l_ar + w_aug l_aug; gradient norm clipped, Adam step.

The run directory holds ``config.yaml`` (resolved), ``train.log``, ``metrics.jsonl``,
TensorBoard events (``tb/``) and ``checkpoints/``: ``last.pt`` / ``best.pt`` in the
project's checkpoint format (semarflow_core.checkpoint) and ``state_rank<r>.pt`` with the
complete trainer state (model, optimiser, RNG states, iteration, occluder cache) that
`--resume` continues from exactly.
"""

from __future__ import annotations

import json
import math
import random
import signal
import sys
import time
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from semarflow_core.checkpoint import save_checkpoint
from semarflow_core.errors import CheckpointError, InputError, TrainingError
from semarflow_core.fileutil import atomic_write
from semarflow_core.model import build_model, one_hot_labels
from training import distributed as dist_utils
from training.augment import ARConfig, ar_transform, jitter_pair
from training.config import save_config, section_kwargs
from training.datasets import build_dataset
from training.graceful_stop import StopRequests, ignore_in_worker
from training.losses import (
    LossWeights,
    PhotometricConfig,
    ar_loss,
    distill_loss,
    photometric_loss,
    supervised_flow_loss,
    terms_at,
    total_loss,
    visibility,
)
from training.optimizer import build_adam, resets_at
from training.rng_state import capture_rng, reseed, restore_rng
from training.run_setup import (
    freeze_all_but,
    load_init_weights,
    model_config,
    resolve_amp,
    resolve_device,
    stream_augment,
)
from training.schedule import lr_at
from training.semantic_aug import OccluderCache, SemAugConfig, semantic_augment
from training.train_stream import CounterSampler, TrainView
from training.validation import build_val_set, evaluate_sets
from training.weight_average import WeightEMA

STATE_VERSION = 1


# -------------------------------------------------------------------------- the trainer
class Trainer:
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
        self.ar_cfg = ARConfig.from_dict(section_kwargs(cfg["ar"], ARConfig))
        self.aug_cfg = SemAugConfig.from_dict(section_kwargs(cfg["sem_aug"], SemAugConfig))
        self.cache = OccluderCache(self.aug_cfg.classes, self.aug_cfg.cache_size, self.device)
        # sem_aug.background: jittered (the release): the AR pass's jittered, unwarped frames
        self._jittered_background = self.aug_cfg.background == "jittered"
        self.loss_weights = LossWeights.from_config(cfg)
        amp = resolve_amp(cfg["run"]["amp"], self.device)
        self.amp = amp
        if amp == "fp16" and self.device.type != "cuda":
            raise InputError("run.amp fp16 needs CUDA (use bf16 or none on CPU)")
        self.amp_dtype = {"none": None, "bf16": torch.bfloat16, "fp16": torch.float16}[amp]
        self.scaler = torch.amp.GradScaler("cuda", enabled=amp == "fp16")

        self.semantics = ("required" if self.mcfg.uses_semantics or cfg["sem_aug"]["enabled"]
                          else "optional")
        self.stages = sorted(cfg["data"]["stages"], key=lambda s: int(s.get("start", 0)))
        # built now: a bad dataset fails at start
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
        idx = 0
        for i, s in enumerate(self.stages):
            if it >= int(s.get("start", 0)):
                idx = i
        return idx

    def _next_batch(self) -> dict[str, torch.Tensor]:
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

    # ------------------------------------------------------------------------ one step
    def _one_hot(self, sem: torch.Tensor | None) -> torch.Tensor | None:
        """The network's semantic input: one-hot maps for models that take semantics (maps
        that are one-hot already, the AR pass's soft ones with `ar.label_warp:
        bilinear_onehot`, go in as they are)."""
        if not self.mcfg.uses_semantics or sem is None:
            return None
        return sem.float() if sem.dim() == 4 else one_hot_labels(sem)

    def _autocast(self):
        if self.amp_dtype is None:
            return nullcontext()
        return torch.autocast(self.device.type, dtype=self.amp_dtype)

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def _forward(self, img1: torch.Tensor, img2: torch.Tensor, sem1: torch.Tensor | None,
                 sem2: torch.Tensor | None, with_backward: bool = False) -> dict[str, Any]:
        with self._autocast():
            return self.net(img1, img2, self._one_hot(sem1), self._one_hot(sem2),
                            with_backward=with_backward)

    def step(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One iteration of docs/method.md, "Schedule": the first pass, the AR pass, the
        semantic-augmentation pass, `total_loss` of the terms that are on, an Adam step.
        Returns the loss terms, diagnostics and per-pass timings."""
        on = terms_at(self.cfg, self.iteration)
        terms: dict[str, torch.Tensor] = {}
        logs: dict[str, float] = {}
        times: dict[str, float] = {}
        t0 = time.perf_counter()
        img1 = batch["img1"].to(self.device, non_blocking=True).float() / 255.0
        img2 = batch["img2"].to(self.device, non_blocking=True).float() / 255.0
        sem1 = batch["sem1"].to(self.device, non_blocking=True)
        sem2 = batch["sem2"].to(self.device, non_blocking=True)
        self.net.train()

        # 1. first pass: forward and backward flow, the photometric (and supervised) term
        out = self._forward(img1, img2, sem1, sem2, with_backward=on.needs_backward)
        visible = torch.ones_like(img1[:, :1])  # frame 1's visibility, masks of passes 2, 3
        if on.photometric:
            photo_cfg = PhotometricConfig.from_loss_section(self.cfg["loss"], on.stage1)
            terms["photometric"], parts = photometric_loss(
                img1, img2, out["flows_fw"], out["flows_bw"], photo_cfg, occlusion=on.occlusion)
            visible = parts["visible1"]
            logs.update({"loss/photo": float(parts["photo"]),
                         "loss/smooth": float(parts["smooth"])})
        elif on.needs_backward:
            visible = visibility(out["flows_fw"][0].float(), out["flows_bw"][0].float(),
                                 on.occlusion)
        if on.supervised:
            terms["supervised"] = self._supervised_term(out["flows_fw"], batch, logs)
        if on.distill:
            with torch.no_grad(), self._autocast():
                taught = self.teacher(img1, img2, self._one_hot(sem1), self._one_hot(sem2),
                                      finest_only=True)
            terms["distill"] = distill_loss(out["flows_fw"][0], taught["flows_fw"][0].float(),
                                            visible, self.cfg["loss"]["distill"]["region"])
            logs["loss/distill"] = float(terms["distill"].detach())
        self._sync()
        times["time/first_pass"] = time.perf_counter() - t0
        logs["occ/visible"] = float(visible.mean())
        flow0 = out["flows_fw"][0].detach().float()
        self._vis = {"img1": img1[:1], "flow": flow0[:1], "occ": 1 - visible[:1]}

        # 2. AR pass: the transformed pair against the transformed first-pass flow
        background = None  # the semantic augmentation's frames when they are the jittered ones
        if on.ar:
            t1 = time.perf_counter()
            tr = ar_transform(img1, img2, sem1, sem2, flow0, visible, self.ar_cfg, self.gen,
                              jitter_first=self._jittered_background)
            out2 = self._forward(tr["img1"], tr["img2"], tr["sem1"], tr["sem2"])
            terms["ar"] = ar_loss(out2["flows_fw"][0], tr["flow"], tr["valid"],
                                  self.ar_cfg.flow_l1)
            if self._jittered_background:
                background = (tr["jittered1"], tr["jittered2"])
            logs["loss/ar"] = float(terms["ar"].detach())
            logs["occ/ar_valid"] = float(tr["valid"].mean())
            self._vis["ar_img1"] = tr["img1"][:1]
            self._sync()
            times["time/ar_pass"] = time.perf_counter() - t1

        # 3. semantic augmentation: cached objects pasted in, then this batch's are cached
        if on.aug:
            t1 = time.perf_counter()
            if self._jittered_background and background is None:
                background = jitter_pair(img1, img2, self.ar_cfg, self.gen)
            bg1, bg2 = background or (img1, img2)
            aug = semantic_augment(bg1, bg2, sem1, sem2, flow0, visible, self.cache,
                                   self.aug_cfg, self.gen)
            if aug is not None:
                out3 = self._forward(aug["img1"], aug["img2"], aug["sem1"], aug["sem2"])
                terms["aug"] = ar_loss(out3["flows_fw"][0], aug["flow"], aug["valid"],
                                       self.ar_cfg.flow_l1)
                logs["loss/aug"] = float(terms["aug"].detach())
                self._vis["aug_img1"] = aug["img1"][:1]
            self.cache.add_batch(bg1, sem1, flow0, self.aug_cfg, self.gen)
            for cls in self.cache.classes:
                logs[f"cache/{cls}"] = float(self.cache.size(cls))
            self._sync()
            times["time/sem_pass"] = time.perf_counter() - t1

        loss = total_loss(terms, self.loss_weights, img1.new_zeros(()))
        t1 = time.perf_counter()
        lr, grad_norm = self._optimise(loss)
        if self.ema is not None:
            self.ema.update(self.model)
        times["time/backward"] = time.perf_counter() - t1
        logs.update({"loss/total": float(loss.detach()), "lr": lr, "grad_norm": grad_norm,
                     "stage": float(on.stage)})
        logs.update(times)
        return logs

    def _supervised_term(self, flows: list[torch.Tensor], batch: dict[str, torch.Tensor],
                         logs: dict[str, float]) -> torch.Tensor:
        """The supervised multi-scale EPE against the batch's ground truth (docs/method.md,
        "Additions of this project"); logs it and the training EPE of output 0."""
        gt = batch["flow"].to(self.device, non_blocking=True)
        valid = batch["valid"].to(self.device, non_blocking=True)[:, None].float()
        sup = self.cfg["loss"]["supervised"]
        term = supervised_flow_loss(flows, gt, valid, sup["level_weights"], sup["norm"])
        logs["loss/supervised"] = float(term.detach())
        with torch.no_grad():
            err = (flows[0].float() - gt).pow(2).sum(1, keepdim=True).sqrt()
            logs["train/epe"] = float((err * valid).sum() / valid.sum().clamp_min(1))
        return term

    def _optimise(self, loss: torch.Tensor) -> tuple[float, float]:
        """Backward, gradient norm clipped at optim.grad_clip, Adam step at the schedule's
        learning rate; returns (learning rate, gradient norm before clipping)."""
        optim = self.cfg["optim"]
        lr = lr_at(self.iteration, optim["lr"], self.schedule_iters)
        if resets_at(optim, [int(st.get("start", 0)) for st in self.stages], self.iteration):
            self.optimizer = build_adam(self.model, optim, lr)  # the release: fresh moments
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        self.scaler.unscale_(self.optimizer)
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(),
                                                   float(optim["grad_clip"]))
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self._sync()
        return lr, float(grad_norm)

    def stage_of(self, it: int) -> int:
        """0 before stage 1, 1 from stage 1 (census + AR), 2 from semantic augmentation."""
        return terms_at(self.cfg, it).stage

    # ------------------------------------------------------------------------ training
    def train(self) -> dict[str, Any]:
        """Run until `total_iters`; returns the last validation metrics."""
        r = self.cfg["run"]
        bar = None
        if self.is_main and r["progress"]:
            from tqdm import tqdm

            bar = tqdm(total=self.total_iters, initial=self.iteration, dynamic_ncols=True,
                       desc=self.cfg["name"])
        log_fh = open(self.run_dir / "train.log", "a") if self.is_main else None  # noqa: SIM115
        try:
            if log_fh:
                log_fh.write(f"# start at iteration {self.iteration} / {self.total_iters}, "
                             f"world {self.world}, device {self.device}, "
                             f"model {self.mcfg.name}\n")
            if self.iteration == 0 and r["val_at_start"]:  # the starting weights, as step 0
                self._validate_and_track(0)
            with StopRequests() as stop:
                self._train_until_done_or_stopped(stop, log_fh, bar)
        finally:
            if bar:
                bar.close()
            if log_fh:
                log_fh.close()
            if self.writer:
                self.writer.flush()
        return self.last_val

    def _train_until_done_or_stopped(self, stop: StopRequests, log_fh, bar) -> None:
        """The iterations; on SIGINT / SIGTERM (training.graceful_stop) the state of the
        last finished iteration is saved, then the signal is delivered again."""
        r = self.cfg["run"]
        saved_at = self.iteration
        while self.iteration < self.total_iters:
            if self._stopped(stop, saved_at, log_fh):
                return
            t0 = time.perf_counter()
            batch = self._next_batch()
            t_data = time.perf_counter() - t0
            logs = self.step(batch)
            logs["time/data"] = t_data
            logs["time/iteration"] = time.perf_counter() - t0
            self.iteration += 1
            it = self.iteration
            if not all(math.isfinite(v) for v in logs.values()):
                raise TrainingError(f"non-finite loss at iteration {it}: {logs}")
            if self.is_main:
                self._log(logs, it, log_fh, bar)
            if it % int(r["val_every"]) == 0 or it == self.total_iters:
                self._validate_and_track(it)
            if it % int(r["ckpt_every"]) == 0 or it == self.total_iters:
                self.save()
                saved_at = it
        self._stopped(stop, saved_at, log_fh)  # a signal during the last iteration

    def _stopped(self, stop: StopRequests, saved_at: int, log_fh) -> bool:
        """True if a rank was asked to stop: then the state is saved (unless it just was)
        and the signal delivered again, which normally ends the process right here."""
        signum = dist_utils.agreed_signal(stop.requested(), self.dist)
        if signum is None:
            return False
        if self.iteration != saved_at:
            self.save()
        self._note_stop(signum, log_fh)
        stop.reraise(signum)
        return True  # a handler that returned: training ends here all the same

    def _note_stop(self, signum: int, log_fh) -> None:
        """Say where a stopped run stands and how to continue it (log and stderr)."""
        if not self.is_main:
            return
        line = (f"{signal.Signals(signum).name}: stopped after iteration {self.iteration} of "
                f"{self.total_iters}, state saved; continue with `semarflow train --resume "
                f"{self.run_dir}`")
        if log_fh:
            log_fh.write(f"# {line}\n")
            log_fh.flush()
        print(line, file=sys.stderr, flush=True)

    def _log(self, logs: dict[str, float], it: int, log_fh, bar) -> None:
        r = self.cfg["run"]
        if bar:
            bar.update(1)
            bar.set_postfix(loss=f"{logs['loss/total']:.4f}", stage=int(logs["stage"]),
                            refresh=False)
        if it % int(r["log_every"]) == 0 or it == self.total_iters:
            rec = {"iteration": it, **{k: round(v, 8) for k, v in logs.items()}}
            with open(self.run_dir / "metrics.jsonl", "a") as fh:
                fh.write(json.dumps(rec) + "\n")
            if log_fh:
                txt = " ".join(f"{k}={v:.5g}" for k, v in logs.items() if not k.startswith("time"))
                log_fh.write(f"it {it} {txt} t={logs['time/iteration']:.3f}s\n")
                log_fh.flush()
            if self.writer:
                for k, v in logs.items():
                    self.writer.add_scalar(k, v, it)
        if self.writer and int(r["image_every"]) and it % int(r["image_every"]) == 0:
            self._log_images(it)

    def _log_images(self, it: int) -> None:
        from semarflow_core.flow_viz import flow_to_color

        v = self._vis
        self.writer.add_image("sample/img1", v["img1"][0].clamp(0, 1), it)
        color = flow_to_color(v["flow"][0].permute(1, 2, 0).cpu().numpy())
        self.writer.add_image("sample/flow", color, it, dataformats="HWC")
        self.writer.add_image("sample/occlusion", v["occ"][0], it)
        for key in ("ar_img1", "aug_img1"):
            if key in v:
                self.writer.add_image(f"augmented/{key}", v[key][0].clamp(0, 1), it)

    # ---------------------------------------------------------------------- validation
    def validate(self) -> dict[str, Any]:
        """Metrics (semarflow_core.metrics) on every validation set; keys 'name/metric'."""
        r = self.cfg["run"]
        return evaluate_sets(self.exported_model, self.val_sets, self.device, self._autocast,
                             self._one_hot, int(r["val_max_pairs"]), r["val_resize"],
                             r["val_empty_occ"])

    def _validate_and_track(self, it: int) -> None:
        if not self.is_main or not self.val_sets:
            return
        t0 = time.perf_counter()
        res = self.validate()
        self.last_val = res
        with open(self.run_dir / "metrics.jsonl", "a") as fh:
            fh.write(json.dumps({"iteration": it, "validation": res}) + "\n")
        if self.writer:
            for k, v in res.items():
                self.writer.add_scalar(f"val/{k}", v, it)
            self.writer.add_scalar("time/validation", time.perf_counter() - t0, it)
        key = f"{self.val_sets[0][0]}/{self.cfg['run']['best_metric']}"
        if key in res and (self.best is None or res[key] < self.best):
            self.best = res[key]
            self._save_model(self.ckpt_dir / "best.pt", {"best": {key: res[key]}})

    # --------------------------------------------------------------------- checkpoints
    @property
    def exported_model(self) -> torch.nn.Module:
        """The weights validated and written to last.pt / best.pt: the moving average
        when optim.ema_decay is on, else the trained weights themselves."""
        return self.ema.module if self.ema is not None else self.model

    def _metadata(self) -> dict[str, Any]:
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
        path = self.ckpt_dir / f"state_rank{self.rank}.pt"
        if not path.is_file():
            raise CheckpointError(f"{path}: missing (trainer state to resume from expected)")
        from semarflow_core.checkpoint import safe_torch_load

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
