"""Speed study of SemARFlow inference on CPU: each optimisation step against the
released implementation's way of running (eager fp32, NCHW, pure-PyTorch correlation
looping over the 81 displacements, all five outputs upsampled).

Every configuration is timed in the same process, interleaved round by round so that
background load hits all of them alike; ratios are given for median and minimum wall
time (the minimum is the most robust on a shared machine) and median CPU time.

    nice -n 10 .venv/bin/python benchmarks/bench_inference.py --size 256x832 --threads 2
"""

from __future__ import annotations

import os

# as in the product (semarflow_core.model): all configurations, the release's included,
# run with sleeping idle OpenMP threads; export OMP_WAIT_POLICY=ACTIVE to compare spinning
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import contextlib
import json
import statistics
import sys
import time

import torch
import torch.nn.functional as F

from semarflow_core.estimator import DTYPES, prepare_for_inference
from semarflow_core.model import ModelConfig, build_model, one_hot_labels
from semarflow_core.model import semarflow as semarflow_module


def release_correlation(x1: torch.Tensor, x2: torch.Tensor, radius: int = 4) -> torch.Tensor:
    """The release's pure-PyTorch correlation (81 shifted products; reference only)."""
    _, _, h, w = x1.shape
    x2 = F.pad(x2, [radius] * 4)
    d = 2 * radius + 1
    return torch.cat([(x1 * x2[:, :, i:i + h, j:j + w]).mean(1, keepdim=True)
                      for i in range(d) for j in range(d)], 1)


@contextlib.contextmanager
def patched_correlation(fn):
    old = semarflow_module.correlation
    semarflow_module.correlation = fn
    try:
        yield
    finally:
        semarflow_module.correlation = old


def make_inputs(h: int, w: int, channels_last: bool):
    g = torch.Generator().manual_seed(0)
    img1 = torch.rand(1, 3, h, w, generator=g)
    img2 = torch.roll(img1, 3, dims=3)
    lab = torch.randint(0, 19, (1, h, w), generator=g)
    sem1, sem2 = one_hot_labels(lab), one_hot_labels(torch.roll(lab, 3, dims=2))
    xs = [img1, img2, sem1, sem2]
    if channels_last:
        xs = [x.contiguous(memory_format=torch.channels_last) for x in xs]
    return xs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="256x832")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--variant", default="final")
    ap.add_argument("--steps", default="release,corr,finest,cl,cl_fused,bf16,bf16_fused,"
                                       "onnxruntime")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    h, w = (int(v) for v in args.size.lower().split("x"))
    cfg = ModelConfig.from_name(args.variant)
    torch.manual_seed(0)
    model = build_model(cfg).eval()

    def product(precision: str, fuse: bool, channels_last: bool = True, compile: bool = False):
        m = build_model(cfg)
        m.load_state_dict(model.state_dict())
        m = prepare_for_inference(m, "cpu", precision, fuse=fuse, compile=compile)
        if not channels_last:
            m = m.to(memory_format=torch.contiguous_format)
        xs = make_inputs(h, w, channels_last)
        xs = [x.to(DTYPES[precision]) for x in xs]
        return lambda: _run(m, xs, None, True)

    nchw = make_inputs(h, w, False)
    steps = {
        # the release's way: NCHW fp32, loop correlation, all five outputs upsampled
        "release": lambda: _run(model, nchw, release_correlation, False),
        "corr": lambda: _run(model, nchw, None, False),      # + tiled matmul correlation
        "finest": lambda: _run(model, nchw, None, True),     # + upsample output 0 only
        "nchw_fused": product("fp32", True, channels_last=False),
        "cl": product("fp32", False),                        # + channels-last memory
        "cl_fused": product("fp32", True),                   # + oneDNN conv+LeakyReLU
        "bf16": product("bf16", False),                      # + bf16 weights (AMX)
        "bf16_fused": product("bf16", True),                 # everything (the product)
    }
    if "compiled" in args.steps:  # torch.compile with frozen weights (compiles for minutes)
        steps["compiled"] = product("fp32", False, compile=True)
    wanted = args.steps.split(",")
    if "onnxruntime" in wanted:
        steps["onnxruntime"] = _ort_runner(model, nchw, h, w, args.threads)
    times = {k: [] for k in wanted if k in steps}
    cpu = {k: [] for k in times}
    outputs = {k: steps[k]() for k in times}  # warm-up (and outputs for accuracy)
    for k in times:
        steps[k]()
    for _ in range(args.rounds):
        for k in times:
            t0, c0 = time.perf_counter(), time.process_time()
            steps[k]()
            times[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    first = next(iter(times))
    ref, base = outputs[first], statistics.median(times[first])
    base_cpu = statistics.median(cpu[first])
    rows = {}
    for k, ts in times.items():
        med, med_cpu = statistics.median(ts), statistics.median(cpu[k])
        epe = (outputs[k].float() - ref.float()).norm(dim=1).mean().item()
        # CPU time (all threads) is the fairer measure on a shared, contended machine
        rows[k] = {"median_ms": med * 1e3, "speedup": base / med,
                   "cpu_ms": med_cpu * 1e3, "cpu_speedup": base_cpu / med_cpu,
                   "min_ms": min(ts) * 1e3, "min_speedup": min(times[first]) / min(ts),
                   "epe_vs_first": epe}
    mag = ref.float().norm(dim=1).mean().item()
    if args.json:
        print(json.dumps({"size": args.size, "threads": args.threads, "steps": rows,
                          "mean_flow_px": mag,
                          "omp_wait_policy": os.environ["OMP_WAIT_POLICY"]}))
    else:
        print(f"size {args.size}, {args.threads} threads, {args.rounds} rounds, "
              f"variant {args.variant}, OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}, "
              f"mean |flow| of {first}: {mag:.2f} px")
        for k, r in rows.items():
            print(f"  {k:<12} median {r['median_ms']:7.1f} ms x{r['speedup']:5.2f}  "
                  f"min {r['min_ms']:7.1f} ms x{r['min_speedup']:5.2f}  "
                  f"cpu {r['cpu_ms']:7.1f} ms x{r['cpu_speedup']:5.2f}  "
                  f"EPE vs {first}: {r['epe_vs_first']:.4f} px")
    return 0


def _run(model, xs, corr, finest_only):
    with torch.inference_mode():
        if corr is not None:
            with patched_correlation(corr):
                return model(*xs, finest_only=finest_only)["flows_fw"][0]
        return model(*xs, finest_only=finest_only)["flows_fw"][0]


def _ort_runner(model, xs, h, w, threads):
    import tempfile

    import numpy as np
    import onnxruntime as ort

    from semarflow_core.model.export import export_onnx

    with tempfile.TemporaryDirectory() as tmp:
        path = f"{tmp}/model.onnx"
        export_onnx(model, path, (h, w))
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    feeds = {}
    names = [i.name for i in sess.get_inputs()]
    lab = [x.argmax(1).numpy().astype(np.int64) for x in xs[2:]]
    for name, arr in zip(names, [xs[0].numpy(), xs[1].numpy(), *lab]):
        feeds[name] = arr
    return lambda: torch.from_numpy(sess.run(None, feeds)[0])


if __name__ == "__main__":
    sys.exit(main())
