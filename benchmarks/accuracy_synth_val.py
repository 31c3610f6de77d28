"""Accuracy report on a KITTI-style flow benchmark (default: the `synth-val` split).

Evaluates, on the same pairs and with the same metrics code as `semarflow eval`:
the bundled (or given) SemARFlow checkpoints in fp32 and bf16, OpenCV DIS (fast and
medium presets), Farneback and zero flow. Prints Markdown tables (the main metrics and,
with --per-class, EPE / Fl per semantic class) and writes a JSON file with every number,
including the per-class table and each pair's EPE-all / Fl-all / Fl-fg.

    python benchmarks/accuracy_synth_val.py BENCH_DIR [--checkpoint NAME=PATH ...]
        [--methods zero,dis_fast,dis_medium,farneback,model] [--out report.json]
    python benchmarks/accuracy_synth_val.py --kitti KITTI_TRAINING_DIR [--camera image_0]
    python benchmarks/accuracy_synth_val.py --from-json a.json b.json --per-class \
        [--compare "A:B" ...]     # tables of earlier reports, merged; nothing is re-run

--compare "A:B" prints the paired difference A - B of EPE-all, Fl-all and Fl-fg over the
same pairs with a 95 % bootstrap interval (10,000 resamples of the pairs): it says how
much of a gap the choice of benchmark pairs alone could explain, not training noise.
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
from semarflow_core.errors import DatasetError
from semarflow_core.fileutil import atomic_write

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
                 input_size: tuple[int, int] | None = None, engine: str = "torch",
                 refine: str = "none") -> FlowFn:
    from semarflow_core.estimator import FlowEstimator

    kwargs = {"input_size": input_size} if input_size else {}
    est = FlowEstimator(checkpoint=checkpoint, device="cpu", precision=precision,
                        engine=engine, refine=refine, **kwargs)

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


def _read_labels_or_blank(layout, pid: str, frame: int, shape: tuple[int, int]) -> np.ndarray:
    """The pair's label map, or all ignore (255) where the benchmark has none (real KITTI)."""
    path = layout.semantic_path(pid, frame)
    if path is None or not path.is_file():
        return np.full(shape, 255, np.uint8)
    return _read_mono(path)


def _read_gt(layout, pid: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(flow, valid, valid_noc): flow_occ when the pair has it, else flow_noc for both."""
    occ_path, noc_path = layout.flow_occ_path(pid), layout.flow_noc_path(pid)
    noc_flow, noc = (flow_io.read_flow(noc_path) if noc_path is not None and noc_path.is_file()
                     else (None, None))
    if occ_path is not None and occ_path.is_file():
        gt, valid = flow_io.read_flow(occ_path)
        return gt, valid, noc
    if noc_flow is None:
        raise SystemExit(f"error: pair {pid}: no flow_occ or flow_noc ground truth")
    return noc_flow, noc, noc


SEMANTICS = ("true", "shuffled", "blank")


def evaluate(layout: FlowBenchmarkLayout, fn: FlowFn, limit: int | None = None,
             semantics: str = "true") -> dict:
    """Run `fn` over the benchmark pairs and aggregate the KITTI metrics (per image).

    `semantics` is what the method is given as label maps: the pair's own ("true"), those
    of the next pair ("shuffled": real-looking maps that do not match the images), or
    all-ignore maps ("blank", 255 everywhere). Per-class metrics always use the true map.
    """
    results, seconds = [], []
    all_ids = layout.pair_ids()
    ids = all_ids[:limit]
    for n, pid in enumerate(ids):
        img1 = _read_rgb(layout.image_path(pid, 10))
        img2 = _read_rgb(layout.image_path(pid, 11))
        s1, s2 = (_read_labels_or_blank(layout, pid, f, img1.shape[:2]) for f in (10, 11))
        given = (s1, s2)
        if semantics == "shuffled":
            other = all_ids[(n + 1) % len(all_ids)]
            given = tuple(cv2.resize(_read_labels_or_blank(layout, other, f, s1.shape),
                                     s1.shape[::-1], interpolation=cv2.INTER_NEAREST)
                          for f in (10, 11))
        elif semantics == "blank":
            given = (np.full_like(s1, 255), np.full_like(s2, 255))
        gt, valid, noc = _read_gt(layout, pid)
        obj_path = layout.obj_map_path(pid)
        obj = _read_mono(obj_path) if obj_path is not None and obj_path.is_file() else None
        t0 = time.perf_counter()
        pred = fn(img1, img2, *given)
        seconds.append(time.perf_counter() - t0)
        results.append(metrics.evaluate_pair(pred, gt, valid, noc, obj, s1))
    summary = metrics.aggregate(results)
    summary["seconds_per_pair"] = float(np.median(seconds))
    summary["per_pair"] = {pid: {k: r.get(k) for k in PER_PAIR} for pid, r in zip(ids, results)}
    return summary


PER_PAIR = ("EPE_all", "Fl_all", "Fl_fg")


COLUMNS = ("EPE_all", "EPE_noc", "EPE_occ", "Fl_all", "Fl_noc", "Fl_fg", "Fl_bg")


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


def per_class_table(rows: dict[str, dict], metric: str = "EPE") -> str:
    """Classes (rows, by pixel share in the first method) x methods, one `metric` each."""
    names = [n for n in rows if rows[n].get("per_class")]
    if not names:
        return ""
    first = rows[names[0]]["per_class"]
    classes = sorted(first, key=lambda c: -first[c]["share"])
    lines = ["| class | share % | " + " | ".join(names) + " |",
             "|---" * (len(names) + 2) + "|"]
    fmt = "{:.2f}" if metric == "EPE" else "{:.1f}"
    for cls in classes:
        cells = [fmt.format(rows[n]["per_class"][cls][metric])
                 if cls in rows[n]["per_class"] else "-" for n in names]
        lines.append(f"| {cls} | {first[cls]['share']:.2f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def magnitude_table(rows: dict[str, dict]) -> str:
    """|gt| bands (rows) x methods: EPE / Fl / scale per cell (metrics.MAGNITUDE_BANDS).

    scale = mean length of the prediction along the true direction over the mean true
    length: under 1 the method shortens the flow of that band, over 1 it lengthens it."""
    names = [n for n in rows if rows[n].get("by_magnitude")]
    if not names:
        return ""
    bands = [metrics.band_name(lo, hi) for lo, hi in metrics.MAGNITUDE_BANDS]
    first = rows[names[0]]["by_magnitude"]
    lines = ["| true flow px | share % | " + " | ".join(names) + " |",
             "|---" * (len(names) + 2) + "|"]
    for band in bands:
        if band not in first:
            continue
        cells = []
        for n in names:
            b = rows[n]["by_magnitude"].get(band)
            scale = "-" if b is None or b["scale"] is None else f"{b['scale']:.3f}"
            cells.append("-" if b is None else f"{b['EPE']:.2f} / {b['Fl']:.1f} / {scale}")
        lines.append(f"| {band} | {first[band]['share']:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paired_difference(a: dict, b: dict, key: str, resamples: int = 10000,
                      seed: int = 0) -> dict[str, float] | None:
    """Mean of a - b over the pairs both report, with a 95 % bootstrap interval."""
    pa, pb = a.get("per_pair") or {}, b.get("per_pair") or {}
    ids = [i for i in pa if i in pb and pa[i].get(key) is not None
           and pb[i].get(key) is not None]
    if not ids:
        return None
    d = np.array([pa[i][key] - pb[i][key] for i in ids], float)
    rng = np.random.default_rng(seed)
    boot = d[rng.integers(0, len(d), (resamples, len(d)))].mean(1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {"mean": float(d.mean()), "lo": float(lo), "hi": float(hi), "pairs": len(ids)}


def check_compare_names(names: list[str], specs: list[str]) -> None:
    """Exit with the valid names when an 'A:B' spec names a method that is not there."""
    for spec in specs:
        a, sep, b = spec.partition(":")
        if not sep or a not in names or b not in names:
            raise SystemExit(f"error: --compare {spec!r}: want 'A:B' with A and B among "
                             f"{sorted(names)}")


def compare_lines(rows: dict[str, dict], specs: list[str]) -> list[str]:
    """One line per 'A:B' spec: paired differences with bootstrap intervals."""
    check_compare_names(list(rows), specs)
    out = []
    for spec in specs:
        a, _, b = spec.partition(":")
        parts = []
        for key in PER_PAIR:
            r = paired_difference(rows[a], rows[b], key)
            if r is not None:
                parts.append(f"{key} {r['mean']:+.2f} [{r['lo']:+.2f}, {r['hi']:+.2f}]")
        out.append(f"{a} - {b}: " + ("; ".join(parts) or "no per-pair numbers") +
                   " (mean, 95 % bootstrap interval over pairs)")
    return out


def merged_reports(paths: list[Path]) -> dict[str, dict]:
    """The `results` of several --out reports, later files winning on equal names."""
    rows: dict[str, dict] = {}
    for path in paths:
        try:
            rows.update(json.loads(path.read_text())["results"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SystemExit(f"error: {path}: not a report of this script ({exc})") from None
    return rows


def print_tables(rows: dict[str, dict], per_class: bool, compare: list[str],
                 by_magnitude: bool = False) -> None:
    print(markdown_table(rows))
    if per_class:
        for metric in ("EPE", "Fl"):
            print(f"\nPer class, {metric} ({'px' if metric == 'EPE' else '%'}):\n")
            print(per_class_table(rows, metric))
    if by_magnitude:
        print("\nBy ground-truth magnitude (visible pixels where the benchmark marks them), "
              "EPE px / Fl % / scale (flow length along the true direction over the true "
              "length; 1 = unbiased):\n")
        print(magnitude_table(rows))
    for line in compare_lines(rows, compare):
        print(line)


def open_benchmark(bench: Path, kitti: bool, camera: str) -> FlowBenchmarkLayout:
    """The benchmark's layout, checked now: a wrong folder exits with the reason, not a
    traceback after the models have loaded."""
    try:
        layout = (FlowBenchmarkLayout.kitti(bench, camera) if kitti
                  else FlowBenchmarkLayout(bench))
        if not layout.pair_ids():
            raise DatasetError(f"{bench}: no frame pairs with ground truth")
    except DatasetError as exc:
        hint = (f" (did you mean {Path(bench) / 'training'}?)"
                if (Path(bench) / "training").is_dir() else "")
        raise SystemExit(f"error: {exc}{hint}") from None
    return layout


def parse_input_sizes(text: str) -> list[tuple[int, int]]:
    """--input-sizes 'HxW,HxW' as network sizes, checked before any model is built."""
    from semarflow_core.errors import InputError
    from semarflow_core.estimator import check_input_size

    sizes = []
    for token in filter(None, text.split(",")):
        try:
            sizes.append(check_input_size(tuple(int(v) for v in token.split("x"))))
        except (ValueError, InputError) as exc:
            msg = exc if isinstance(exc, InputError) else "want HxW, e.g. 256x832"
            raise SystemExit(f"error: --input-sizes {token!r}: {msg}") from None
    return sizes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench", type=Path, nargs="?",
                        help="benchmark directory (semarflow synth output)")
    parser.add_argument("--from-json", type=Path, nargs="+", metavar="REPORT",
                        help="print the tables of earlier --out reports instead of running")
    parser.add_argument("--per-class", action="store_true", help="also print per-class tables")
    parser.add_argument("--by-magnitude", action="store_true",
                        help="also print EPE / Fl / length bias per ground-truth magnitude band")
    parser.add_argument("--compare", action="append", default=[], metavar="A:B",
                        help="paired difference of two methods over the pairs (repeatable)")
    parser.add_argument("--checkpoint", action="append", default=[], metavar="NAME=PATH",
                        help="model checkpoints to evaluate (default: the bundled model)")
    parser.add_argument("--methods", default="zero,dis_fast,dis_medium,farneback,model")
    parser.add_argument("--precisions", default="fp32,bf16")
    parser.add_argument("--engine", default="torch",
                        help="inference engine of the model rows (torch = the reference; "
                             "auto = the node's default path; openvino, onnxruntime)")
    parser.add_argument("--refine", default="none",
                        help="refinement of the model rows: comma list of none, variational, dis "
                             "(semarflow_core.refine; a row per choice)")
    parser.add_argument("--input-sizes", default="",
                        help="network sizes to evaluate, e.g. 256x832,128x384 (default: the "
                             "estimator's default)")
    parser.add_argument("--semantics", default="true",
                        help="label maps given to the models: comma list of true, shuffled "
                             "(another pair's), blank (all ignore); tests how much a trained "
                             "model relies on its semantic input")
    parser.add_argument("--kitti", action="store_true",
                        help="BENCH_DIR is a real KITTI 2012/2015 training folder (image_0, "
                             "colored_0 or image_2; flow_occ and/or flow_noc; no semantic maps "
                             "= all ignore; pairs without flow_occ are scored on flow_noc)")
    parser.add_argument("--camera", default="auto",
                        help="with --kitti: image_2, colored_0, image_0 (grey, given as RGB) "
                             "or auto (the first holding every pair)")
    parser.add_argument("--limit", type=int, help="evaluate only the first N pairs")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, help="write the full JSON report here")
    args = parser.parse_args()
    if args.from_json:
        print_tables(merged_reports(args.from_json), args.per_class, args.compare,
                     args.by_magnitude)
        return 0
    if args.bench is None:
        parser.error("give BENCH_DIR (or --from-json REPORT ...)")
    sizes = parse_input_sizes(args.input_sizes)

    import torch

    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    layout = open_benchmark(args.bench, args.kitti, args.camera)
    sem_modes = args.semantics.split(",")
    if any(m not in SEMANTICS for m in sem_modes):
        parser.error(f"--semantics: choose from {', '.join(SEMANTICS)}")
    from semarflow_core.refine import REFINERS

    refiners = args.refine.split(",")
    if any(r not in REFINERS for r in refiners):
        parser.error(f"--refine: choose from {', '.join(REFINERS)}")
    methods: dict[str, tuple[FlowFn, str]] = {}
    for m in args.methods.split(","):
        if m == "zero":
            methods["zero flow"] = (zero, "true")
        elif m == "dis_fast":
            methods["OpenCV DIS (fast)"] = (dis_method(cv2.DISOPTICAL_FLOW_PRESET_FAST), "true")
        elif m == "dis_medium":
            methods["OpenCV DIS (medium)"] = (dis_method(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM),
                                              "true")
        elif m == "farneback":
            methods["OpenCV Farneback"] = (farneback, "true")
        elif m == "model":
            ckpts = [c.split("=", 1) for c in args.checkpoint] or [("SemARFlow (bundled)", None)]
            for name, path in ckpts:
                for size in sizes or [None]:
                    tag = f" @{size[0]}x{size[1]}" if size else ""
                    for prec in args.precisions.split(","):
                        for refine in refiners:
                            fn = model_method(path, prec, size, args.engine, refine)
                            extra = "" if refine == "none" else f" +{refine}"
                            for sem in sem_modes:
                                label = "" if sem == "true" else f" sem={sem}"
                                methods[f"{name}{tag} {prec}{extra}{label}"] = (fn, sem)
        else:
            raise SystemExit(f"error: unknown method {m!r}")
    check_compare_names(list(methods), args.compare)  # a typo fails now, not after the run
    rows = {}
    for name, (fn, sem) in methods.items():
        rows[name] = evaluate(layout, fn, args.limit, sem)
        print(f"{name}: EPE_all {rows[name]['EPE_all']:.3f}  Fl_all {rows[name]['Fl_all']:.2f}",
              flush=True)
    print()
    if args.out:
        report = {"benchmark": str(args.bench), "pairs": len(layout.pair_ids()[: args.limit]),
                  "camera": layout.image_dir,
                  "machine": f"{platform.processor() or platform.machine()}, "
                             f"{torch.get_num_threads()} threads", "results": rows}
        with atomic_write(args.out) as tmp:
            Path(tmp).write_text(json.dumps(report, indent=2, sort_keys=True))
    print_tables(rows, args.per_class, args.compare, args.by_magnitude)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
