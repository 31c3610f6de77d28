"""Accuracy of every fast inference path against torch fp32, pair by pair on one benchmark.

For each pair every path runs on the same frames (interleaved, so nothing else differs):
torch fp32 (the reference), torch bf16, onnxruntime fp32, openvino fp32, openvino bf16
and the default (`engine=auto, precision=auto`, what the node runs). Reported per path:
EPE / Fl against the ground truth (KITTI metrics, same code as `semarflow eval`), their
differences dEPE / dFl from torch fp32 with a 95 % paired bootstrap interval over the
pairs, and the mean / largest per-pair flow difference |d| from torch fp32 in px.

    nice .venv/bin/python benchmarks/accuracy_fast_paths.py runs/synth-val --out r.json
    nice .venv/bin/python benchmarks/accuracy_fast_paths.py --kitti \
        /work/shared/data/kitti2012_flow_sample/training --camera image_0
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as in the product (before torch loads)

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

# the benchmark readers and the paired bootstrap of accuracy_synth_val.py (one copy)
sys.path.insert(0, str(Path(__file__).resolve().parent))
from accuracy_synth_val import (
    _read_gt,
    _read_labels_or_blank,
    _read_mono,
    _read_rgb,
    open_benchmark,
    paired_difference,
)

from semarflow_core import metrics
from semarflow_core.fileutil import atomic_write

PATHS = {  # name -> (engine, precision); the first is the reference
    "torch fp32": ("torch", "fp32"),
    "torch bf16": ("torch", "bf16"),
    "onnxruntime fp32": ("onnxruntime", "fp32"),
    "openvino fp32": ("openvino", "fp32"),
    "openvino bf16": ("openvino", "bf16"),
    "default (auto)": ("auto", "auto"),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench", type=Path, help="benchmark directory (KITTI layout)")
    ap.add_argument("--kitti", action="store_true", help="a real KITTI training folder")
    ap.add_argument("--camera", default="auto", help="with --kitti: image_2, image_0, ...")
    ap.add_argument("--checkpoint", default=None, help="default: the bundled model")
    ap.add_argument("--size", default=None, help="network HxW (default: the model's)")
    ap.add_argument("--paths", default=",".join(PATHS))
    ap.add_argument("--limit", type=int, default=None, help="first N pairs only")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, help="write every number as JSON here")
    args = ap.parse_args(argv)
    import torch

    from semarflow_core.estimator import FlowEstimator

    torch.set_num_threads(args.threads)
    names = args.paths.split(",")
    if names[0] != "torch fp32" or set(names) - set(PATHS):
        ap.error(f"--paths: torch fp32 first, then any of {', '.join(PATHS)}")
    size = tuple(int(v) for v in args.size.split("x")) if args.size else None
    layout = open_benchmark(args.bench, args.kitti, args.camera)  # before the models load
    ests = {n: FlowEstimator(args.checkpoint, "cpu", PATHS[n][1], size, engine=PATHS[n][0],
                             threads=args.threads) for n in names}
    chosen = {n: f"{e.engine} {e.precision}" for n, e in ests.items()}
    ids = layout.pair_ids()[: args.limit]
    per = {n: [] for n in names}
    diff = {n: [] for n in names}
    secs = {n: [] for n in names}
    for k, pid in enumerate(ids):
        img1 = _read_rgb(layout.image_path(pid, 10))
        img2 = _read_rgb(layout.image_path(pid, 11))
        s1, s2 = (_read_labels_or_blank(layout, pid, f, img1.shape[:2]) for f in (10, 11))
        gt, valid, noc = _read_gt(layout, pid)
        obj_path = layout.obj_map_path(pid)
        obj = _read_mono(obj_path) if obj_path is not None and obj_path.is_file() else None
        ref = None
        for n in names:
            t0 = time.perf_counter()
            flow = ests[n].estimate(img1, img2, s1, s2).forward
            secs[n].append(time.perf_counter() - t0)
            ref = flow if ref is None else ref
            per[n].append(metrics.evaluate_pair(flow, gt, valid, noc, obj, s1))
            diff[n].append(float(np.linalg.norm(flow - ref, axis=-1).mean()))
        if (k + 1) % 20 == 0:
            print(f"{k + 1}/{len(ids)} pairs", file=sys.stderr, flush=True)
    rows = {}
    for n in names:
        agg = metrics.aggregate(per[n])
        agg["per_pair"] = {pid: {key: r.get(key) for key in ("EPE_all", "Fl_all")}
                           for pid, r in zip(ids, per[n])}
        rows[n] = agg
    ref_row = rows[names[0]]
    table = ["| path | runs as | EPE_all | Fl_all % | dEPE px [95 % CI] | dFl points [95 % CI] "
             "| mean / max pair |d| px | s/pair |", "|---" * 8 + "|"]
    for n in names:
        r = rows[n]
        cells = []
        for key, fmt in (("EPE_all", "{:+.4f}"), ("Fl_all", "{:+.3f}")):
            d = paired_difference(r, ref_row, key)
            r[f"d{key}"] = d
            cells.append(f"{fmt.format(d['mean'])} [{fmt.format(d['lo'])}, "
                         f"{fmt.format(d['hi'])}]")
        r["mean_abs_diff_px"], r["max_pair_abs_diff_px"] = (float(np.mean(diff[n])),
                                                           float(np.max(diff[n])))
        r["seconds_per_pair"] = float(np.median(secs[n]))
        table.append(f"| {n} | {chosen[n]} | {r['EPE_all']:.3f} | {r['Fl_all']:.2f} | "
                     f"{cells[0]} | {cells[1]} | {r['mean_abs_diff_px']:.4f} / "
                     f"{r['max_pair_abs_diff_px']:.4f} | {r['seconds_per_pair']:.3f} |")
    h, w = ests[names[0]].input_size
    print(f"{args.bench}: {len(ids)} pairs, network {h}x{w}, {args.threads} threads")
    print("\n".join(table))
    if args.out:
        report = {"benchmark": str(args.bench), "pairs": len(ids), "size": f"{h}x{w}",
                  "camera": layout.image_dir, "chosen": chosen,
                  "machine": f"{platform.processor() or platform.machine()}, "
                             f"{args.threads} threads", "results": rows}
        with atomic_write(args.out) as tmp:
            Path(tmp).write_text(json.dumps(report, indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
