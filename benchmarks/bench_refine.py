"""Time of each flow refiner (`semarflow_core.refine`) on real frames, apart from the network.

The network's flow of every pair is computed once (the node's default path); then each
refiner runs on it, interleaved pair by pair and repeated, so the refiners see the same
frames and the same CPU. Reported: the median time per pair of each refiner at the frames'
own resolution, forward flow only (the node's `publish_occlusion` doubles it), for the
thread counts given. `semarflow bench --refine` times the whole path end to end; this
isolates the refiner, whose cost is small beside the network's noise on a shared VM.

    nice .venv/bin/python benchmarks/bench_refine.py --kitti \
        /work/shared/data/kitti2012_flow_sample/training --camera image_0 --threads 1,2
    nice .venv/bin/python benchmarks/bench_refine.py runs/synth-val --limit 20
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from accuracy_synth_val import _read_labels_or_blank, _read_rgb, open_benchmark

from semarflow_core.fileutil import atomic_write
from semarflow_core.refine import REFINERS, network_scale, refine_flows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench", type=Path, help="benchmark directory (KITTI layout)")
    ap.add_argument("--kitti", action="store_true", help="a real KITTI training folder")
    ap.add_argument("--camera", default="auto", help="with --kitti: image_2, image_0, ...")
    ap.add_argument("--checkpoint", default=None, help="default: the bundled model")
    ap.add_argument("--limit", type=int, help="only the first N pairs")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per pair and refiner")
    ap.add_argument("--threads", default="1", help="comma list of OpenCV thread counts")
    ap.add_argument("--out", type=Path, help="write the JSON report here")
    args = ap.parse_args(argv)

    from semarflow_core.estimator import FlowEstimator

    layout = open_benchmark(args.bench, args.kitti, args.camera)
    est = FlowEstimator(args.checkpoint, device="cpu")
    pairs = []
    for pid in layout.pair_ids()[: args.limit]:
        img1 = _read_rgb(layout.image_path(pid, 10))
        img2 = _read_rgb(layout.image_path(pid, 11))
        labels = ([_read_labels_or_blank(layout, pid, f, img1.shape[:2]) for f in (10, 11)]
                  if est.uses_semantics else [])
        flow = est.estimate(img1, img2, *labels).forward
        scale = network_scale(img1.shape, est.input_size)
        pairs.append((img1, img2, flow, scale))
    refiners = [r for r in REFINERS if r != "none"]
    report: dict = {"benchmark": str(args.bench), "pairs": len(pairs),
                    "frame_size": list(pairs[0][0].shape[:2]),
                    "network": est.describe(),
                    "machine": platform.processor() or platform.machine(), "ms_per_pair": {}}
    for threads in (int(t) for t in args.threads.split(",")):
        cv2.setNumThreads(threads)
        times: dict[str, list[float]] = {r: [] for r in refiners}
        for img1, img2, flow, scale in pairs:
            for _ in range(args.repeats):
                for name in refiners:
                    t0 = time.perf_counter()
                    refine_flows(name, img1, img2, flow, None, scale)
                    times[name].append(1e3 * (time.perf_counter() - t0))
        medians = {r: float(np.median(t)) for r, t in times.items()}
        report["ms_per_pair"][str(threads)] = medians
        print(f"{threads} thread(s), {report['frame_size'][1]}x{report['frame_size'][0]}: "
              + ", ".join(f"{r} {ms:.1f} ms" for r, ms in medians.items()), flush=True)
    if args.out:
        with atomic_write(args.out) as tmp:
            Path(tmp).write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
