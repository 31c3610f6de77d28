"""One command for a GPU machine's few minutes: inference numbers, a training stretch of
the long run, and a report, all inside a time budget and saved as it goes.

    PYTHONPATH=. python3 benchmarks/device_run.py --out $OUT            # on the GPU machine
    PYTHONPATH=. python benchmarks/device_run.py --out /tmp/dry --device cpu --minutes 0.5 --tiny
    python benchmarks/device_run.py --write-reference                   # CPU reference flows

1. Inference (``--inference-budget`` s): the bundled model at each ``--sizes`` network size,
   every variant of device_kit/inference.py, median ms, pairs/s, x eager fp32 and the
   endpoint distance to the CPU fp32 reference flows; CUDA graphs of the fastest variant;
   torch.compile of it in a child process killed after ``--compile-budget`` s.
2. A training stretch (the rest, until ``--reserve`` s before the end): the long run's
   snapshot continued with the trainer's own step (device_kit/stretch.py), batch
   ``--batch``, bf16 autocast, learning rate x sqrt(batch / 2), training pairs rendered
   by ``--workers`` DataLoader processes (they start rendering before step 1), synth-val
   validation at the start, every ``--val-every`` s and at the end.
3. Outputs under --out, rewritten atomically every ``--save-every`` s: report.json,
   report.md, checkpoint_fp16.pt (our checkpoint format) and snapshot/ (model_fp16.pt,
   config.yaml, metrics.jsonl, train.log: `python -m training.run_snapshot restore` it).
   docs/training.md, "A training stretch on a GPU machine", says how it goes back.

Needs only PyTorch, NumPy and OpenCV: no ROS, no project install; PyYAML is used when
present, else the stand-in of device_kit/yaml_compat.py.
"""

from __future__ import annotations

import os
import time

STARTED = time.monotonic()  # the budget counts from here, imports included
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # numpy's BLAS: one thread in each
    os.environ.setdefault(_var, "1")  # of the many render workers (and the main process)

import argparse  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # the project is not installed on the device
    sys.path.insert(0, str(REPO))

from benchmarks.device_kit import yaml_compat  # noqa: E402

yaml_compat.install_if_missing()  # before training.config imports yaml

import torch  # noqa: E402

from benchmarks.device_kit import inference, report  # noqa: E402
from benchmarks.device_kit.outputs import (  # noqa: E402
    REPORT_JSON,
    REPORT_MD,
    Deadline,
    OutDir,
    fail_line,
    log,
)

TINY = {"sizes": "64x192", "batch": 2, "workers": 1, "prefetch": 2, "train_size": "64x128",
        "train_crop": "64x128", "val_pairs": 2, "warmup": 0, "rounds": 1, "per_round": 1,
        "compile_budget": 2.0, "save_every": 5.0, "val_every": 8.0, "reserve": 6.0,
        "warmup_steps": 2, "inference_budget": 20.0}
DEFAULTS = {"sizes": "256x832,384x1280", "batch": 8,
            "workers": max(1, (os.cpu_count() or 2) - 2), "prefetch": 16, "train_size": None,
            "train_crop": None, "val_pairs": 16, "warmup": 5, "rounds": 5, "per_round": 10,
            "compile_budget": 90.0, "save_every": 60.0, "val_every": 90.0, "reserve": 40.0,
            "warmup_steps": 20, "inference_budget": 180.0}
# What the plan rests on, measured on the 2-core CPU (docs/training.md, "A training stretch
# on a GPU machine"): FLOPs counted with torch.utils.flop_counter (multiply + add = 2),
# the generator's seconds per 256 x 832 pair on one core, the CPU's seconds per sample.
CPU_ESTIMATE = {"forward_gflop": {"256x832": 56.1, "384x1280": 129.4},
                "train_gflop_per_sample_192x448": 272.0, "render_s_per_pair_one_core": 0.5,
                "cpu_train_s_per_sample_2_threads": 3.0,
                "paper_ms_per_pair_2080ti_256x832": 16.8}


def _size(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.lower().split("x"))
    return h, w


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--out", type=Path, help="output folder ($OUT on the device)")
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--minutes", type=float, default=8.0, help="whole-run budget")
    ap.add_argument("--tiny", action="store_true", help="tiny sizes: the CPU dry run")
    ap.add_argument("--snapshot", type=Path, default=REPO / "snapshots" / "long_run")
    ap.add_argument("--checkpoint", type=Path, default=None,
                    help="model for the inference part (default: the bundled one)")
    ap.add_argument("--amp", default=None, help="training autocast (default bf16 on CUDA)")
    ap.add_argument("--lr-rule", choices=("sqrt", "linear", "none"), default="sqrt")
    ap.add_argument("--no-inference", action="store_true")
    ap.add_argument("--no-training", action="store_true")
    for key, val in DEFAULTS.items():
        kind = type(val) if val is not None else str
        ap.add_argument("--" + key.replace("_", "-"), type=kind, default=None,
                        help=f"default {val} ({TINY.get(key, val)} with --tiny)")
    ap.add_argument("--write-reference", action="store_true",
                    help="recompute the CPU reference flows (device_kit/reference.py)")
    ap.add_argument("--compile-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--variant", default="engine_fp16", help=argparse.SUPPRESS)
    ap.add_argument("--child-result", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    preset = TINY if args.tiny else {}
    for key, val in DEFAULTS.items():
        if getattr(args, key) is None:
            setattr(args, key, preset.get(key, val))
    args.sizes = [_size(s) for s in str(args.sizes).split(",") if s]
    if args.amp is None:
        args.amp = "bf16" if args.device.startswith("cuda") else "none"
    if not (args.out or args.write_reference or args.compile_child):
        ap.error("--out is required")
    return args


class Run:
    """The three parts in order, the report rewritten after each piece of work."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.deadline = Deadline(args.minutes, STARTED)
        self.out = OutDir(args.out)
        self.device = torch.device(args.device)
        self.work = Path(tempfile.mkdtemp(prefix="device_run_"))
        self.stretch = None
        self.rep: dict[str, Any] = {
            "status": "running", "budget_s": self.deadline.total, "started": time.time(),
            "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
            "environment": report.environment(self.device), "inference": {}, "phases": {},
            "plan": {"inference_budget_s": args.inference_budget,
                     "compile_budget_s": args.compile_budget, "reserve_s": args.reserve,
                     "render_limited_samples_per_s": args.workers
                     / CPU_ESTIMATE["render_s_per_pair_one_core"], "cpu": CPU_ESTIMATE},
            "errors": []}
        self.write_report()

    def write_report(self) -> None:
        self.rep["elapsed_s"] = self.deadline.elapsed()
        if self.stretch is not None:
            self.rep["training"] = self.stretch.summary()
        self.out.write_json(REPORT_JSON, self.rep)
        self.out.write_text(REPORT_MD, report.render_markdown(self.rep))

    def error(self, what: str, exc: BaseException) -> None:
        self.rep["errors"].append(fail_line(what, exc))
        self.write_report()

    # -------------------------------------------------------------------- the parts
    def start_training(self) -> None:
        """Restore the snapshot, build the trainer, render synth-val, start the workers
        (they render the first batches while the inference part runs)."""
        from benchmarks.device_kit.stretch import Stretch, loader_plan

        a = self.args
        opts = {"device": a.device, "amp": a.amp, "batch": a.batch, "workers": a.workers,
                "prefetch": a.prefetch, "val_pairs": a.val_pairs, "lr_rule": a.lr_rule,
                "warmup_steps": a.warmup_steps, "threads": 2,
                "size": _size(a.train_size) if a.train_size else None,
                "crop": _size(a.train_crop) if a.train_crop else None}
        crop = opts["crop"] or (192, 448)  # the long run's crop
        opts["workers"], opts["prefetch"] = loader_plan(opts, crop, report.shm_free_bytes())
        t0 = time.perf_counter()
        self.stretch = Stretch(a.snapshot, self.work, self.out, opts)
        self.rep["phases"]["training_setup_s"] = time.perf_counter() - t0
        log(f"training set up at iteration {self.stretch.start_iteration} in "
            f"{self.rep['phases']['training_setup_s']:.1f} s")

    def inference(self) -> None:
        from semarflow_core.checkpoint import load_checkpoint
        from semarflow_core.estimator import DEFAULT_CHECKPOINT

        a = self.args
        budget = Deadline(min(a.inference_budget, self.deadline.left() - a.reserve) / 60)
        t0 = time.perf_counter()
        ckpt = load_checkpoint(a.checkpoint or DEFAULT_CHECKPOINT)
        opts = {"warmup": a.warmup, "rounds": a.rounds, "per_round": a.per_round,
                "reserve_s": a.compile_budget * 0.5 if self.device.type == "cuda" else 0.0}
        best = None
        for size in a.sizes:
            key = f"{size[0]}x{size[1]}"
            try:
                res = inference.measure_size(ckpt, size, self.device, opts, budget)
                self.rep["inference"][key] = res
                rows = {k: v for k, v in res["variants"].items()
                        if inference.VARIANT_BY_NAME[k].how != "estimate"}
                best = best or min(rows, key=lambda n: rows[n]["median_ms"])
                log(f"inference at {key}: " + ", ".join(
                    f"{k} {v['median_ms']:.2f} ms" for k, v in res["variants"].items()))
            except Exception as exc:
                self.error(f"inference at {key}", exc)
            self.write_report()
        left = min(a.compile_budget, budget.left())
        try:
            self.rep["compile"] = inference.compile_in_child(
                Path(__file__), a.sizes, best or "engine_bf16", a.device, left, self.work, opts)
            log(f"torch.compile: {self.rep['compile']['status']}")
        except Exception as exc:
            self.error("torch.compile", exc)
        self.rep["phases"]["inference_s"] = time.perf_counter() - t0
        self.write_report()

    def train(self) -> None:
        """Steps until `reserve` s before the end; validation and saves on their clocks."""
        a, st = self.args, self.stretch
        t0 = time.perf_counter()
        if self.device.type == "cuda":  # fixed crop and batch: autotuned convolutions pay
            torch.backends.cudnn.benchmark = True
        last_save = last_val = time.perf_counter()
        try:
            st.validate()  # the starting weights: the curve's first point
            while True:
                step_s = st.step_times[-1] if st.step_times else 0.0
                if self.deadline.left() < a.reserve + step_s:
                    break
                logs = st.step()
                if st.steps == 1 or st.steps % 25 == 0:
                    log(f"step {st.steps} (iteration {st.trainer.iteration}) loss "
                        f"{logs['loss/total']:.4f} {logs['time/iteration']:.3f} s "
                        f"(data {logs['time/data']:.3f} s)")
                now = time.perf_counter()
                if now - last_val >= a.val_every:
                    st.validate()
                    last_val = now
                if now - last_save >= a.save_every:
                    self.rep["phases"]["last_save_s"] = st.save()
                    last_save = now
                    self.write_report()
        except Exception as exc:  # the state of the last finished step is still saved
            self.error(f"training at iteration {st.trainer.iteration}", exc)
        try:
            if not st.consistent:  # a step failed part-way: its weights are not returned
                raise RuntimeError("a step failed part-way; the last periodic save stands")
            if not st.validation or st.validation[-1]["iteration"] != st.trainer.iteration:
                st.validate()
            st.note(f"# device_run: stopped at iteration {st.trainer.iteration} "
                    f"({st.steps} steps; time budget)")
            self.rep["phases"]["last_save_s"] = st.save()
        except Exception as exc:  # the last periodic save stays the returned state
            self.error("final validation and save", exc)
        st.close()
        self.rep["phases"]["training_s"] = time.perf_counter() - t0
        log(f"training stopped at iteration {st.trainer.iteration} after {st.steps} steps")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.write_reference:
        from benchmarks.device_kit.reference import REFERENCE_SEEDS, write_reference

        torch.set_num_threads(max(1, torch.get_num_threads()))
        for size in REFERENCE_SEEDS:
            path = write_reference(size, args.checkpoint)
            print(f"{path} ({path.stat().st_size / 2**20:.2f} MiB)")
        return 0
    if args.compile_child:
        return inference.compile_child_main(args)
    run = Run(args)
    log(f"device {run.rep['environment'].get('gpu', args.device)}, budget {args.minutes} min")
    if not args.no_training:
        try:
            run.start_training()
        except Exception as exc:
            run.error("training set-up", exc)
            run.stretch = None
    if not args.no_inference:
        run.inference()
    if run.stretch is not None:
        run.train()
    run.rep["status"] = "complete" if not run.rep["errors"] else "complete with errors"
    run.write_report()
    shutil.rmtree(run.work, ignore_errors=True)  # the scratch run; the outputs are in --out
    log(f"done in {run.deadline.elapsed():.0f} s: {run.rep['status']}")
    return 0 if not run.rep["errors"] else 1


if __name__ == "__main__":
    sys.exit(main())
