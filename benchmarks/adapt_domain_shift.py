"""Does `semarflow adapt` help on a camera the bundled model was not trained on?

"Your fleet", simulated: drives from the generator through another camera and light
(training.synth.CaptureDomain: focal length, mounting height and pitch, colour cast,
exposure, dusk), recorded as bags exactly as `semarflow synth --bag` writes them.
`--generator 3` renders the drives with generator 3's appearance (real-camera texture and
tone, docs/training.md), a look the bundled model's pre-training never saw; a WORK holds
one generator's data (a clear error otherwise).

1. renders training bags, held-out validation bags (ground truth inside, used only to
   log EPE beside the no-GT score) and held-out test drives with ground truth (KITTI
   benchmark layout) of that domain into WORK (skipped when already there);
2. scores the bundled model on the test drives (EPE / Fl, benchmarks/accuracy_synth_val.py's
   evaluation, each model at the network size it recommends, as the node runs it);
3. runs `semarflow adapt` on the training bags (held-out bags via --val-bag) for --minutes
   of wall-clock time, keeping a checkpoint and validating every --every iterations;
4. scores the checkpoints reached after 15, 30, 60 minutes (as given) and best.pt on the
   test drives, and checks whether the no-GT score ranks the checkpoints as EPE does
   (Spearman correlation over the validation steps, with the bundled model as step 0).

    python benchmarks/adapt_domain_shift.py --work runs/adapt_bench --minutes 15,30,60
    python benchmarks/adapt_domain_shift.py --work runs/adapt_bench --report-only

`--oracle` replaces step 3 by what labels would give: the same recipe supervised on
exact ground truth of the shifted domain itself (pairs rendered through its camera and
light, `semarflow train` with the synthetic set's `camera` option), no unsupervised term:
a ceiling for any no-GT adaptation within the same minutes.

    python benchmarks/adapt_domain_shift.py --work runs/adapt_bench --oracle --run-name oracle

Prints a Markdown table and writes WORK/report.json. Nothing else runs meanwhile for
honest minutes (docs/training.md, "Adapting to your camera").
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from accuracy_synth_val import evaluate

from semarflow_core.dataset_layout import FlowBenchmarkLayout, frame_name
from semarflow_core.fileutil import atomic_write
from training.nogt_validation import SCORE_KEYS
from training.synth import CaptureDomain

SEEDS = {"train": 500_000, "val": 510_000, "test": 520_000}  # outside synth's training
# and evaluation seeds (synth-val: 1,000,000..)


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--work", type=Path, required=True, help="working directory (reused)")
    p.add_argument("--minutes", default="15,30,60", help="checkpoints to score, comma list")
    p.add_argument("--every", type=int, default=10, help="keep + validate every N iterations")
    p.add_argument("--train-bags", type=int, default=8)
    p.add_argument("--val-bags", type=int, default=2)
    p.add_argument("--test-drives", type=int, default=6)
    p.add_argument("--length", type=int, default=40, help="frames per training / val bag")
    p.add_argument("--test-length", type=int, default=21, help="frames per test drive")
    p.add_argument("--size", default="256x832", help="camera image size HxW")
    p.add_argument("--focal-scale", type=float, default=0.7)
    p.add_argument("--camera-height", type=float, default=2.3)
    p.add_argument("--camera-pitch", type=float, default=5.0)
    p.add_argument("--color-cast", default="1.1,1.0,0.8")
    p.add_argument("--exposure", type=float, default=0.75)
    p.add_argument("--dusk", type=float, default=0.7)
    p.add_argument("--generator", type=int, choices=(1, 2, 3), default=1,
                   help="scene generator of the drives (default 1, as before the option)")
    p.add_argument("--jobs", type=int, default=2, help="render processes")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   help="extra `semarflow adapt --set` overrides")
    p.add_argument("--config", type=Path, default=None,
                   help="adapt recipe (default: the command's, training/configs/adapt.yaml)")
    p.add_argument("--run-name", default="run",
                   help="run directory under WORK; its report is WORK/report.json for "
                        "'run', WORK/report_<name>.json otherwise (compare recipes)")
    p.add_argument("--oracle", action="store_true",
                   help="instead of `semarflow adapt`, the ceiling: supervised-only "
                        "fine-tuning on ground-truth pairs of this very domain (its "
                        "generator, camera and light; seeds of their own) for --minutes, "
                        "scored the same way (validated on the held-out bags)")
    p.add_argument("--rescore-nogt", action="store_true",
                   help="recompute the no-GT scores of every kept checkpoint (cached), e.g. "
                        "for a run logged before a score existed")
    p.add_argument("--report-only", action="store_true",
                   help="score an existing WORK/run without training")
    return p.parse_args()


def domain_of(args: argparse.Namespace) -> CaptureDomain:
    return CaptureDomain(focal_scale=args.focal_scale, camera_height=args.camera_height,
                         pitch_deg=args.camera_pitch,
                         color_cast=tuple(float(v) for v in args.color_cast.split(",")),
                         exposure=args.exposure, dusk=args.dusk)


# ------------------------------------------------------------------------------ data
def _bag_job(path: str, seed: int, length: int, size: tuple[int, int], domain: dict,
             generator: int) -> str:
    from semarflow_ros.synth_bag import write_synth_bag

    write_synth_bag(Path(path), seed, length, size, False, False, None,
                    domain=CaptureDomain.from_dict(domain), generator=generator)
    return path


def _test_job(root: str, seed: int, first: int, length: int, size: tuple[int, int],
              domain: dict, generator: int) -> int:
    """Every second pair of a drive into the benchmark layout (ids first, first + 1, ...)."""
    from semarflow_core.flow_io import write_kitti_png
    from training.synth import render_sequence
    from training.synth.writers import write_png

    lay = FlowBenchmarkLayout(root)
    prev, n = None, 0
    for item in render_sequence(seed, length, size, with_flow=True,
                                domain=CaptureDomain.from_dict(domain), generator=generator):
        if prev is not None and item["index"] % 2 == 0:
            pid = frame_name(first + n)
            write_png(lay.image_path(pid, 10), prev["image"])
            write_png(lay.image_path(pid, 11), item["image"])
            write_png(lay.semantic_path(pid, 10), prev["semantic"])
            write_png(lay.semantic_path(pid, 11), item["semantic"])
            write_kitti_png(lay.flow_noc_path(pid), item["flow"], item["valid_noc"])
            write_png(lay.obj_map_path(pid), item["obj_map"])
            write_kitti_png(lay.flow_occ_path(pid), item["flow"], item["valid_occ"])
            n += 1
        prev = item
    return n


def driving_seeds(first: int, count: int, generator: int = 1,
                  min_speed: float = 3.0) -> list[int]:
    """The first `count` seeds from `first` whose ego vehicle drives (a fleet records
    while driving; a standing camera teaches flow nothing)."""
    from training.synth import generate_scene

    seeds, seed = [], first
    while len(seeds) < count:
        if generate_scene(seed, generator).ego.speed >= min_speed:
            seeds.append(seed)
        seed += 1
    return seeds


def check_work_generator(work: Path, generator: int) -> None:
    """Refuse a WORK whose data another generator rendered (WORK/generator.txt; a WORK
    from before the option holds generator 1's)."""
    marker = work / "generator.txt"
    if marker.is_file():
        have = int(marker.read_text().strip())
    elif (work / "bags").is_dir() or (work / "test").is_dir():
        have = 1
    else:
        marker.write_text(f"{generator}\n")
        return
    if have != generator:
        sys.exit(f"error: {work} holds drives of generator {have}, not {generator}; "
                 "use another --work")


def render_data(args: argparse.Namespace, domain: CaptureDomain) -> dict[str, list[Path]]:
    size = tuple(int(v) for v in args.size.split("x"))
    dom = domain.to_dict()
    check_work_generator(args.work, args.generator)
    jobs, bags = [], {"train": [], "val": []}
    for kind, count in (("train", args.train_bags), ("val", args.val_bags)):
        for seed in driving_seeds(SEEDS[kind], count, args.generator):
            path = args.work / "bags" / kind / f"drive_{seed}"
            bags[kind].append(path)
            if not path.exists():
                jobs.append((_bag_job, (str(path), seed, args.length, size, dom,
                                        args.generator)))
    test = args.work / "test"
    test_seeds = driving_seeds(SEEDS["test"], args.test_drives, args.generator)
    if not (test / "meta.json").is_file():
        per = (args.test_length - 1) // 2
        for i, seed in enumerate(test_seeds):
            jobs.append((_test_job, (str(test), seed, i * per, args.test_length, size, dom,
                                     args.generator)))
    if jobs:
        print(f"rendering {len(jobs)} drives ...", flush=True)
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for fut in [pool.submit(fn, *a) for fn, a in jobs]:
                fut.result()
        if not (test / "meta.json").is_file():
            FlowBenchmarkLayout(test).write_meta({"domain": dom, "size": list(size),
                                                  "generator": args.generator,
                                                  "seeds": test_seeds,
                                                  "pairs": "every second pair of each drive"})
    return bags


# ------------------------------------------------------------------------ adapting
def start_checkpoint(args: argparse.Namespace) -> Path:
    """The weights the run starts from, kept beside it (WORK/<run>_start.pt, a copy of the
    bundled model when the run began): step 0 of the report stays that model after the
    bundled file is replaced."""
    return args.work / f"{args.run_name}_start.pt"


def run_adapt(args: argparse.Namespace, bags: dict[str, list[Path]], minutes: float) -> None:
    import shutil

    from semarflow_core.estimator import DEFAULT_CHECKPOINT

    run = args.work / args.run_name
    start = start_checkpoint(args)
    if not start.is_file():
        shutil.copyfile(DEFAULT_CHECKPOINT, start)
    if args.oracle:
        cmd = oracle_command(args, run, start, prepare_oracle(args, bags))
    else:
        cmd = adapt_command(args, run, start, bags)
    log = args.work / ("adapt.log" if args.run_name == "run" else f"adapt_{args.run_name}.log")
    print(f"{'oracle' if args.oracle else 'adapting'} for {minutes:g} min (log: {log}) ...",
          flush=True)
    _run_for(cmd, run, log, minutes)


def adapt_command(args: argparse.Namespace, run: Path, start: Path,
                  bags: dict[str, list[Path]]) -> list[str]:
    """`semarflow adapt` on the training bags, validated on the held-out ones."""
    cmd = [sys.executable, "-m", "semarflow_ros.cli", "adapt", *map(str, bags["train"]),
           "--checkpoint", str(start),
           *[a for b in bags["val"] for a in ("--val-bag", str(b))], "--out", str(run),
           "--max-iters", "100000", "--no-progress"]
    if args.config is not None:
        cmd += ["--config", str(args.config)]
    return cmd + _run_sets(args)


def _run_sets(args: argparse.Namespace) -> list[str]:
    """The `--set`s both training commands share: a long target, a kept checkpoint and a
    validation every --every iterations, then the user's overrides."""
    sets = ["optim.iters=100000", f"run.ckpt_every={args.every}",
            f"run.keep_every={args.every}", f"run.val_every={args.every}", *args.overrides]
    return [a for s in sets for a in ("--set", s)]


def _run_for(cmd: list[str], run: Path, log: Path, minutes: float) -> None:
    """Run the training command for `minutes` of training (from its config.yaml), then stop
    it cleanly; the kept checkpoints are what gets scored."""
    with open(log, "a") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)
        start = time.monotonic()
        while proc.poll() is None:
            cfg = run / "config.yaml"  # written right before the first iteration
            began = cfg.is_file() and cfg.stat().st_mtime
            if began and time.time() - began > minutes * 60 + 30:
                # SIGTERM, not SIGINT: a job started with `&` from a script inherits an
                # ignored SIGINT, so Python never raises KeyboardInterrupt for it; the CLI
                # turns SIGTERM into the same clean stop (checkpoints kept)
                proc.send_signal(signal.SIGTERM)
                proc.wait(600)
                break
            if time.monotonic() - start > minutes * 60 + 3600:
                proc.kill()
                raise SystemExit("error: adapt did not start training within an hour")
            time.sleep(5)
    if not list((run / "checkpoints").glob("iter_*.pt")):
        raise SystemExit(f"error: adapt produced no checkpoints; see {log}")


ORACLE_SEED = 300_000  # the oracle's training pairs: outside every other seed block here
ORACLE_PAIRS = 600


def oracle_command(args: argparse.Namespace, run: Path, start: Path, val_root: Path
                   ) -> list[str]:
    """`semarflow train` of the adapt recipe, supervised only, on ground-truth pairs of the
    benchmark's own domain (generator, camera and light), validated on the held-out bags."""
    dom = domain_of(args).to_dict()
    dataset = {"type": "synthetic", "generator": args.generator, "num_pairs": ORACLE_PAIRS,
               "seed_offset": ORACLE_SEED, "camera": dom,
               "cache_dir": str((args.work / "oracle_cache").resolve())}
    cmd = [sys.executable, "-m", "semarflow_ros.cli", "train",
           str(Path(__file__).resolve().parents[1] / "training/configs/adapt.yaml"),
           "--out", str(run), "--set", f"model.init={start}",
           "--set", f"data.stages.0.dataset={json.dumps(dataset)}",
           "--set", f"data.val.0.root={val_root.resolve()}",
           "--set", "loss.supervised.weight=1", "--set", "loss.photometric.weight=0",
           "--set", "ar.enabled=false", "--set", "sem_aug.enabled=false",
           "--set", "run.progress=false"]
    return cmd + _run_sets(args)


def prepare_oracle(args: argparse.Namespace, bags: dict[str, list[Path]]) -> Path:
    """The held-out bags converted (with their ground truth) for the oracle's validation,
    exactly as `semarflow adapt` converts them; returns their root."""
    from bags.to_dataset import ConvertOptions
    from semarflow_ros.adapt_data import prepare

    # prepare() converts training bags too; one is enough (the oracle does not train on it)
    data = prepare(bags["train"][:1], args.work / args.run_name, ConvertOptions(),
                   val_bags=bags["val"], progress=False)
    return data.val_root


# ------------------------------------------------------------------------- scoring
def score(ckpt: Path | None, test: Path) -> dict:
    """EPE / Fl of a checkpoint (None = bundled) on the test drives: PyTorch, fp32, at the
    network size the checkpoint recommends (`input_size` in its metadata), as the node runs it."""
    from semarflow_core.estimator import FlowEstimator

    est = FlowEstimator(checkpoint=ckpt, device="cpu", precision="fp32", input_size=None,
                        engine="torch")
    res = evaluate(FlowBenchmarkLayout(test),
                   lambda i1, i2, s1, s2: est.estimate(i1, i2, s1, s2).forward)
    return {k: res[k] for k in ("EPE_all", "Fl_all", "EPE_noc", "Fl_noc", "pairs")}


def nogt_scorer(run: Path):
    """A function checkpoint path -> the no-GT scores (and GT EPE) of that model on the
    run's held-out bags, as its validation measures them (first validation set, its
    run.val_max_pairs)."""
    import torch

    from semarflow_core.checkpoint import load_checkpoint
    from semarflow_core.model import one_hot_labels
    from training.config import load_config
    from training.nogt_validation import build_nogt_dataset, evaluate_nogt

    cfg = load_config(run / "config.yaml")
    spec = dict(cfg["data"]["val"][0])
    spec.pop("name", None)
    ds = build_nogt_dataset(spec, tuple(cfg["data"]["size"]))
    limit = int(cfg["run"]["val_max_pairs"])
    return lambda path: evaluate_nogt(load_checkpoint(path).build_model(), ds,
                                      torch.device("cpu"), one_hot_labels, limit=limit)


def rescore_nogt(run: Path, start: Path) -> dict[int, dict]:
    """The no-GT scores of every kept checkpoint (and the starting model, step 0) on the
    held-out bags, recomputed with the current `evaluate_nogt` (a run logged before a score
    existed gets it too); cached in RUN/nogt_rescored.json."""
    cache = run / "nogt_rescored.json"
    done = {int(k): v for k, v in json.loads(cache.read_text()).items()} if cache.is_file() else {}
    scorer = nogt_scorer(run)
    ckpts = {0: start,
             **{int(p.stem.split("_")[1]): p for p in run.glob("checkpoints/iter_*.pt")}}
    for it, path in sorted(ckpts.items()):
        if it in done:
            continue
        done[it] = scorer(path)
        with atomic_write(cache) as tmp:
            tmp.write_text(json.dumps(done, indent=1))
    return done


def report(args: argparse.Namespace, marks: list[float]) -> dict:
    from scipy.stats import spearmanr

    from semarflow_core.checkpoint import load_checkpoint
    from training.config import load_config

    run, test = args.work / args.run_name, args.work / "test"
    t0 = (run / "config.yaml").stat().st_mtime
    kept = sorted(run.glob("checkpoints/iter_*.pt"))
    elapsed = {int(p.stem.split("_")[1]): p.stat().st_mtime - t0 for p in kept}
    print(f"scoring the bundled model and {len(kept)} checkpoints on {test} ...", flush=True)
    cache = run / "test_scores.json"  # by checkpoint content: a rerun scores only new ones
    scores = json.loads(cache.read_text()) if cache.is_file() else {}

    def cached_score(ckpt: Path) -> dict:
        key = hashlib.sha1(ckpt.read_bytes()).hexdigest()
        if key not in scores:
            scores[key] = score(ckpt, test)
            with atomic_write(cache) as tmp:
                tmp.write_text(json.dumps(scores, indent=1))
        return scores[key]

    start = start_checkpoint(args)
    if not start.is_file():  # a run from before the copy was kept: its model.init
        start = Path(load_config(run / "config.yaml")["model"]["init"])
    rows = {0: {"minutes": 0.0, **cached_score(start)}}
    for p in kept:
        it = int(p.stem.split("_")[1])
        rows[it] = {"minutes": elapsed[it] / 60, **cached_score(p)}
    vals = {}
    for line in (run / "metrics.jsonl").read_text().splitlines():
        rec = json.loads(line)
        if "validation" in rec:
            vals[rec["iteration"]] = {k.split("/", 1)[1]: v for k, v in rec["validation"].items()}
    if 0 not in vals:  # a recipe without run.val_at_start
        vals[0] = nogt_scorer(run)(start)
    if args.rescore_nogt:
        for it, res in rescore_nogt(run, start).items():
            vals.setdefault(it, {}).update({k: res[k] for k in SCORE_KEYS})
    steps = sorted(set(vals) & set(rows))
    nogt = [vals[s]["census_fb"] for s in steps]
    rho_test = spearmanr(nogt, [rows[s]["EPE_all"] for s in steps]).statistic
    # every no-GT score against test EPE (fb_pass negated: higher is better)
    rho_by_score = {k: float(spearmanr([vals[s][k] * (-1 if k == "fb_pass" else 1)
                                        for s in steps],
                                       [rows[s]["EPE_all"] for s in steps]).statistic)
                    for k in SCORE_KEYS if all(k in vals[s] for s in steps)}
    rho_val = (spearmanr(nogt, [vals[s]["EPE_all"] for s in steps]).statistic
               if all("EPE_all" in vals[s] for s in steps) else None)
    best_meta = load_checkpoint(run / "checkpoints" / "best.pt").metadata
    best_it = int(best_meta["iteration"])
    best_epe = min(r["EPE_all"] for r in rows.values())  # the starting model included
    base = rows[0]
    at = {}
    for m in marks:
        its = [it for it in rows if it and rows[it]["minutes"] <= m * 1.02]
        if its:
            it = max(its)
            at[f"{m:g} min"] = {"iteration": it, "s_per_it": rows[it]["minutes"] * 60 / it,
                                **rows[it], "EPE_change_pct": 100 * (rows[it]["EPE_all"] /
                                                                     base["EPE_all"] - 1)}
    out = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "load_avg_at_report": os.getloadavg()},
        "domain": domain_of(args).to_dict(), "generator": args.generator,
        "recipe": str(args.config or "adapt.yaml"),
        "bundled": base, "after": at,
        "best_pt": {"iteration": best_it, **rows.get(best_it, {}),
                    "picked_by": best_meta.get("best"),
                    "EPE_vs_best_checkpoint_pct": 100 * (rows[best_it]["EPE_all"] / best_epe - 1)
                    if best_it in rows else None},
        "spearman_nogt_vs_test_EPE": rho_test, "spearman_nogt_vs_val_EPE": rho_val,
        "spearman_by_score_vs_test_EPE": rho_by_score,
        "steps": [{"iteration": s, "census_fb": vals[s]["census_fb"],
                   "fb_pass": vals[s]["fb_pass"], "hidden_epe": vals[s].get("hidden_epe"),
                   "val_EPE": vals[s].get("EPE_all"),
                   "test_EPE": rows[s]["EPE_all"], "minutes": rows[s]["minutes"]}
                  for s in steps],
    }
    name = "report.json" if args.run_name == "run" else f"report_{args.run_name}.json"
    with atomic_write(args.work / name) as tmp:
        tmp.write_text(json.dumps(out, indent=2))
    print("\n| model | minutes | iterations | s/it | EPE_all | Fl_all | EPE change |")
    print("|---|---|---|---|---|---|---|")
    print(f"| bundled | 0 | 0 | - | {base['EPE_all']:.2f} | {base['Fl_all']:.2f} | - |")
    for name, r in at.items():
        print(f"| adapt {name} | {r['minutes']:.1f} | {r['iteration']} | {r['s_per_it']:.1f} | "
              f"{r['EPE_all']:.2f} | {r['Fl_all']:.2f} | {r['EPE_change_pct']:+.1f} % |")
    b = out["best_pt"]
    if b["EPE_vs_best_checkpoint_pct"] is not None:
        print(f"| best.pt (no-GT pick) | {b['minutes']:.1f} | {best_it} | - | "
              f"{b['EPE_all']:.2f} | {b['Fl_all']:.2f} | "
              f"{b['EPE_vs_best_checkpoint_pct']:+.1f} % vs the best checkpoint by EPE |")
    print(f"\nSpearman(no-GT census_fb, test EPE) over {len(steps)} validation steps: "
          f"{rho_test:.3f}" + (f"; vs held-out-bag EPE: {rho_val:.3f}" if rho_val is not None
                                else ""))
    if rho_by_score:
        print("Spearman of each no-GT score vs test EPE: " +
              ", ".join(f"{k} {v:.3f}" for k, v in rho_by_score.items()))
    return out


def main() -> int:
    args = parse_args()
    marks = [float(v) for v in args.minutes.split(",")]
    args.work.mkdir(parents=True, exist_ok=True)
    bags = render_data(args, domain_of(args))
    if not args.report_only and not (args.work / args.run_name / "checkpoints").is_dir():
        run_adapt(args, bags, max(marks))
    report(args, marks)
    return 0


if __name__ == "__main__":
    sys.exit(main())
