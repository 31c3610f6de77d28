"""One training iteration of the Trainer: the three passes, the loss, the Adam step.

docs/method.md, "Schedule":
1. first pass on (img1, img2, sem1, sem2), forward and backward flow; photometric loss
   (L1 + SSIM before `loss.stage1`, census after; range-map occlusion before, fw-bw after),
   the supervised and distillation terms when they are on;
2. from `ar.start`: the AR pass (training.augment) on the transformed sample, masked L1
   against the transformed first-pass flow;
3. from `sem_aug.start`: the semantic-augmentation pass (training.semantic_aug) with the
   occluder cache, then the batch's objects are pushed into the cache;
4. `training.losses.total_loss` of the terms that are on (`terms_at`): l = l_ph + w_sup
   l_sup + w_ar l_ar + w_aug l_aug; gradient norm clipped, Adam step.

`TrainerPasses` is a part of `training.trainer.Trainer` (it reads the model, optimiser,
caches and configs that `Trainer.__init__` builds); the order of the random draws here is
the order a resumed run continues from, so it does not change.
"""

from __future__ import annotations

import time
from contextlib import AbstractContextManager, nullcontext
from typing import Any

import torch

from semarflow_core.model import one_hot_labels
from training.augment import ar_transform, jitter_pair
from training.losses import (
    ActiveTerms,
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
from training.schedule import lr_at
from training.semantic_aug import semantic_augment

Frames = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]  # img1, img2, sem1, sem2


class TrainerPasses:
    """The network's passes of one iteration and the optimiser step (a Trainer part)."""

    # ------------------------------------------------------------------ network input
    def _one_hot(self, sem: torch.Tensor | None) -> torch.Tensor | None:
        """The network's semantic input: one-hot maps for models that take semantics (maps
        that are one-hot already, the AR pass's soft ones with `ar.label_warp:
        bilinear_onehot`, go in as they are)."""
        if not self.mcfg.uses_semantics or sem is None:
            return None
        return sem.float() if sem.dim() == 4 else one_hot_labels(sem)

    def _autocast(self) -> AbstractContextManager:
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

    # ---------------------------------------------------------------------- the step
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
        frames = (img1, img2, sem1, sem2)
        self.net.train()

        out, visible = self._first_pass(on, frames, batch, terms, logs)
        self._sync()
        times["time/first_pass"] = time.perf_counter() - t0
        logs["occ/visible"] = float(visible.mean())
        flow0 = out["flows_fw"][0].detach().float()
        self._vis = {"img1": img1[:1], "flow": flow0[:1], "occ": 1 - visible[:1]}

        background = None  # the semantic augmentation's frames when they are the jittered ones
        if on.ar:
            background = self._ar_pass(frames, flow0, visible, terms, logs, times)
        if on.aug:
            self._sem_pass(frames, flow0, visible, background, terms, logs, times)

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

    def _first_pass(self, on: ActiveTerms, frames: Frames, batch: dict[str, torch.Tensor],
                    terms: dict[str, torch.Tensor],
                    logs: dict[str, float]) -> tuple[dict[str, Any], torch.Tensor]:
        """Pass 1: forward and backward flow, the photometric, supervised and distillation
        terms that are on; returns the network's output and frame 1's visibility (the
        masks of passes 2 and 3)."""
        img1, img2, sem1, sem2 = frames
        out = self._forward(img1, img2, sem1, sem2, with_backward=on.needs_backward)
        visible = torch.ones_like(img1[:, :1])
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
        return out, visible

    def _ar_pass(self, frames: Frames, flow0: torch.Tensor, visible: torch.Tensor,
                 terms: dict[str, torch.Tensor], logs: dict[str, float],
                 times: dict[str, float]) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Pass 2: the transformed pair against the transformed first-pass flow; returns
        the jittered, unwarped frames when `sem_aug.background` is jittered, else None."""
        t1 = time.perf_counter()
        img1, img2, sem1, sem2 = frames
        tr = ar_transform(img1, img2, sem1, sem2, flow0, visible, self.ar_cfg, self.gen,
                          jitter_first=self._jittered_background)
        out2 = self._forward(tr["img1"], tr["img2"], tr["sem1"], tr["sem2"])
        terms["ar"] = ar_loss(out2["flows_fw"][0], tr["flow"], tr["valid"],
                              self.ar_cfg.flow_l1)
        background = None
        if self._jittered_background:
            background = (tr["jittered1"], tr["jittered2"])
        logs["loss/ar"] = float(terms["ar"].detach())
        logs["occ/ar_valid"] = float(tr["valid"].mean())
        self._vis["ar_img1"] = tr["img1"][:1]
        self._sync()
        times["time/ar_pass"] = time.perf_counter() - t1
        return background

    def _sem_pass(self, frames: Frames, flow0: torch.Tensor, visible: torch.Tensor,
                  background: tuple[torch.Tensor, torch.Tensor] | None,
                  terms: dict[str, torch.Tensor], logs: dict[str, float],
                  times: dict[str, float]) -> None:
        """Pass 3: cached objects pasted in (when the cache has any), then this batch's
        objects are cached."""
        t1 = time.perf_counter()
        img1, img2, sem1, sem2 = frames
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
