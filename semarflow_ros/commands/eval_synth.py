"""Score methods on a flow benchmark with ground truth: the bundled (or given) models, OpenCV
DIS (fast, medium), Farneback and zero flow, on the same pairs with `semarflow eval`'s metrics.

The default benchmark is `synth-val` (`semarflow synth runs/synth-val --split synth-val`);
`--kitti` takes a real KITTI 2012/2015 training folder. Prints Markdown tables (main metrics;
per class with --per-class; per flow magnitude with --by-magnitude) and writes every number,
each pair's EPE-all / Fl-all / Fl-fg included, to --out. --compare "A:B" prints the paired
difference A - B over the same pairs with a 95 % bootstrap interval (10,000 resamples): how
much of a gap the choice of pairs alone could explain, not training noise. --from-json
prints the tables of earlier reports, merged, without running anything.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

from semarflow_core import accuracy
from semarflow_core.errors import InputError
from semarflow_core.fileutil import atomic_write, check_outputs, check_writable, refuse_existing
from semarflow_core.refine import REFINERS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `semarflow eval-synth`."""
    parser.add_argument("bench", type=Path, nargs="?", metavar="BENCH_DIR",
                        help="benchmark folder (`semarflow synth` output, or a KITTI training "
                             "folder with --kitti)")
    parser.add_argument("--from-json", type=Path, nargs="+", metavar="REPORT",
                        help="print the tables of earlier --out reports instead of running")
    parser.add_argument("--per-class", action="store_true", help="also print per-class tables")
    parser.add_argument("--by-magnitude", action="store_true",
                        help="also print EPE / Fl / length bias per ground-truth magnitude band")
    parser.add_argument("--compare", action="append", default=[], metavar="A:B",
                        help="paired difference of two rows over the pairs (repeatable)")
    parser.add_argument("--checkpoint", action="append", default=[], metavar="NAME=PATH",
                        help="model checkpoints to score (repeatable; default: the bundled "
                             "model as 'SemARFlow (bundled)')")
    parser.add_argument("--methods", default="zero,dis_fast,dis_medium,farneback,model",
                        help="comma list of zero, dis_fast, dis_medium, farneback, model")
    parser.add_argument("--precisions", default="fp32,bf16",
                        help="model rows: comma list of fp32, bf16 (a row each)")
    parser.add_argument("--engine", default="torch",
                        help="engine of the model rows (torch = the reference; auto = the "
                             "node's default path; openvino, onnxruntime)")
    parser.add_argument("--refine", default="none",
                        help="model rows: comma list of none, variational, dis (a row each)")
    parser.add_argument("--input-sizes", default="", metavar="HxW,...",
                        help="network sizes of the model rows, e.g. 256x832,128x384 (default: "
                             "the model's recommended size)")
    parser.add_argument("--semantics", default="true",
                        help="label maps given to the models: comma list of true, shuffled "
                             "(another pair's), blank (all ignore): how much a model relies on "
                             "its semantic input")
    parser.add_argument("--kitti", action="store_true",
                        help="BENCH_DIR is a real KITTI 2012/2015 training folder (no label "
                             "maps = all ignore; pairs without flow_occ scored on flow_noc)")
    parser.add_argument("--camera", default="auto",
                        help="with --kitti: image_2, colored_0, image_0 (grey, given as RGB) or "
                             "auto (the first holding every pair)")
    parser.add_argument("--limit", type=int, metavar="N", help="score only the first N pairs")
    parser.add_argument("--threads", type=int, default=2, help="CPU threads (default 2)")
    parser.add_argument("--out", type=Path, help="write the full JSON report here (refused if "
                        "it exists, unless --force)")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing --out file (and only it)")


def _choices(text: str, allowed: tuple[str, ...], flag: str) -> list[str]:
    values = text.split(",")
    bad = [v for v in values if v not in allowed]
    if bad:
        raise InputError(f"{flag} {bad[0]!r}: choose from {', '.join(allowed)}")
    return values


def _check_choices(args: argparse.Namespace) -> None:
    if args.out is not None:  # the report never replaces an input, and fails now, not after
        inputs = [args.bench, *(c.split("=", 1)[-1] for c in args.checkpoint)]
        check_outputs(inputs, [args.out])
        refuse_existing([args.out], args.force)
        check_writable([args.out])
    accuracy.parse_input_sizes(args.input_sizes)
    _choices(args.semantics, accuracy.SEMANTICS, "--semantics")
    _choices(args.refine, REFINERS, "--refine")
    _choices(args.methods, (*accuracy.BASELINES, "model"), "--methods")


def build_methods(args: argparse.Namespace) -> dict[str, tuple[accuracy.FlowFn, str]]:
    """Row name -> (method, label-map mode), in the order the rows are printed."""
    sizes = accuracy.parse_input_sizes(args.input_sizes)
    sem_modes = _choices(args.semantics, accuracy.SEMANTICS, "--semantics")
    refiners = _choices(args.refine, REFINERS, "--refine")
    names = _choices(args.methods, (*accuracy.BASELINES, "model"), "--methods")
    given = [c.split("=", 1) for c in args.checkpoint]
    if any(len(c) != 2 or not all(c) for c in given):
        raise InputError("--checkpoint: want NAME=PATH")
    ckpts = given or [("SemARFlow (bundled)", None)]
    methods: dict[str, tuple[accuracy.FlowFn, str]] = {}
    for name in names:
        if name != "model":
            row, fn = accuracy.baseline_method(name)
            methods[row] = (fn, "true")
            continue
        for label, path in ckpts:
            for size in sizes or [None]:
                tag = f" @{size[0]}x{size[1]}" if size else ""
                for prec in args.precisions.split(","):
                    for refine in refiners:
                        fn = accuracy.model_method(path, prec, size, args.engine, refine)
                        extra = "" if refine == "none" else f" +{refine}"
                        for sem in sem_modes:
                            mode = "" if sem == "true" else f" sem={sem}"
                            methods[f"{label}{tag} {prec}{extra}{mode}"] = (fn, sem)
    return methods


def _write_report(args: argparse.Namespace, pairs: int, camera: str, rows: dict) -> None:
    import torch

    report = {"benchmark": str(args.bench), "pairs": pairs, "camera": camera,
              "machine": f"{platform.processor() or platform.machine()}, "
                         f"{torch.get_num_threads()} threads", "results": rows}
    with atomic_write(args.out) as tmp:
        Path(tmp).write_text(json.dumps(report, indent=2, sort_keys=True))


def run(args: argparse.Namespace) -> int:
    """Score every requested row on the benchmark (or reprint reports) and print the tables."""
    if args.from_json:
        print(accuracy.report_text(accuracy.merged_reports(args.from_json), args.per_class,
                                   args.compare, args.by_magnitude))
        return 0
    if args.bench is None:
        raise InputError("give BENCH_DIR (or --from-json REPORT ...)")
    if args.threads < 1 or (args.limit is not None and args.limit < 1):
        raise InputError("--threads and --limit must be at least 1")
    import cv2
    import torch

    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    _check_choices(args)  # a bad option fails before the benchmark is read or a model loads
    layout = accuracy.open_benchmark(args.bench, args.kitti, args.camera)
    methods = build_methods(args)
    accuracy.check_compare_names(list(methods), args.compare)  # a typo fails now, not later
    rows = {}
    for name, (fn, sem) in methods.items():
        rows[name] = accuracy.evaluate(layout, fn, args.limit, sem)
        print(f"{name}: EPE_all {rows[name]['EPE_all']:.3f}  Fl_all {rows[name]['Fl_all']:.2f}",
              flush=True)
    print()
    if args.out:
        _write_report(args, len(layout.pair_ids()[: args.limit]), layout.image_dir, rows)
    print(accuracy.report_text(rows, args.per_class, args.compare, args.by_magnitude))
    return 0
