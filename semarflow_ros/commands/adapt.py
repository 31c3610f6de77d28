"""Adapt the model to your own camera without labels: bags in, a better checkpoint out.

  semarflow adapt drive1.mcap drive2.mcap drive3.mcap --out runs/my_camera
  semarflow adapt drive*.mcap --out runs/my_camera --val-bag heldout.mcap --max-iters 600

1. converts the bags like `semarflow bag2dataset` into RUN/data/train and RUN/data/val
   (held-out bags: --val-bag, else a share of the bags; resumable);
2. fine-tunes the bundled model (or --checkpoint) with the paper's unsupervised passes
   (census loss + forward-backward occlusion, AR pass, semantic augmentation), recipe
   training/configs/adapt.yaml, bf16 on CPUs with AMX, or on CUDA, with a progress bar
   and TensorBoard logs in RUN/tb;
3. validates without ground truth on the held-out bags (census error of the warped second
   frame on pixels passing the forward-backward check, and the passing fraction; EPE / Fl
   beside where a bag has /ground_truth/flow) and keeps the best as
   RUN/checkpoints/best.pt, which `flow_node` (parameter checkpoint) and `infer` load.
Running the same command again continues the run; a finished run says so. See
docs/training.md, "Adapting to your camera".
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import training
from semarflow_core.sync import DEFAULT_SYNC_TOLERANCE_S

from . import add_label_format_argument, device_arg

RECIPE = Path(training.__file__).resolve().parent / "configs" / "adapt.yaml"
RUN_MARKER = "adapt.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bags", nargs="+", type=Path, metavar="BAG",
                        help="recordings of your camera (rosbag2 directory / MCAP, ROS 1 .bag)")
    parser.add_argument("--out", type=Path, required=True, metavar="RUN",
                        help="run directory (data, logs, checkpoints); rerun to continue")
    parser.add_argument("--val-bag", dest="val_bags", type=Path, action="append", default=[],
                        metavar="BAG", help="held-out bag for validation (repeatable; "
                        "default: a share of BAGs, see --val-fraction)")
    parser.add_argument("--val-fraction", type=float, default=0.2, metavar="F",
                        help="share of BAGs held out for validation without --val-bag")
    parser.add_argument("--image-topic", default="/camera/image_raw")
    parser.add_argument("--semantic-topic", default="/camera/semantic")
    add_label_format_argument(parser, help="label ids in the semantic topic (Cityscapes "
                              "trainIds or labelIds)")
    parser.add_argument("--gt-topic", default="/ground_truth/flow",
                        help="ground-truth flow topic of held-out bags, logged beside when present")
    parser.add_argument("--stride", type=int, default=1, metavar="K",
                        help="keep every K-th synchronized frame")
    parser.add_argument("--min-flow-px", type=float, default=0.0, metavar="X",
                        help="drop frames with mean motion below X px from the last kept one")
    parser.add_argument("--sync-tolerance", type=float, default=DEFAULT_SYNC_TOLERANCE_S,
                        metavar="S",
                        help="largest image/semantic stamp difference paired (seconds)")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="start from this checkpoint (default: the bundled model)")
    parser.add_argument("--config", type=Path, default=RECIPE,
                        help="training recipe (default training/configs/adapt.yaml)")
    parser.add_argument("--device", type=device_arg, default=None, metavar="DEVICE",
                        help="auto, cpu, cuda or cuda:N (default: the recipe's run.device)")
    parser.add_argument("--max-iters", type=int, default=None,
                        help="stop after this many iterations (the schedule still follows "
                             "optim.iters; change that with --set optim.iters=N)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a recipe key (YAML value); "
                        "repeatable, e.g. --set optim.iters=600")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def _marker_data(args: argparse.Namespace) -> dict[str, Any]:
    """What identifies an adapt run: the bags and how they are read."""
    return {"bags": [str(b.resolve()) for b in args.bags],
            "val_bags": [str(b.resolve()) for b in args.val_bags],
            "val_fraction": args.val_fraction, "image_topic": args.image_topic,
            "semantic_topic": args.semantic_topic, "semantic_format": args.semantic_format,
            "stride": args.stride, "min_flow_px": args.min_flow_px}


def _claim_run_dir(run: Path, marker: dict[str, Any]) -> None:
    """Make `run` an adapt run of these bags, or check it already is one; never writes
    into a directory that holds anything else."""
    from semarflow_core.dataset_layout import write_json
    from semarflow_core.errors import InputError

    path = run / RUN_MARKER
    if path.is_file():
        try:
            previous = json.loads(path.read_text())
        except (OSError, ValueError):
            previous = None
        if previous != marker:
            raise InputError(f"{run}: an adapt run of other bags or options; give the same "
                             "bags and options to continue it, or a new --out")
        return
    if run.exists() and (not run.is_dir() or any(run.iterdir())):
        raise InputError(f"{run}: exists and is not an adapt run directory (no {RUN_MARKER});"
                         " give a new --out")
    run.mkdir(parents=True, exist_ok=True)
    write_json(path, marker)


def _check_inputs(args: argparse.Namespace, ckpt: Path, opts: Any) -> None:
    """Every bag opens and has the topics, and RUN neither is, holds nor lies in an input
    — before RUN is created (a typo in a bag or topic name leaves nothing behind)."""
    from bags.reader import BagReader
    from bags.to_dataset import require_topics
    from semarflow_core.fileutil import check_distinct, check_outputs

    check_distinct([*args.bags, *args.val_bags], "bag")  # one bag twice, or trained on
    for bag in [*args.bags, *args.val_bags]:                # and validated on at once
        with BagReader(bag) as reader:
            require_topics(reader, opts)
    check_outputs([*args.bags, *args.val_bags, ckpt, args.config], [args.out], kind="dir")


def _remove_if_unused(run: Path, created: bool) -> None:
    """Remove RUN after a refusal if this command created it and no checkpoint was saved
    in it (so the corrected command is not refused as "an adapt run of other bags")."""
    import shutil

    if created and run.is_dir() and _finished_iteration(run) is None:
        shutil.rmtree(run, ignore_errors=True)


def _finished_iteration(run: Path) -> int | None:
    """Iteration of the run's last checkpoint, or None before the first one."""
    from semarflow_core.checkpoint import load_checkpoint

    last = run / "checkpoints" / "last.pt"
    if not (run / "checkpoints" / "state_rank0.pt").is_file() or not last.is_file():
        return None
    return int(load_checkpoint(last).metadata.get("iteration", 0))


def run(args: argparse.Namespace) -> int:
    from bags.to_dataset import ConvertOptions
    from semarflow_core.bundled_model import check_bundled
    from semarflow_core.errors import InputError, SemarflowError
    from semarflow_core.estimator import DEFAULT_CHECKPOINT
    from semarflow_ros.adapt_data import prepare
    from training.config import load_config

    if args.max_iters is not None and args.max_iters < 0:
        raise InputError("--max-iters must be >= 0")
    if not 0.0 <= args.val_fraction < 1.0:
        raise InputError(f"--val-fraction must be in [0, 1), got {args.val_fraction}")
    ckpt = (args.checkpoint or check_bundled(DEFAULT_CHECKPOINT)).resolve()
    if not ckpt.is_file():
        raise InputError(f"{ckpt}: checkpoint not found")
    if not args.config.is_file():
        raise InputError(f"{args.config}: recipe not found")
    run_dir = args.out
    opts = ConvertOptions(image_topic=args.image_topic, semantic_topic=args.semantic_topic,
                          semantic_format=args.semantic_format, stride=args.stride,
                          min_flow_px=args.min_flow_px, sync_tolerance_s=args.sync_tolerance)
    _check_inputs(args, ckpt, opts)
    overrides = list(args.overrides)
    if args.device:
        overrides.append(f"run.device={args.device}")
    if args.no_progress:
        overrides.append("run.progress=false")
    recipe = load_config(args.config, overrides)  # a bad --set value: refused, nothing made
    _recipe_paths(recipe, run_dir, run_dir)
    created = not run_dir.exists()
    _claim_run_dir(run_dir, _marker_data(args))
    try:
        data = prepare(args.bags, run_dir, opts, val_bags=args.val_bags,
                       val_fraction=args.val_fraction, gt_topic=args.gt_topic,
                       progress=not args.no_progress)
        for line in data.lines:
            print(line)
        done = _finished_iteration(run_dir)
        if done is None:  # a fresh run (or one stopped before its first checkpoint)
            result, cfg = _train_fresh(args, ckpt, recipe, data, overrides)
    except SemarflowError:
        _remove_if_unused(run_dir, created)  # a refusal leaves nothing behind
        raise
    if done is not None:
        cfg = load_config(run_dir / "config.yaml", overrides)
        target = args.max_iters if args.max_iters is not None else int(cfg["optim"]["iters"])
        if done >= target:
            print(f"{run_dir}: finished at iteration {done} of {target}; nothing to do "
                  f"(continue with --max-iters N or --set optim.iters=N). "
                  f"Model: {run_dir / 'checkpoints' / 'best.pt'}")
            return 0
        print(f"{run_dir}: continuing at iteration {done} of {target}")
        from training.trainer import run_training

        result = run_training(None, resume=run_dir, max_iters=args.max_iters,
                              overrides=overrides)
    _stamp_input_size(run_dir, [int(v) for v in cfg["data"]["size"]])
    _report(run_dir, result, cfg)
    return 0


def _train_fresh(args: argparse.Namespace, ckpt: Path, recipe: dict[str, Any], data: Any,
                 overrides: list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Start the run from `ckpt` on the converted bags; returns (result, config)."""
    from training.config import load_config
    from training.trainer import run_training

    paths = [f"model.init={ckpt}", *_recipe_paths(recipe, data.train_root, data.val_root)]
    cfg = load_config(args.config, paths + overrides)
    target = args.max_iters if args.max_iters is not None else int(cfg["optim"]["iters"])
    print(f"adapting {ckpt.name} on {len(data.train_bags)} bag(s), validating on "
          f"{len(data.val_bags)}: {target} iterations into {args.out}")
    return run_training(cfg, out=args.out, max_iters=args.max_iters), cfg


def _recipe_paths(cfg: dict[str, Any], train_root: Path, val_root: Path) -> list[str]:
    """`--set` overrides that point the recipe at the converted bags: the first stage's
    ``sequences`` dataset (itself, or a part of a ``concat`` mixture such as the synthetic
    anchor's) and the first validation set; a synthetic part without a cache directory
    gets the user's render cache (rendering costs about a second per pair, reused by
    every later run)."""
    from semarflow_core.errors import InputError

    stage = cfg["data"]["stages"][0]["dataset"]
    if stage.get("type") == "sequences":
        keys = {"data.stages.0.dataset.root": train_root.resolve()}
    elif stage.get("type") == "concat":
        keys, has_root = {}, False
        for i, part in enumerate(stage.get("datasets") or []):
            prefix = f"data.stages.0.dataset.datasets.{i}"
            if part.get("type") == "sequences" and not has_root:
                keys[f"{prefix}.root"], has_root = train_root.resolve(), True
            elif part.get("type") == "synthetic" and not part.get("cache_dir"):
                keys[f"{prefix}.cache_dir"] = synth_cache_dir()
        if not has_root:
            raise InputError("the adapt recipe's data.stages.0 concat has no 'sequences' part "
                             "for the converted bags")
    else:
        raise InputError("the adapt recipe's data.stages.0.dataset must be 'sequences' or a "
                         f"'concat' holding one, got {stage.get('type')!r}")
    keys["data.val.0.root"] = val_root.resolve()
    return [f"{k}={v}" for k, v in keys.items()]


def synth_cache_dir() -> Path:
    """Where `adapt` caches rendered synthetic pairs: `synth/` in the project's cache
    directory (semarflow_core.engines.cache: $SEMARFLOW_CACHE, else
    $XDG_CACHE_HOME/semarflow)."""
    from semarflow_core.engines.cache import cache_dir

    return cache_dir() / "synth"


def _stamp_input_size(run_dir: Path, size: list[int]) -> None:
    """Record the training size as the checkpoints' `input_size`, the network size that
    `flow_node`, `infer` and `replay` run a checkpoint at by default (the trainer's
    metadata names it `image_size` only)."""
    from semarflow_core.checkpoint import load_checkpoint, save_checkpoint

    for name in ("best.pt", "last.pt"):
        path = run_dir / "checkpoints" / name
        if not path.is_file():
            continue
        ckpt = load_checkpoint(path)
        if ckpt.metadata.get("input_size") != size:
            save_checkpoint(path, ckpt.config, ckpt.state_dict,
                            {**ckpt.metadata, "input_size": size})


def _report(run_dir: Path, result: dict[str, Any], cfg: dict[str, Any]) -> None:
    from semarflow_core.checkpoint import load_checkpoint

    best = run_dir / "checkpoints" / "best.pt"
    val = result["validation"]
    shown = " ".join(f"{k}={v:.4g}" for k, v in val.items()
                     if k.endswith(("census_fb", "fb_pass", "hidden_epe", "EPE_all", "Fl_all")))
    print(f"run {run_dir}: {result['iteration']} iterations {shown}".rstrip())
    start = _start_score(run_dir)
    if start:
        print("starting model: " + " ".join(f"{k}={v:.4g}" for k, v in start.items()))
    if best.is_file():
        meta = load_checkpoint(best).metadata
        picked = ", ".join(f"{k}={v:.4g}" for k, v in meta.get("best", {}).items())
        print(f"best.pt: iteration {meta.get('iteration')} ({picked}); run it with\n"
              f"  semarflow node --ros-args -p checkpoint:={best.resolve()}")


def _start_score(run_dir: Path) -> dict[str, float]:
    """The validation of the starting weights (iteration 0, run.val_at_start), if logged."""
    path = run_dir / "metrics.jsonl"
    if not path.is_file():
        return {}
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        if rec.get("iteration") == 0 and "validation" in rec:
            return {k: v for k, v in rec["validation"].items()
                    if k.endswith(("census_fb", "fb_pass", "hidden_epe", "EPE_all", "Fl_all"))}
    return {}
