"""CPU inference speed of every engine and precision against the released network's
forward as released, all timed in the same process.

Baseline `released`: the released SemARFlow forward pass as the release runs it (eager
fp32, NCHW, pure-PyTorch correlation looping over the 81 displacements, one direction,
all five outputs upsampled), in the independent functional statement of it that
tests/test_model.py checks our network against (`ref_forward`), fed the bundled model's
weights. Our paths (finest output only, the estimator's way):
  torch_fp32 / torch_bf16     PyTorch, channels-last, fused conv + LeakyReLU
  onnxruntime                 the ONNX export on ONNX Runtime (fp32)
  openvino_fp32 / _bf16       the ONNX export compiled by OpenVINO (uint8 inputs in graph)
  estimate                    `FlowEstimator.estimate` with the defaults (engine and
                              precision auto) on uint8 frames: the node's path end to end
  torch_compiled_fp32 / _bf16 (only when asked for) torch_fp32 / _bf16 through
                              `torch.compile` (inductor, frozen weights): the record of
                              why the product has no compile option (docs/node.md)
Each step's first call (engine set-up, compilation) is reported separately (first_call_s).
Configurations are interleaved round by round so background load hits all of them alike;
ratios are against `released` for median and minimum wall time and median CPU time. The
input is a synth-val scene (seed 1,000,000) rendered at the network size; "|d| vs
torch_fp32" is the mean flow difference (px) against our torch fp32 output on it.

    nice .venv/bin/python benchmarks/bench_inference.py --size 256x832 --threads 2
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as in the product (before torch loads)

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
STEPS = ("released", "torch_fp32", "torch_bf16", "onnxruntime", "openvino_fp32",
         "openvino_bf16", "estimate")
EXTRA_STEPS = ("torch_compiled_fp32", "torch_compiled_bf16")


def _released_forward():
    """tests/test_model.py's re-statement of the released forward (the test suite checks
    our network against it operation by operation, so it is the release's computation)."""
    sys.path.insert(0, str(REPO / "tests"))
    from test_model import ref_forward

    return ref_forward


def build_steps(ckpt, size: tuple[int, int], threads: int, wanted: list[str]) -> dict:
    """name -> callable returning the finest forward flow (1 x 2 x h x w, numpy)."""
    from semarflow_core.engines.torch_engine import DTYPES, prepare_for_inference
    from semarflow_core.estimator import FlowEstimator
    from semarflow_core.model import one_hot_labels
    from training.synth.api import SYNTH_VAL, render_pair

    pair = render_pair(SYNTH_VAL.seeds[0], size, noise=False)
    u8 = (pair["image1"], pair["image2"])
    labs = (pair["sem1"].astype(np.uint8), pair["sem2"].astype(np.uint8))
    imgs = [torch.from_numpy(i).permute(2, 0, 1)[None].float() / 255 for i in u8]
    sems = [one_hot_labels(torch.from_numpy(lab)[None]) for lab in labs]
    steps = {}
    if "released" in wanted:
        ref_forward = _released_forward()
        sd = {k: v.float() for k, v in ckpt.state_dict.items()}
        learned = ckpt.config.learned_upsampler
        steps["released"] = lambda: ref_forward(sd, imgs[0], imgs[1], *sems,
                                                learned=learned)[0].numpy()
    for prec in ("fp32", "bf16"):
        xs = [x.to(DTYPES[prec]).contiguous(memory_format=torch.channels_last)
              for x in (*imgs, *sems)]
        if f"torch_{prec}" in wanted:
            model = prepare_for_inference(ckpt.build_model(), "cpu", prec)
            steps[f"torch_{prec}"] = _torch_step(model, xs)
        if f"torch_compiled_{prec}" in wanted:
            model = prepare_for_inference(ckpt.build_model(), "cpu", prec, fuse=False)
            model = torch.compile(model, dynamic=False, options={"freezing": True})
            steps[f"torch_compiled_{prec}"] = _torch_step(model, xs)
    graph = {"onnxruntime": ("onnxruntime", "fp32"), "openvino_fp32": ("openvino", "fp32"),
             "openvino_bf16": ("openvino", "bf16")}
    for name, (engine, prec) in graph.items():
        if name in wanted:
            est = FlowEstimator(ckpt, "cpu", prec, size, engine=engine, threads=threads)
            steps[name] = (lambda s: lambda: s.infer(*u8, *labs))(est.session)
    if "estimate" in wanted:
        est = FlowEstimator(ckpt, "cpu", input_size=size, threads=threads)
        steps["estimate"] = lambda: est.estimate(*u8, *labs).forward.transpose(2, 0, 1)[None]
        steps["estimate"].chosen = f"{est.engine} {est.precision}"
    return steps


def _torch_step(model, xs):
    return lambda: model(*xs, finest_only=True)["flows_fw"][0].float().numpy()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="256x832", help="network size HxW")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--checkpoint", default=None, help="default: the bundled model")
    ap.add_argument("--steps", default=",".join(STEPS))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from semarflow_core.checkpoint import load_checkpoint
    from semarflow_core.estimator import DEFAULT_CHECKPOINT

    torch.set_num_threads(args.threads)
    size = tuple(int(v) for v in args.size.lower().split("x"))
    ckpt = load_checkpoint(args.checkpoint or DEFAULT_CHECKPOINT)
    wanted = [s for s in args.steps.split(",") if s]
    unknown = set(wanted) - set(STEPS) - set(EXTRA_STEPS)
    if unknown:
        ap.error(f"unknown steps {sorted(unknown)}; choose from "
                 f"{','.join(STEPS + EXTRA_STEPS)}")
    steps = build_steps(ckpt, size, args.threads, wanted)
    torch.set_num_threads(args.threads)  # (importing the reference resets it)
    times = {k: [] for k in wanted}
    cpu = {k: [] for k in wanted}
    first, outputs = {}, {}
    with torch.inference_mode():
        for k in wanted:  # first call (set-up, compilation), and the outputs compared
            t0 = time.perf_counter()
            outputs[k] = steps[k]()
            first[k] = time.perf_counter() - t0
        for k in wanted:  # warm-up
            steps[k]()
        for _ in range(args.rounds):
            for k in wanted:
                t0, c0 = time.perf_counter(), time.process_time()
                steps[k]()
                times[k].append(time.perf_counter() - t0)
                cpu[k].append(time.process_time() - c0)
    base = wanted[0]
    ref = outputs.get("torch_fp32", outputs[base])
    rows = {}
    for k, ts in times.items():
        rows[k] = {
            "median_ms": statistics.median(ts) * 1e3, "min_ms": min(ts) * 1e3,
            "cpu_ms": statistics.median(cpu[k]) * 1e3,
            "speedup": statistics.median(times[base]) / statistics.median(ts),
            "min_speedup": min(times[base]) / min(ts),
            "cpu_speedup": statistics.median(cpu[base]) / statistics.median(cpu[k]),
            "pairs_per_s": 1.0 / statistics.median(ts), "first_call_s": first[k],
            "d_vs_torch_fp32": float(np.linalg.norm(outputs[k] - ref, axis=1).mean()),
        }
        if hasattr(steps[k], "chosen"):
            rows[k]["chosen"] = steps[k].chosen
    info = {"size": args.size, "threads": args.threads, "rounds": args.rounds,
            "baseline": base, "checkpoint": str(args.checkpoint or "bundled"),
            "mean_flow_px": float(np.linalg.norm(ref, axis=1).mean()),
            "omp_wait_policy": os.environ["OMP_WAIT_POLICY"], "steps": rows}
    if args.json:
        print(json.dumps(info))
        return 0
    print(f"size {args.size}, {args.threads} threads, {args.rounds} rounds, baseline {base}, "
          f"mean |flow| {info['mean_flow_px']:.2f} px")
    for k, r in rows.items():
        extra = f"  ({r['chosen']})" if "chosen" in r else ""
        print(f"  {k:<14} median {r['median_ms']:7.1f} ms x{r['speedup']:5.2f}  "
              f"min {r['min_ms']:7.1f} ms x{r['min_speedup']:5.2f}  "
              f"cpu {r['cpu_ms']:7.1f} ms x{r['cpu_speedup']:5.2f}  "
              f"{r['pairs_per_s']:5.1f}/s  first {r['first_call_s']:6.1f} s  "
              f"|d| vs torch_fp32 {r['d_vs_torch_fp32']:.4f} px"
              + extra)
    return 0


if __name__ == "__main__":
    sys.exit(main())
