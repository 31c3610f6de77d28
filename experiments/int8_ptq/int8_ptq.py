"""Would INT8 hold accuracy? NNCF post-training quantisation of the OpenVINO model, against
torch fp32 and OpenVINO bf16 on synth-val pairs (the record behind "INT8 (not shipped)"
in docs/history.md).

Calibration: synthetic scenes rendered from training seeds (never synth-val's), at the
network size, with sensor noise as in training. Evaluation: the first --pairs synth-val
pairs rendered at the network size; reported per model: mean |d| against torch fp32
(px), dEPE against torch fp32 (px, on the pixels with ground truth) and median CPU time
of one inference (all threads), all in the same run. Needs `nncf` (not a project
dependency: `pip install nncf`, or put it on PYTHONPATH).

    nice .venv/bin/python experiments/int8_ptq/int8_ptq.py --calib 32 --pairs 20 [--ignore-matmul]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as in the product (before torch loads)

import argparse
import json
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="128x384", help="network HxW")
    ap.add_argument("--calib", type=int, default=32, help="calibration pairs")
    ap.add_argument("--calib-seed", type=int, default=5000, help="first training seed")
    ap.add_argument("--pairs", type=int, default=20, help="synth-val pairs evaluated")
    ap.add_argument("--ignore-matmul", action="store_true",
                    help="keep the correlation matmuls out of quantisation")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    try:
        import nncf
    except ImportError:
        print("error: this benchmark needs nncf (pip install nncf)", file=sys.stderr)
        return 2
    import torch

    from semarflow_core.checkpoint import load_checkpoint
    from semarflow_core.engines.openvino_engine import build_ir, shared_core
    from semarflow_core.estimator import DEFAULT_CHECKPOINT, FlowEstimator
    from training.synth.api import SYNTH_VAL, check_training_seeds, render_pair

    torch.set_num_threads(args.threads)
    size = tuple(int(v) for v in args.size.split("x"))
    seeds = range(args.calib_seed, args.calib_seed + args.calib)
    check_training_seeds(seeds)
    ckpt = load_checkpoint(DEFAULT_CHECKPOINT)
    core = shared_core()  # one Core per process (semarflow_core/engines/openvino_engine.py)

    def feeds(p):
        return {"image1": p["image1"][None], "image2": p["image2"][None],
                "labels1": p["sem1"].astype(np.uint8)[None],
                "labels2": p["sem2"].astype(np.uint8)[None]}

    calibration = [feeds(render_pair(s, size, noise=True)) for s in seeds]
    scope = nncf.IgnoredScope(types=["MatMul"]) if args.ignore_matmul else None
    t0 = time.perf_counter()
    model = core.read_model(str(build_ir(ckpt, size)))
    quantised = nncf.quantize(model, nncf.Dataset(calibration), subset_size=args.calib,
                              ignored_scope=scope, fast_bias_correction=True)
    quantise_s = time.perf_counter() - t0
    config = {"INFERENCE_NUM_THREADS": args.threads, "PERFORMANCE_HINT": "LATENCY",
              "INFERENCE_PRECISION_HINT": "bf16"}
    requests = {"int8": core.compile_model(quantised, "CPU", config).create_infer_request(),
                "bf16": core.compile_model(model, "CPU", config).create_infer_request()}
    ref_est = FlowEstimator(ckpt, "cpu", "fp32", size, engine="torch", threads=args.threads)
    diff = {k: [] for k in requests}
    depe = {k: [] for k in requests}
    cpu = {k: [] for k in requests}
    for seed in list(SYNTH_VAL.seeds)[: args.pairs]:
        p = render_pair(seed, size, noise=False)
        ref = ref_est.estimate(p["image1"], p["image2"], p["sem1"], p["sem2"]).forward
        valid = p["valid_occ"]
        ref_epe = np.linalg.norm(ref - p["flow_occ"], axis=-1)[valid].mean()
        for name, req in requests.items():
            c0 = time.process_time()
            out = req.infer(feeds(p))[0][0].transpose(1, 2, 0)
            cpu[name].append(time.process_time() - c0)
            diff[name].append(np.linalg.norm(out - ref, axis=-1).mean())
            depe[name].append(np.linalg.norm(out - p["flow_occ"], axis=-1)[valid].mean()
                              - ref_epe)
    result = {"size": args.size, "calibration_seeds": [seeds.start, seeds.stop - 1],
              "pairs": args.pairs, "ignore_matmul": args.ignore_matmul,
              "quantise_s": round(quantise_s, 1), "nncf": nncf.__version__,
              "models": {k: {"mean_abs_diff_px": float(np.mean(diff[k])),
                             "dEPE_px": float(np.mean(depe[k])),
                             "cpu_ms": float(np.median(cpu[k]) * 1e3)} for k in requests}}
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
