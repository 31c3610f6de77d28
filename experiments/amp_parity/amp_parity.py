"""Does bf16 autocast train like fp32? Two runs of one recipe with the same seed.

Runs `semarflow train` twice on the same config, seed and data stream (the synthetic
stream is a function of the sample counter, so both runs see identical batches), once
with `run.amp=none` (fp32) and once with `run.amp=bf16`, then compares them:

- training losses per window of iterations (paired by iteration: the difference of the
  window means against twice its standard error, i.e. "within noise");
- the validation metrics at every validation step (relative difference of EPE / Fl);
- seconds per iteration of each.

Both runs start from the config's `model.init`, copied to WORK/init.pt before the first
run (the bundled model can be replaced while the two run one after the other).

    python experiments/amp_parity/amp_parity.py --work runs/amp_check            # 300 iterations
    python experiments/amp_parity/amp_parity.py --work runs/amp_check --report-only

Re-running continues unfinished runs (`semarflow train --resume`). Prints a Markdown
table and writes WORK/report.json (docs/training.md, "Mixed precision").
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

from semarflow_core.fileutil import atomic_write

AMPS = ("none", "bf16")
LOSS_KEYS = ("loss/total", "loss/photo", "loss/supervised", "loss/ar", "loss/aug")


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--work", type=Path, required=True, help="working directory (reused)")
    p.add_argument("--config", default="training/configs/synth_v2.yaml")
    p.add_argument("--iters", type=int, default=300)
    p.add_argument("--size", default="128x384", help="render size HxW (no crop)")
    p.add_argument("--val-every", type=int, default=50)
    p.add_argument("--window", type=int, default=50, help="iterations per loss window")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--report-only", action="store_true")
    return p.parse_args()


def pinned_init(args: argparse.Namespace) -> Path | None:
    """The config's starting checkpoint (`model.init`), copied into WORK once, so that
    both runs start from the same weights even when the file at that path (e.g. the
    bundled model) is replaced between them; None for a config that starts from scratch."""
    from training.config import load_config

    init = (load_config(args.config).get("model") or {}).get("init")
    if not init:
        return None
    pinned = args.work / "init.pt"
    if not pinned.is_file():
        args.work.mkdir(parents=True, exist_ok=True)
        with atomic_write(pinned) as tmp:
            shutil.copyfile(init, tmp)
    return pinned


def run_one(args: argparse.Namespace, amp: str, init: Path | None) -> Path:
    """Train (or continue) the run of one precision from `init`; returns its directory."""
    out = args.work / ("fp32" if amp == "none" else amp)
    h, w = (int(v) for v in args.size.lower().split("x"))
    if (out / "checkpoints").is_dir():
        cmd = ["--resume", str(out)]
    else:
        cmd = [args.config, "--out", str(out)]
        for kv in (f"run.amp={amp}", f"optim.iters={args.iters}", f"data.size=[{h},{w}]",
                   "data.crop=null", "data.scale=[1.0,1.0]", f"run.val_every={args.val_every}",
                   f"run.ckpt_every={args.val_every}", f"run.keep_every={args.iters}",
                   "run.log_every=1", f"run.image_every={args.iters}",
                   f"run.threads={args.threads}",
                   *([f"model.init={init}"] if init else [])):
            cmd += ["--set", kv]
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads))
    log = args.work / f"{out.name}.log"
    args.work.mkdir(parents=True, exist_ok=True)
    print(f"training {out.name} ({log}) ...", flush=True)
    with open(log, "a") as fh:
        rc = subprocess.call([sys.executable, "-m", "semarflow_ros.cli", "train", *cmd],
                             stdout=fh, stderr=subprocess.STDOUT, env=env)
    if rc != 0:
        raise SystemExit(f"training {out.name} failed (exit {rc}); see {log}")
    return out


def read_metrics(run: Path) -> tuple[dict[int, dict], dict[int, dict]]:
    """(training rows by iteration, validation dicts by iteration) of a run."""
    train, val = {}, {}
    for line in (run / "metrics.jsonl").read_text().splitlines():
        row = json.loads(line)
        if "validation" in row:
            val[row["iteration"]] = row["validation"]
        else:
            train[row["iteration"]] = row
    return train, val


def window_stats(a: dict[int, dict], b: dict[int, dict], key: str, lo: int,
                 hi: int) -> dict | None:
    """Paired difference b - a of `key` over iterations lo < it <= hi."""
    its = [i for i in sorted(a) if lo < i <= hi and i in b and key in a[i] and key in b[i]]
    if len(its) < 3:
        return None
    d = [b[i][key] - a[i][key] for i in its]
    mean_a = sum(a[i][key] for i in its) / len(its)
    mean_d = sum(d) / len(d)
    sd = math.sqrt(sum((x - mean_d) ** 2 for x in d) / (len(d) - 1))
    se = sd / math.sqrt(len(d))
    return {"fp32": mean_a, "bf16": mean_a + mean_d, "diff": mean_d, "se": se,
            "within_noise": abs(mean_d) <= 2 * se, "n": len(its)}


def report(args: argparse.Namespace) -> dict:
    runs = {amp: args.work / ("fp32" if amp == "none" else amp) for amp in AMPS}
    (t32, v32), (t16, v16) = (read_metrics(runs[a]) for a in AMPS)
    last = min(max(t32), max(t16))
    windows = []
    for lo in range(0, last, args.window):
        hi = min(lo + args.window, last)
        row = {"iterations": f"{lo + 1}-{hi}"}
        for key in LOSS_KEYS:
            st = window_stats(t32, t16, key, lo, hi)
            if st is not None:
                row[key] = st
        windows.append(row)
    vals = []
    for it in sorted(set(v32) & set(v16)):
        row = {"iteration": it}
        for k in sorted(v32[it]):
            if k.endswith(("EPE_all", "Fl_all", "EPE_fg", "Fl_fg")):
                a, b = v32[it][k], v16[it][k]
                row[k] = {"fp32": a, "bf16": b, "rel": (b - a) / a if a else 0.0}
        vals.append(row)

    def s_per_it(t: dict[int, dict]) -> float:
        xs = [r["time/iteration"] for i, r in t.items() if i > 5 and "time/iteration" in r]
        return sorted(xs)[len(xs) // 2] if xs else float("nan")

    out = {"machine": platform.processor() or platform.machine(), "threads": args.threads,
           "iterations": last, "size": args.size, "config": args.config,
           "s_per_it": {"fp32": s_per_it(t32), "bf16": s_per_it(t16)},
           "loss_windows": windows, "validation": vals}
    with atomic_write(args.work / "report.json") as tmp:
        Path(tmp).write_text(json.dumps(out, indent=2))
    print(f"\n{last} iterations each, {args.size}, {args.threads} thread(s); median s/it "
          f"fp32 {out['s_per_it']['fp32']:.2f}, bf16 {out['s_per_it']['bf16']:.2f} "
          f"({out['s_per_it']['fp32'] / out['s_per_it']['bf16']:.2f}x)\n")
    print("| iterations | loss | fp32 | bf16 | bf16 - fp32 | 2 SE | within noise |")
    print("|---|---|---|---|---|---|---|")
    for row in windows:
        for key in LOSS_KEYS:
            if key in row:
                s = row[key]
                print(f"| {row['iterations']} | {key} | {s['fp32']:.4f} | {s['bf16']:.4f} | "
                      f"{s['diff']:+.4f} | {2 * s['se']:.4f} | "
                      f"{'yes' if s['within_noise'] else 'no'} |")
    print("\n| iteration | metric | fp32 | bf16 | relative |")
    print("|---|---|---|---|---|")
    for row in vals:
        for k, s in row.items():
            if k != "iteration":
                print(f"| {row['iteration']} | {k} | {s['fp32']:.3f} | {s['bf16']:.3f} | "
                      f"{100 * s['rel']:+.1f} % |")
    return out


def main() -> int:
    args = parse_args()
    if not args.report_only:
        init = pinned_init(args)
        for amp in AMPS:
            run_one(args, amp, init)
    report(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
