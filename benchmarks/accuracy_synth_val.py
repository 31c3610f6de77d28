"""Accuracy report on a KITTI-style flow benchmark (default: the `synth-val` split).

Evaluates, on the same pairs and with the same metrics code as `semarflow eval`:
the bundled (or given) SemARFlow checkpoints in fp32 and bf16, OpenCV DIS (fast and
medium presets), Farneback and zero flow. Prints a Markdown table and writes a JSON
file with every number, including the per-class table.

    python benchmarks/accuracy_synth_val.py BENCH_DIR [--checkpoint NAME=PATH ...]
        [--methods zero,dis_fast,dis_medium,farneback,model] [--out report.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from semarflow_core import flow_io, metrics
from semarflow_core.dataset_layout import FlowBenchmarkLayout

FlowFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def _gray(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def dis_method(preset: int) -> FlowFn:
    dis = cv2.DISOpticalFlow_create(preset)

    def fn(img1, img2, _s1, _s2):
        return dis.calc(_gray(img1), _gray(img2), None)

    return fn


def farneback(img1, img2, _s1, _s2) -> np.ndarray:
    return cv2.calcOpticalFlowFarneback(_gray(img1), _gray(img2), None, 0.5, 4, 21, 3, 5, 1.1, 0)


def zero(img1, _img2, _s1, _s2) -> np.ndarray:
    return np.zeros((*img1.shape[:2], 2), np.float32)


def model_method(checkpoint: str | None, precision: str,
                 input_size: tuple[int, int] | None = None) -> FlowFn:
    from semarflow_core.estimator import FlowEstimator

    kwargs = {"input_size": input_size} if input_size else {}
    est = FlowEstimator(checkpoint=checkpoint, device="cpu", precision=precision, **kwargs)

    def fn(img1, img2, s1, s2):
        if est.uses_semantics:
            return est.estimate(img1, img2, s1, s2).forward
        return est.estimate(img1, img2).forward

    return fn


def _read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise SystemExit(f"error: cannot read {path}")
    return img[..., ::-1].copy()


def _read_mono(path: Path) -> np.ndarray:
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise SystemExit(f"error: cannot read {path}")
    return arr


def evaluate(layout: FlowBenchmarkLayout, fn: FlowFn, limit: int | None = None) -> dict:
    """Run `fn` over the benchmark pairs and aggregate the KITTI metrics (per image)."""
    results, seconds = [], []
    ids = layout.pair_ids()[:limit]
    for pid in ids:
        img1 = _read_rgb(layout.image_path(pid, 10))
        img2 = _read_rgb(layout.image_path(pid, 11))
        s1 = _read_mono(layout.semantic_path(pid, 10))
        s2 = _read_mono(layout.semantic_path(pid, 11))
        gt, valid = flow_io.read_flow(layout.flow_occ_path(pid))
        _, noc = flow_io.read_flow(layout.flow_noc_path(pid))
        obj = _read_mono(layout.obj_map_path(pid))
        t0 = time.perf_counter()
        pred = fn(img1, img2, s1, s2)
        seconds.append(time.perf_counter() - t0)
        results.append(metrics.evaluate_pair(pred, gt, valid, noc, obj, s1))
    summary = metrics.aggregate(results)
    summary["seconds_per_pair"] = float(np.median(seconds))
    return summary


COLUMNS = ("EPE_all", "EPE_noc", "EPE_occ", "Fl_all", "Fl_fg", "Fl_bg")


def markdown_table(rows: dict[str, dict]) -> str:
    head = "| method | " + " | ".join(COLUMNS) + " | s/pair |"
    sep = "|---" * (len(COLUMNS) + 2) + "|"
    lines = [head, sep]
    for name, res in rows.items():
        cells = []
        for col in COLUMNS:
            val = res.get(col)
            fmt = "{:.2f}" if col.startswith("Fl") else "{:.3f}"
            cells.append("-" if val is None else fmt.format(val))
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {res['seconds_per_pair']:.3f} |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench", type=Path, help="benchmark directory (semarflow synth output)")
    parser.add_argument("--checkpoint", action="append", default=[], metavar="NAME=PATH",
                        help="model checkpoints to evaluate (default: the bundled model)")
    parser.add_argument("--methods", default="zero,dis_fast,dis_medium,farneback,model")
    parser.add_argument("--precisions", default="fp32,bf16")
    parser.add_argument("--input-sizes", default="",
                        help="network sizes to evaluate, e.g. 256x832,128x384 (default: the "
                             "estimator's default)")
    parser.add_argument("--limit", type=int, help="evaluate only the first N pairs")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, help="write the full JSON report here")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    layout = FlowBenchmarkLayout(args.bench)
    methods: dict[str, FlowFn] = {}
    for m in args.methods.split(","):
        if m == "zero":
            methods["zero flow"] = zero
        elif m == "dis_fast":
            methods["OpenCV DIS (fast)"] = dis_method(cv2.DISOPTICAL_FLOW_PRESET_FAST)
        elif m == "dis_medium":
            methods["OpenCV DIS (medium)"] = dis_method(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        elif m == "farneback":
            methods["OpenCV Farneback"] = farneback
        elif m == "model":
            ckpts = [c.split("=", 1) for c in args.checkpoint] or [("SemARFlow (bundled)", None)]
            sizes = [tuple(int(v) for v in t.split("x")) for t in args.input_sizes.split(",") if t]
            for name, path in ckpts:
                for size in sizes or [None]:
                    tag = f" @{size[0]}x{size[1]}" if size else ""
                    for prec in args.precisions.split(","):
                        methods[f"{name}{tag} {prec}"] = model_method(path, prec, size)
        else:
            raise SystemExit(f"error: unknown method {m!r}")
    rows = {}
    for name, fn in methods.items():
        rows[name] = evaluate(layout, fn, args.limit)
        print(f"{name}: EPE_all {rows[name]['EPE_all']:.3f}  Fl_all {rows[name]['Fl_all']:.2f}",
              flush=True)
    print()
    print(markdown_table(rows))
    if args.out:
        report = {"benchmark": str(args.bench), "pairs": len(layout.pair_ids()[: args.limit]),
                  "machine": f"{platform.processor() or platform.machine()}, "
                             f"{torch.get_num_threads()} threads", "results": rows}
        args.out.write_text(json.dumps(report, indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
