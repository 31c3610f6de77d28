"""A training stretch of the long run on the device, with the trainer's own step.

From the committed snapshot (``snapshots/long_run``, restored with
`training.run_snapshot.restore_snapshot` into a scratch run directory) the long run's
recipe continues with `training.trainer.Trainer.step` (all three passes, the losses,
the moving average), on CUDA with bf16 autocast and a larger batch B:

- the data stream is the long run's own (`TrainView`, same seed): step s takes sample
  counters ``c0 + s B ... c0 + (s + 1) B - 1`` with ``c0 = iteration x b`` (b = the
  run's batch, 2), rendered by the generator in DataLoader worker processes;
- the iteration counter advances by B / b per step, so the OneCycle schedule and the
  counter stay in the run's units: when the long run resumes from the returned snapshot
  at batch b it continues with the samples after the ones trained here;
- learning rate: the schedule's value times sqrt(B / b) (Adam's square-root rule for a
  larger batch), ramped in linearly over the first `warmup_steps` steps since Adam's
  moments start empty on a snapshot;
- the moving average keeps its window in samples: decay d^(B / b) per step.

Every `save_every_s` seconds the state goes to the output folder: the snapshot folder
(restore it as a run, or resume from it), an fp16 checkpoint in our format (score it),
and the run's metrics.jsonl / train.log inside the snapshot.
"""

from __future__ import annotations

import copy
import json
import math
import os
import statistics
import time
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from .outputs import CHECKPOINT, SNAPSHOT_DIR, OutDir, log

BYTES_PER_PIXEL = 17  # a training sample: 2 RGB frames, 2 label maps, flow fp32, valid

#: Data workers start from a fresh interpreter: a worker forked after torch started its
#: thread pools can wait forever on a lock one of those threads held.
WORKER_START = "spawn"


class CountersFrom(Sampler):
    """Sample counters start, start + 1, ... (the training stream is a function of them)."""

    def __init__(self, start: int) -> None:
        self.start = int(start)

    def __iter__(self):
        n = self.start
        while True:
            yield n
            n += 1

    def __len__(self) -> int:  # pragma: no cover - infinite
        return 2**62


class MemorySet(Dataset):
    """A validation set rendered once (in worker processes) and kept in memory."""

    def __init__(self, base: Dataset, workers: int) -> None:
        loader = DataLoader(base, batch_size=None, num_workers=workers, collate_fn=_as_is,
                            worker_init_fn=_quiet_worker if workers else None,
                            multiprocessing_context=WORKER_START if workers else None)
        self.items = list(loader)
        self.has_semantics = getattr(base, "has_semantics", True)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        return self.items[idx]


def _as_is(item: Any) -> Any:
    """No conversion: validation items keep their numpy ground truth."""
    return item


def _quiet_worker(_: int) -> None:
    """Render workers: lower priority than the process feeding the GPU; ignore SIGINT /
    SIGTERM like the trainer's workers (the main process decides when to stop)."""
    from training.graceful_stop import ignore_in_worker

    ignore_in_worker(_)
    os.nice(10)
    import cv2

    cv2.setNumThreads(1)  # one thread per worker: the workers themselves are the parallelism


def scaled_lr(phases: list[dict[str, Any]], factor: float) -> list[dict[str, Any]]:
    """The schedule's phases with every learning rate times `factor` (lr_at is linear in
    `lr` / `max_lr`, so lr_at(it, scaled) = factor x lr_at(it, phases))."""
    out = copy.deepcopy(phases)
    for ph in out:
        for key in ("lr", "max_lr"):
            if key in ph:
                ph[key] = float(ph[key]) * factor
    return out


def lr_factor(batch: int, base_batch: int, rule: str) -> float:
    if rule == "sqrt":
        return math.sqrt(batch / base_batch)
    if rule == "linear":
        return batch / base_batch
    return 1.0


def stretch_config(cfg: dict[str, Any], opts: dict[str, Any], per_step: int) -> dict[str, Any]:
    """The run's config as the device trains it (the returned snapshot keeps the original)."""
    cfg = copy.deepcopy(cfg)
    run = cfg["run"]
    run.update(device=opts["device"], amp=opts["amp"], tensorboard=False, progress=False,
               keep_every=0, threads=opts["threads"])
    cfg["optim"]["batch_size"] = int(opts["batch"])
    if cfg["optim"].get("ema_decay"):
        cfg["optim"]["ema_decay"] = float(cfg["optim"]["ema_decay"]) ** per_step
    data = cfg["data"]
    data["workers"] = int(opts["workers"])
    if opts.get("size"):
        data["size"] = list(opts["size"])
    if opts.get("crop"):
        data["crop"] = list(opts["crop"])
    for st in data["stages"]:
        st["dataset"]["cache_dir"] = None  # render; never write into a cache here
    vals = [v for v in data["val"] if v.get("type") == "synthetic"][:1]
    for v in vals:
        v.update(cache_dir=None, num_pairs=int(opts["val_pairs"]))
    data["val"] = vals
    return cfg


class Stretch:
    """The long run continued on this machine until told to stop."""

    def __init__(self, snapshot: Path, work: Path, out: OutDir, opts: dict[str, Any]) -> None:
        from training.config import load_config
        from training.run_snapshot import restore_snapshot
        from training.trainer import Trainer

        self.out, self.opts = out, opts
        self.run_dir = work / "run"
        restore_snapshot(snapshot, self.run_dir)
        original = (self.run_dir / "config.yaml").read_text()
        cfg = load_config(self.run_dir / "config.yaml")
        self.base_batch = int(cfg["optim"]["batch_size"])
        if opts["batch"] % self.base_batch:
            raise ValueError(f"--batch must be a multiple of the run's batch {self.base_batch}")
        self.per_step = opts["batch"] // self.base_batch
        self.trainer = Trainer(stretch_config(cfg, opts, self.per_step), self.run_dir,
                               resume=True)
        (self.run_dir / "config.yaml").write_text(original)  # the run's own, unchanged
        tr = self.trainer
        self.start_iteration = tr.iteration
        self.base_lr = copy.deepcopy(tr.cfg["optim"]["lr"])
        self.factor = lr_factor(opts["batch"], self.base_batch, opts["lr_rule"])
        self.steps, self.step_times, self.data_times = 0, [], []
        self.consistent = True  # False after a step that failed part-way: never saved
        self.losses: list[tuple[int, float]] = []
        self.validation: list[dict[str, Any]] = []
        if tr.ema is not None and tr.ema.updates == 0:
            # a snapshot carries the run's moving average as the weights: the average
            # starts from them now (not from the first step), so the first validation
            # scores the snapshot itself
            tr.ema.update(tr.model)
        t0 = time.perf_counter()
        tr.val_sets = [(name, MemorySet(ds, opts["workers"])) for name, ds in tr.val_sets]
        self.val_render_s = time.perf_counter() - t0
        self.loader = iter(stream_loader(tr, opts["batch"], self.base_batch, opts["workers"],
                                         opts["prefetch"]))
        self.note(f"# device_run: resumed at iteration {tr.iteration} on {tr.device}, batch "
                   f"{opts['batch']} ({self.per_step} iterations of batch {self.base_batch} "
                   f"per step), lr x{self.factor:.3f} ({opts['lr_rule']}) with a "
                   f"{opts['warmup_steps']}-step ramp, amp {tr.amp}, ema_decay "
                   f"{tr.cfg['optim']['ema_decay']:.4g} per step")

    def note(self, line: str) -> None:
        with open(self.run_dir / "train.log", "a") as fh:
            fh.write(line + "\n")

    # ------------------------------------------------------------------------ training
    def step(self) -> dict[str, float]:
        """One step of batch B; logs it to metrics.jsonl and train.log like the trainer."""
        tr = self.trainer
        ramp = min(1.0, (self.steps + 1) / max(1, self.opts["warmup_steps"]))
        tr.cfg["optim"]["lr"] = scaled_lr(self.base_lr, self.factor * ramp)
        t0 = time.perf_counter()
        batch = next(self.loader)  # a failure here leaves the trainer as it was
        t_data = time.perf_counter() - t0
        self.consistent = False  # until the step has finished with finite values
        logs = tr.step(batch)
        logs["time/data"] = t_data
        logs["time/iteration"] = time.perf_counter() - t0
        if not all(math.isfinite(v) for v in logs.values()):
            raise FloatingPointError(f"non-finite loss at iteration {tr.iteration}: {logs}")
        tr.iteration += self.per_step
        self.steps += 1
        self.consistent = True
        self.step_times.append(logs["time/iteration"])
        self.data_times.append(t_data)
        self.losses.append((tr.iteration, logs["loss/total"]))
        rec = {"iteration": tr.iteration, **{k: round(v, 8) for k, v in logs.items()},
               "batch": self.opts["batch"]}
        with open(self.run_dir / "metrics.jsonl", "a") as fh:
            fh.write(json.dumps(rec) + "\n")
        txt = " ".join(f"{k}={v:.5g}" for k, v in logs.items() if not k.startswith("time"))
        self.note(f"it {tr.iteration} {txt} t={logs['time/iteration']:.3f}s")
        return logs

    def validate(self) -> dict[str, float]:
        """The moving average on the in-memory synth-val pairs (trainer.validate)."""
        tr = self.trainer
        t0 = time.perf_counter()
        res = tr.validate()
        tr.last_val = res
        rec = {"iteration": tr.iteration, "validation": res}
        with open(self.run_dir / "metrics.jsonl", "a") as fh:
            fh.write(json.dumps(rec) + "\n")
        self.validation.append({**rec, "seconds": time.perf_counter() - t0})
        log(f"validation at {tr.iteration}: " + ", ".join(
            f"{k}={v:.3f}" for k, v in res.items() if k.endswith(("EPE_all", "Fl_all"))))
        return res

    def save(self) -> float:
        """Trainer state, the snapshot folder and the fp16 checkpoint, all atomic."""
        from semarflow_core.checkpoint import save_checkpoint
        from training.run_snapshot import save_snapshot

        t0 = time.perf_counter()
        tr = self.trainer
        tr.save()
        save_snapshot(self.run_dir, self.out.path / SNAPSHOT_DIR)
        weights = {k: (v.half() if v.is_floating_point() else v)
                   for k, v in tr.exported_model.state_dict().items()}
        meta = tr._metadata()
        meta.update(trainer="benchmarks/device_run.py", device_batch=self.opts["batch"],
                    start_iteration=self.start_iteration)
        save_checkpoint(self.out.path / CHECKPOINT, tr.mcfg, weights, meta)
        return time.perf_counter() - t0

    def close(self) -> None:
        """Stop the render workers (dropping the iterator shuts them down)."""
        self.loader = None

    def summary(self) -> dict[str, Any]:
        tr = self.trainer
        med = statistics.median(self.step_times) if self.step_times else None
        data = sum(self.data_times)
        total = sum(self.step_times)
        every = max(1, len(self.losses) // 200)  # at most ~200 points of the loss curve
        out = {"start_iteration": self.start_iteration, "end_iteration": tr.iteration,
               "steps": self.steps, "batch": self.opts["batch"],
               "iterations_per_step": self.per_step, "samples": self.steps * self.opts["batch"],
               "lr_factor": self.factor, "lr_rule": self.opts["lr_rule"],
               "warmup_steps": self.opts["warmup_steps"], "amp": tr.amp,
               "ema_decay_per_step": tr.cfg["optim"].get("ema_decay"),
               "workers": self.opts["workers"], "prefetch_factor": self.opts["prefetch"],
               "median_s_per_step": med,
               "s_per_iteration_equivalent": med / self.per_step if med else None,
               "samples_per_s": (self.steps * self.opts["batch"] / total) if total else None,
               "data_wait_share": (data / total) if total else None,
               "val_render_s": self.val_render_s,
               "loss_curve": [[it, round(v, 5)] for it, v in self.losses[::every]],
               "validation": self.validation}
        if tr.device.type == "cuda":
            out["peak_gpu_memory_gib"] = torch.cuda.max_memory_allocated(tr.device) / 2**30
        return out


def stream_loader(tr: Any, batch: int, base_batch: int, workers: int,
                  prefetch: int) -> DataLoader:
    """Batches of `batch` consecutive samples of the trainer's own stream
    (`Trainer._next_batch`: same dataset, seed and augmentation), from sample counter
    ``iteration x base_batch``: where the run at batch `base_batch` would go on."""
    from training.train_stream import TrainView

    stage = tr._stage_index(tr.iteration)
    start = int(tr.stages[stage].get("start", 0))
    view = TrainView(tr.train_sets[stage], seed=int(tr.cfg["seed"]) * 7919 + stage,
                     augment=tr.augment)
    return DataLoader(view, batch_size=batch,
                      sampler=CountersFrom((tr.iteration - start) * base_batch),
                      num_workers=workers, pin_memory=tr.device.type == "cuda",
                      prefetch_factor=prefetch if workers else None,
                      worker_init_fn=_quiet_worker if workers else None,
                      multiprocessing_context=WORKER_START if workers else None,
                      persistent_workers=False)


def loader_plan(opts: dict[str, Any], crop: tuple[int, int],
                shm_free: int | None) -> tuple[int, int]:
    """(workers, batches each renders ahead): `opts`' own, cut down so the queue takes at
    most a quarter of the free shared memory (/dev/shm) that batches travel through; with
    no room for one batch per worker, fewer workers (0: rendering in the main process)."""
    workers, want = int(opts["workers"]), int(opts["prefetch"])
    if not shm_free or not workers:
        return workers, want
    per_batch = opts["batch"] * crop[0] * crop[1] * BYTES_PER_PIXEL
    room = int(shm_free / 4 // per_batch)  # batches that fit
    workers = min(workers, room)
    if workers == 0:
        return 0, want
    return workers, max(1, min(want, room // workers))
