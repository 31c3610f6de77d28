"""Train SemARFlow without supervision from a YAML config.

Examples:
  semarflow train training/configs/synth_cpu.yaml --out runs/synth
  semarflow train training/configs/kitti_final.yaml --set data.workers=8 --set run.amp=bf16
  semarflow train --resume runs/synth            # continue exactly where it stopped
  torchrun --nproc_per_node 4 -m semarflow_ros.cli train training/configs/kitti_final.yaml

The run directory gets config.yaml (resolved), train.log, metrics.jsonl, tb/ (TensorBoard)
and checkpoints/ (last.pt, best.pt in the semarflow checkpoint format, trainer state).
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", nargs="?", help="YAML config (see training/configs/)")
    parser.add_argument("--out", help="run directory (default runs/<name>-<time>)")
    parser.add_argument("--resume", metavar="DIR",
                        help="continue the run in DIR from its last checkpoint")
    parser.add_argument("--max-iters", type=int, default=None,
                        help="stop after this many iterations (the schedule still follows "
                             "optim.iters; change that with --set optim.iters=N)")
    parser.add_argument("--force", action="store_true",
                        help="with --out: move an earlier run in DIR aside (DIR.old-N) and "
                        "start a new one (without it, an existing run is refused)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a config key (YAML value); "
                        "repeatable, e.g. --set optim.batch_size=2")
    parser.add_argument("--dry-run", "--print-config", dest="dry_run", action="store_true",
                        help="print the resolved config, every key with where its value came "
                        "from (default / config file / --set) and the release switches, then "
                        "exit without creating anything")


def run(args: argparse.Namespace) -> int:
    from semarflow_core.errors import InputError
    from training.config import load_config
    from training.trainer import run_training

    if args.resume and args.config:
        raise InputError("give either CONFIG or --resume DIR, not both")
    if not args.resume and not args.config:
        raise InputError("a CONFIG file (or --resume DIR) is required")
    if args.max_iters is not None and args.max_iters < 0:
        raise InputError("--max-iters must be >= 0")
    if args.force and args.resume:
        raise InputError("--force starts a new run (moving an earlier one aside); it cannot "
                         "be combined with --resume")
    if args.dry_run:
        from pathlib import Path

        from training.config_report import report

        print(report(Path(args.resume) / "config.yaml" if args.resume else args.config,
                     args.overrides))
        return 0
    cfg = None if args.resume else load_config(args.config, args.overrides)
    result = run_training(cfg, out=args.out, resume=args.resume, max_iters=args.max_iters,
                          overrides=args.overrides if args.resume else None, force=args.force)
    import os

    if int(os.environ.get("RANK", "0")) != 0:
        return 0
    val = result["validation"]
    summary = " ".join(f"{k}={v:.4g}" for k, v in val.items() if k.endswith(("EPE_all", "Fl_all")))
    print(f"run {result['run_dir']}: {result['iteration']} iterations {summary}".rstrip())
    return 0
