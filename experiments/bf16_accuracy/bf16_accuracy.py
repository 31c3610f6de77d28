"""How far does bf16 inference move the flow? EPE between bf16 and fp32 predictions of
the same model on synthetic driving scenes (synth-val pairs, rendered in memory), and
each precision's EPE against the exact ground truth.

The project's rule: bf16 may become a default only if it moves the flow by <= 0.05 px
EPE against fp32 on realistic scenes with a trained model.

    nice -n 10 .venv/bin/python experiments/bf16_accuracy/bf16_accuracy.py --checkpoint C --pairs 8
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads (see bench_inference)

import argparse
import json
import sys

import numpy as np
import torch

from semarflow_core.checkpoint import Checkpoint, load_checkpoint
from semarflow_core.estimator import FlowEstimator
from semarflow_core.model import ModelConfig, build_model
from training.synth.api import SYNTH_VAL, render_pair


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default=None, help="default: random init (final)")
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--size", default="256x832", help="network size")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    size = tuple(int(v) for v in args.size.split("x"))
    if args.checkpoint:
        ckpt = load_checkpoint(args.checkpoint)
    else:
        torch.manual_seed(0)
        ckpt = Checkpoint(ModelConfig.final(), build_model().state_dict(), {"note": "random"})
    ests = {p: FlowEstimator(ckpt, device="cpu", precision=p, input_size=size)
            for p in ("fp32", "bf16")}
    rows = []
    for seed in SYNTH_VAL.seeds[: args.pairs]:
        pair = render_pair(seed, SYNTH_VAL.size, noise=False)
        out = {p: e.estimate(pair["image1"], pair["image2"], pair["sem1"], pair["sem2"]).forward
               for p, e in ests.items()}
        valid = pair["valid_occ"]
        gt = pair["flow_occ"]
        rows.append({
            "seed": seed,
            "epe_bf16_vs_fp32": float(np.linalg.norm(out["bf16"] - out["fp32"], axis=-1).mean()),
            "max_bf16_vs_fp32": float(np.linalg.norm(out["bf16"] - out["fp32"], axis=-1).max()),
            "epe_fp32_vs_gt": float(np.linalg.norm(out["fp32"] - gt, axis=-1)[valid].mean()),
            "epe_bf16_vs_gt": float(np.linalg.norm(out["bf16"] - gt, axis=-1)[valid].mean()),
            "mean_flow_fp32": float(np.linalg.norm(out["fp32"], axis=-1).mean()),
        })
    summary = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "seed"}
    summary["max_bf16_vs_fp32"] = float(max(r["max_bf16_vs_fp32"] for r in rows))
    print(json.dumps({"checkpoint": args.checkpoint or "random-init", "pairs": len(rows),
                      "size": args.size, "mean": summary}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
