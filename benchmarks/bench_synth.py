"""Speed of the synthetic scene generator: pairs per second with ground truth.

    .venv/bin/python benchmarks/bench_synth.py [--size 256x832] [--pairs 10] [--first-seed S]
                                                [--write] [--json] [--generator 1|2|3]

Renders one pair per seed (two frames, edge supersampling, exact ground truth incl. the
visibility ray cast) and reports the time per stage and the pair rate; with --write it
also times writing the KITTI-layout files (PNG encoding). Single process, single thread
(NumPy elementwise code); the machine's load matters, so note it with the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="256x832")
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=1_000_000)
    ap.add_argument("--write", action="store_true", help="also time writing the files")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--generator", type=int, choices=(1, 2, 3), default=1,
                    help="scene generator version (training.synth.GENERATORS)")
    args = ap.parse_args()
    h, w = (int(x) for x in args.size.split("x"))

    from training.synth import Intrinsics, generate_scene, write_benchmark
    from training.synth.render import flow_between, render_frame
    from training.synth.scene import FRAME_DT

    k = Intrinsics.kitti_like(h, w)
    stages = {"layout": [], "frame": [], "ground_truth": []}
    edge = []
    seeds = range(args.first_seed, args.first_seed + args.pairs)
    render_pair_once = generate_scene(seeds[0], args.generator)  # warm up imports, caches
    render_frame(render_pair_once, 0.0, Intrinsics.kitti_like(32, 96))
    start = time.perf_counter()
    cpu0 = time.process_time()
    for seed in seeds:
        t0 = time.perf_counter()
        scene = generate_scene(seed, args.generator)
        t1 = time.perf_counter()
        f1 = render_frame(scene, 0.0, k)
        f2 = render_frame(scene, FRAME_DT, k)
        t2 = time.perf_counter()
        flow_between(f1, f2, k)
        t3 = time.perf_counter()
        stages["layout"].append(t1 - t0)
        stages["frame"].append((t2 - t1) / 2)
        stages["ground_truth"].append(t3 - t2)
        edge.append((f1.edge_fraction + f2.edge_fraction) / 2)
    total = time.perf_counter() - start
    cpu = time.process_time() - cpu0
    result = {
        "size": [h, w], "generator": args.generator, "pairs": args.pairs,
        "pairs_per_s": args.pairs / total,
        "s_per_pair": total / args.pairs, "cpu_s_per_pair": cpu / args.pairs,
        "pairs_per_cpu_s": args.pairs / cpu,
        "stage_ms": {k_: 1000 * float(np.mean(v)) for k_, v in stages.items()},
        "edge_fraction": float(np.mean(edge)),
        "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
    }
    if args.write:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            write_benchmark(tmp, seeds, (h, w), generator=args.generator)
            result["with_write_pairs_per_s"] = args.pairs / (time.perf_counter() - t0)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{h}x{w} generator {args.generator}: {result['pairs_per_s']:.2f} pairs/s "
              f"({1000 * result['s_per_pair']:.0f} "
              f"ms/pair; frame {result['stage_ms']['frame']:.0f} ms x 2, ground truth "
              f"{result['stage_ms']['ground_truth']:.0f} ms, layout "
              f"{result['stage_ms']['layout']:.0f} ms; edge pixels "
              f"{100 * result['edge_fraction']:.1f} %; load {result['load_avg_1min']:.1f})\n"
              f"  CPU time: {1000 * result['cpu_s_per_pair']:.0f} ms/pair = "
              f"{result['pairs_per_cpu_s']:.2f} pairs per CPU-second (one core)")
        if "with_write_pairs_per_s" in result:
            print(f"  with PNG writing: {result['with_write_pairs_per_s']:.2f} pairs/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
