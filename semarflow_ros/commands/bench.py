"""Measure inference latency, frames per second and peak memory.

Times `FlowEstimator.estimate` (uint8 frames in, flow in input pixels out: the path
the node uses) after warm-up, with the engine and precision `auto` picks (OpenVINO bf16
on CPUs with AMX / AVX512-BF16) or the ones given. Reports the set-up time (export and
compilation, or loading them from the cache: `load_s`) and the first call separately.
Without `--checkpoint` a randomly initialised model of `--variant` is timed (speed does
not depend on weights).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import time

from semarflow_core.errors import InputError

from . import add_model_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_model_arguments(parser, size_default=(256, 832),
                        size_help="network input size (default 256x832)")
    parser.add_argument("--input-size", type=str, default=None, metavar="HxW",
                        help="camera frame size fed to the estimator (default: --size)")
    parser.add_argument("--threads", type=int, default=None,
                        help="engine threads (default: torch's intra-op thread count)")
    parser.add_argument("--variant", default="final",
                        choices=["final", "baseline", "arflow", "final_refined"],
                        help="model timed without --checkpoint (randomly initialised)")
    parser.add_argument("--backward", action="store_true", help="also compute backward flow")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--iters", type=int, default=20)
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _frame_size(text: str | None, default: tuple[int, int]) -> tuple[int, int]:
    if text is None:
        return default
    from . import size_arg

    try:
        h, w = size_arg(text)
    except argparse.ArgumentTypeError as exc:
        raise InputError(f"--input-size: {exc}") from None
    if h < 2 or w < 2:
        raise InputError(f"--input-size too small: {text}")
    return h, w


def run(args: argparse.Namespace) -> int:
    if args.iters < 1 or args.warmup < 0:
        raise InputError("--iters must be >= 1 and --warmup >= 0")
    if args.threads is not None and args.threads < 1:
        raise InputError("--threads must be >= 1")
    import numpy as np
    import torch

    from semarflow_core.checkpoint import Checkpoint, load_checkpoint
    from semarflow_core.estimator import FlowEstimator
    from semarflow_core.model import ModelConfig, build_model

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.checkpoint is not None:
        ckpt = load_checkpoint(args.checkpoint)
    else:
        cfg = ModelConfig.from_name(args.variant)
        torch.manual_seed(0)
        ckpt = Checkpoint(cfg, build_model(cfg).state_dict(), {})
    frame = _frame_size(args.input_size, args.size)
    rng = np.random.default_rng(0)
    img1 = rng.integers(0, 256, (*frame, 3), dtype=np.uint8)
    img2 = np.roll(img1, 4, axis=1)
    lab1 = rng.integers(0, 19, frame).astype(np.uint8)
    lab2 = np.roll(lab1, 4, axis=1)

    t0 = time.perf_counter()
    est = FlowEstimator(ckpt, device=args.device, precision=args.precision,
                        input_size=args.size, engine=args.engine, threads=args.threads,
                        refine=args.refine)
    load_s = time.perf_counter() - t0
    device = est.device

    def step() -> None:
        est.estimate(img1, img2, lab1, lab2, backward=args.backward)

    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats(device)
    t0 = time.perf_counter()
    step()  # first call: oneDNN primitive creation, lazy engine set-up
    first_call_s = time.perf_counter() - t0
    for _ in range(max(args.warmup - 1, 0)):
        step()
    times = []
    for _ in range(args.iters):
        if device.startswith("cuda"):
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        step()
        if device.startswith("cuda"):
            torch.cuda.synchronize(device)
        times.append((time.perf_counter() - t0) * 1e3)
    med = statistics.median(times)
    p90 = float(np.percentile(times, 90))
    result = {
        "median_ms": round(med, 3), "p90_ms": round(p90, 3),
        "mean_ms": round(sum(times) / len(times), 3),
        "fps": round(1000.0 / med, 2), "size": f"{args.size[0]}x{args.size[1]}",
        "input_size": f"{frame[0]}x{frame[1]}", "device": device, "precision": est.precision,
        "engine": est.engine, "requested": {"engine": args.engine, "precision": args.precision},
        "variant": ckpt.config.name, "backward": args.backward,
        "threads": est.threads, "iters": args.iters,
        "load_s": round(load_s, 3), "first_call_s": round(first_call_s, 3),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }
    if device.startswith("cuda"):
        result["peak_cuda_mb"] = round(torch.cuda.max_memory_allocated(device) / 2**20, 1)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{result['variant']} {result['size']} on {device} ({est.precision}, "
              f"{est.engine}, {result['threads']} threads): median {med:.1f} ms, "
              f"p90 {p90:.1f} ms, {result['fps']:.1f} frame pairs/s, set-up {load_s:.1f} s, "
              f"first call {first_call_s:.2f} s, peak RSS {result['peak_rss_mb']:.0f} MB"
              + (f", peak CUDA {result['peak_cuda_mb']:.0f} MB" if "peak_cuda_mb" in result
                 else ""))
    return 0
