"""Inference on the device: the bundled model's speed per precision and memory format,
and each variant's parity with the CPU fp32 reference flows (device_kit.reference).

Variants (one frame pair per call, the finest output, network-size inputs already on the
device; `estimate` alone starts from uint8 frames in host memory, as the node does):
  eager_fp32                   the baseline: fp32, NCHW, torch's defaults (cuDNN TF32 on)
  eager_fp32_no_tf32           fp32 with TF32 off (strict fp32 convolutions)
  autocast_fp16 / _bf16        fp32 weights under torch.autocast
  channels_last_*              the same with model and inputs in NHWC
  engine_fp16 / _bf16          FlowEstimator's torch engine: weights in that dtype, NHWC
  *_cudnn_benchmark            with torch.backends.cudnn.benchmark (autotuned convolutions)
  estimate                     FlowEstimator.estimate end to end (host -> device -> host)
  cuda_graph[V]                the fastest variant V captured once and replayed
  compiled[V]                  torch.compile of V, in a child process under a time budget
Speed is the median of interleaved rounds (every variant meets the same background), with
a CUDA synchronisation around each call; ratios are against eager_fp32 of the same pass.
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .outputs import Deadline, fail_line, log
from .reference import RefPair, flow_difference, load_reference, model_inputs

DTYPES = {"fp32": torch.float32, "fp16": torch.float16, "bf16": torch.bfloat16}
BASELINE = "eager_fp32"


@dataclass(frozen=True)
class Variant:
    """How one inference configuration runs the model."""

    name: str
    precision: str  # fp32 | fp16 | bf16
    how: str = "autocast"  # autocast (fp32 weights) | weights (engine) | estimate
    channels_last: bool = False
    tf32: bool = True
    cuda_only: bool = False
    cudnn_benchmark: bool = False  # cuDNN autotunes its algorithms at the first call


VARIANTS = (
    Variant(BASELINE, "fp32"),
    Variant("eager_fp32_no_tf32", "fp32", tf32=False, cuda_only=True),
    Variant("autocast_fp16", "fp16", cuda_only=True),
    Variant("autocast_bf16", "bf16"),
    Variant("channels_last_fp32", "fp32", channels_last=True),
    Variant("channels_last_autocast_fp16", "fp16", channels_last=True, cuda_only=True),
    Variant("channels_last_autocast_bf16", "bf16", channels_last=True),
    Variant("engine_fp16", "fp16", how="weights", channels_last=True, cuda_only=True),
    Variant("engine_bf16", "bf16", how="weights", channels_last=True),
    Variant("engine_fp16_cudnn_benchmark", "fp16", how="weights", channels_last=True,
            cuda_only=True, cudnn_benchmark=True),
    Variant("eager_fp32_cudnn_benchmark", "fp32", cuda_only=True, cudnn_benchmark=True),
    Variant("estimate", "fp16", how="estimate"),
)
VARIANT_BY_NAME = {v.name: v for v in VARIANTS}


class Runner:
    """A variant made ready: per-pair inputs on the device and a forward on them."""

    def __init__(self, variant: Variant, ckpt: Any, device: torch.device,
                 pairs: list[RefPair], fuse: bool = True) -> None:
        self.variant, self.device = variant, device
        self.is_cuda = device.type == "cuda"
        v = variant
        if v.how == "estimate":
            from semarflow_core.estimator import FlowEstimator

            prec = v.precision if self.is_cuda else "fp32"
            self.estimator = FlowEstimator(ckpt, device=str(device), precision=prec,
                                           input_size=pairs[0].img1.shape[:2], engine="torch")
            self.inputs = [(p.img1, p.img2, p.sem1, p.sem2) for p in pairs]
            self.label = f"FlowEstimator torch {prec}"
            return
        if v.how == "weights":
            from semarflow_core.engines.torch_engine import prepare_for_inference

            self.model = prepare_for_inference(ckpt.build_model(), device.type, v.precision,
                                               fuse=fuse)
            dtype = DTYPES[v.precision]
        else:
            self.model = ckpt.build_model().to(device).eval()
            if v.channels_last:
                self.model = self.model.to(memory_format=torch.channels_last)
            dtype = torch.float32
        self.inputs = [model_inputs(p, device, dtype, v.channels_last) for p in pairs]
        self.label = v.name

    def _context(self):
        v = self.variant
        if v.how != "autocast" or v.precision == "fp32":
            return nullcontext()
        # no weight-cast cache: each call is its own autocast region (and graph capture
        # needs it off)
        return torch.autocast(self.device.type, dtype=DTYPES[v.precision], cache_enabled=False)

    def forward(self, xs: tuple) -> Any:
        """Flow of one pair: a 1 x 2 x H x W tensor on the device (numpy for estimate)."""
        if self.is_cuda:  # global switches: set for every call (the rounds interleave)
            torch.backends.cudnn.allow_tf32 = self.variant.tf32
            torch.backends.cudnn.benchmark = self.variant.cudnn_benchmark
        if self.variant.how == "estimate":
            return self.estimator.estimate(*xs).forward
        with self._context():
            return self.model(*xs, finest_only=True)["flows_fw"][0]

    def call(self, k: int) -> Any:
        return self.forward(self.inputs[k % len(self.inputs)])


class GraphRunner:
    """A CUDA graph of `base`'s forward: new inputs are copied into static buffers, then
    the captured kernels replay (no Python or launch overhead per kernel)."""

    def __init__(self, base: Runner) -> None:
        self.base, self.inputs = base, base.inputs
        self.static = tuple(x.clone() for x in base.inputs[0])
        side = torch.cuda.Stream()
        side.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(side):
            for _ in range(3):
                base.forward(self.static)
        torch.cuda.current_stream().wait_stream(side)
        self.graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(self.graph):
            self.out = base.forward(self.static)
        self.label = f"cuda_graph[{base.variant.name}]"

    def call(self, k: int) -> torch.Tensor:
        for s, x in zip(self.static, self.inputs[k % len(self.inputs)]):
            s.copy_(x)
        self.graph.replay()
        return self.out


def to_numpy_flow(out: Any) -> np.ndarray:
    if isinstance(out, np.ndarray):
        return out
    return out[0].float().permute(1, 2, 0).cpu().numpy()


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_calls(calls: dict[str, Callable[[int], Any]], device: torch.device, warmup: int,
               rounds: int, per_round: int, deadline: Deadline, reserve_s: float,
               failed: dict[str, str] | None = None,
               ) -> tuple[dict[str, list[float]], dict[str, float]]:
    """Seconds per call of every callable, in interleaved rounds; and each one's first call
    (set-up, autotuning). A callable whose first calls fail is dropped (into `failed`);
    the rounds stop early when the deadline comes near."""
    first: dict[str, float] = {}
    for name, fn in list(calls.items()):
        try:
            _sync(device)
            t0 = time.perf_counter()
            fn(0)
            _sync(device)
            first[name] = time.perf_counter() - t0
            for j in range(warmup):
                fn(j)
            _sync(device)
        except Exception as exc:  # one variant that cannot run is reported, not fatal
            del calls[name]
            if failed is not None:
                failed[name] = fail_line(name, exc)
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(rounds):
        for name, fn in calls.items():
            for j in range(per_round):
                _sync(device)
                t0 = time.perf_counter()
                fn(j)
                _sync(device)
                times[name].append(time.perf_counter() - t0)
        if deadline.left() < reserve_s:
            break
    return times, first


def parity(fn: Callable[[int], Any], pairs: list[RefPair]) -> dict[str, Any]:
    """Endpoint distance to the CPU fp32 reference flow, per pair and over all pairs."""
    per_pair = [flow_difference(to_numpy_flow(fn(k)), p.flow) for k, p in enumerate(pairs)]
    return {"mean_px": float(np.mean([d["mean_px"] for d in per_pair])),
            "max_px": float(max(d["max_px"] for d in per_pair)), "pairs": per_pair}


def summarise(times: dict[str, list[float]], first: dict[str, float],
              baseline: str = BASELINE) -> dict[str, dict[str, float]]:
    base = statistics.median(times[baseline]) if times.get(baseline) else None
    rows = {}
    for name, ts in times.items():
        if not ts:
            continue
        med = statistics.median(ts)
        rows[name] = {"median_ms": med * 1e3, "min_ms": min(ts) * 1e3,
                      "p90_ms": float(np.percentile(ts, 90)) * 1e3, "calls": len(ts),
                      "pairs_per_s": 1.0 / med, "first_call_s": first[name],
                      "speedup_vs_eager_fp32": (base / med) if base else None}
    return rows


def measure_size(ckpt: Any, size: tuple[int, int], device: torch.device, opts: dict[str, Any],
                 deadline: Deadline) -> dict[str, Any]:
    """Every variant at one network size: speed, first call and parity."""
    pairs, meta = load_reference(size)
    is_cuda = device.type == "cuda"
    res: dict[str, Any] = {"size": list(size), "reference": meta, "variants": {},
                           "skipped": {}, "failed": {}}
    runners: dict[str, Any] = {}
    for v in VARIANTS:
        if opts.get("variants") and v.name not in opts["variants"] and v.name != BASELINE:
            continue
        if v.cuda_only and not is_cuda:
            res["skipped"][v.name] = "needs CUDA"
            continue
        try:
            runners[v.name] = Runner(v, ckpt, device, pairs)
        except Exception as exc:  # one variant that cannot run is reported, not fatal
            res["failed"][v.name] = fail_line(f"{v.name} at {size}", exc)
    calls = {name: r.call for name, r in runners.items()}
    with torch.no_grad():
        times, first = time_calls(calls, device, opts["warmup"], opts["rounds"],
                                  opts["per_round"], deadline, opts["reserve_s"], res["failed"])
        rows = summarise(times, first)
        runners = {name: r for name, r in runners.items() if name in rows}
        for name, r in runners.items():
            rows[name]["parity_vs_cpu_fp32"] = parity(r.call, pairs)
            rows[name]["runs_as"] = r.label
        res["variants"] = rows
        if is_cuda and opts.get("graphs", True):
            res["graph"] = _graph_pass(runners, rows, pairs, device, opts, deadline)
    if is_cuda:
        torch.backends.cudnn.allow_tf32 = True  # torch's defaults again
        torch.backends.cudnn.benchmark = False
    return res


def _graph_pass(runners: dict[str, Runner], rows: dict[str, Any], pairs: list[RefPair],
                device: torch.device, opts: dict[str, Any], deadline: Deadline) -> dict:
    """Capture the fastest graph-capturable variant, time it beside eager_fp32 again."""
    eligible = [n for n in rows if runners[n].variant.how != "estimate"]
    if BASELINE not in rows or not eligible:
        return {"failed": "no eager variant ran"}
    best = min(eligible, key=lambda n: rows[n]["median_ms"])
    try:
        t0 = time.perf_counter()
        graph = GraphRunner(runners[best])
        capture_s = time.perf_counter() - t0
        calls = {BASELINE: runners[BASELINE].call, graph.label: graph.call}
        times, first = time_calls(calls, device, opts["warmup"], opts["rounds"],
                                  opts["per_round"], deadline, opts["reserve_s"])
        out = summarise(times, first)
        out[graph.label]["capture_s"] = capture_s
        out[graph.label]["parity_vs_cpu_fp32"] = parity(graph.call, pairs)
    except Exception as exc:  # capture or replay refused: reported, the rest stands
        return {"of": best, "failed": fail_line(f"CUDA graph of {best}", exc)}
    return {"of": best, "rows": out}


# ----------------------------------------------------------------- torch.compile, guarded
def compile_in_child(script: Path, sizes: list[tuple[int, int]], variant: str, device: str,
                     budget_s: float, work: Path, opts: dict[str, Any]) -> dict[str, Any]:
    """torch.compile of `variant` at each size in a child process killed after `budget_s`
    (compilation cannot be interrupted in-process); what it finished comes back."""
    if budget_s < 1:
        return {"status": "skipped (no time left in the compile budget)"}
    result_file = work / "compile_result.json"
    cmd = [sys.executable, str(script), "--compile-child", "--device", device,
           "--variant", variant, "--sizes", ",".join(f"{h}x{w}" for h, w in sizes),
           "--child-result", str(result_file), "--rounds", str(opts["rounds"]),
           "--per-round", str(opts["per_round"]), "--warmup", str(opts["warmup"])]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=budget_s)
        status = "done" if proc.returncode == 0 else f"failed (exit {proc.returncode})"
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # its own group: the compiler's workers too
        output, _ = proc.communicate()
        status = f"timed out after {budget_s:.0f} s (did not start fast enough)"
    res = json.loads(result_file.read_text()) if result_file.is_file() else {}
    tail = (output or "").strip().splitlines()[-3:]
    return {"status": status, "wall_s": time.perf_counter() - t0, "variant": variant,
            "sizes": res, **({"output_tail": tail} if status != "done" else {})}


def compile_child_main(args: Any) -> int:
    """The child: compile, time beside eager_fp32, parity; results after each size."""
    from semarflow_core.checkpoint import load_checkpoint
    from semarflow_core.estimator import DEFAULT_CHECKPOINT
    from semarflow_core.fileutil import atomic_write

    device = torch.device(args.device)
    ckpt = load_checkpoint(args.checkpoint or DEFAULT_CHECKPOINT)
    opts = {"warmup": args.warmup, "rounds": args.rounds, "per_round": args.per_round}
    done: dict[str, Any] = {}
    for size in args.sizes:
        pairs, _ = load_reference(size)
        base = Runner(VARIANT_BY_NAME[BASELINE], ckpt, device, pairs)
        # unfused (the CPU's conv + LeakyReLU fusion is opaque to the compiler)
        runner = Runner(VARIANT_BY_NAME[args.variant], ckpt, device, pairs, fuse=False)
        runner.model = torch.compile(runner.model, dynamic=False)
        label = f"compiled[{args.variant}]"
        calls = {BASELINE: base.call, label: runner.call}
        with torch.no_grad():
            times, first = time_calls(calls, device, opts["warmup"], opts["rounds"],
                                      opts["per_round"], Deadline(1e6), 0.0)
            rows = summarise(times, first)
            rows[label]["parity_vs_cpu_fp32"] = parity(runner.call, pairs)
        done[f"{size[0]}x{size[1]}"] = rows
        with atomic_write(args.child_result) as tmp:
            tmp.write_text(json.dumps(done))
        log(f"compiled {args.variant} at {size}: first call {first[label]:.1f} s, "
            f"{rows[label]['median_ms']:.2f} ms")
    return 0
