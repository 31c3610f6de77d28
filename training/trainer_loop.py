"""The Trainer's run loop: iterations, logs, validation, graceful stop.

The run directory gets ``train.log`` (one line per logged iteration, start / resume / stop
notes), ``metrics.jsonl`` (one record per logged iteration and per validation) and
TensorBoard events (``tb/``: the logged scalars, validation metrics, sample images).
SIGINT / SIGTERM (training.graceful_stop) save the state of the last finished iteration
before the signal is delivered again.

`TrainerLoop` is a part of `training.trainer.Trainer`.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
from typing import IO, Any

from semarflow_core.errors import TrainingError
from training import distributed as dist_utils
from training.graceful_stop import StopRequests
from training.validation import evaluate_sets


class TrainerLoop:
    """Running, logging and validating a run (a Trainer part)."""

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

    def _train_until_done_or_stopped(self, stop: StopRequests, log_fh: IO[str] | None,
                                     bar: Any) -> None:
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

    def _stopped(self, stop: StopRequests, saved_at: int, log_fh: IO[str] | None) -> bool:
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

    def _note_stop(self, signum: int, log_fh: IO[str] | None) -> None:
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

    # -------------------------------------------------------------------------- logs
    def _log(self, logs: dict[str, float], it: int, log_fh: IO[str] | None,
             bar: Any) -> None:
        """Iteration `it`'s values to the progress bar and, every `run.log_every`, to
        metrics.jsonl, train.log and TensorBoard."""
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

    # -------------------------------------------------------------------- validation
    def validate(self) -> dict[str, Any]:
        """Metrics (semarflow_core.metrics) on every validation set; keys 'name/metric'."""
        r = self.cfg["run"]
        return evaluate_sets(self.exported_model, self.val_sets, self.device, self._autocast,
                             self._one_hot, int(r["val_max_pairs"]), r["val_resize"],
                             r["val_empty_occ"])

    def _validate_and_track(self, it: int) -> None:
        """Validate (rank 0), log the metrics, and write best.pt when the first set's
        `run.best_metric` is the lowest yet."""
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
