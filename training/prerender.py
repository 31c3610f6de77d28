"""Render a run's synthetic training pairs into its cache ahead of the trainer.

Rendering costs about 0.6 s per 256 x 832 pair on one core; the trainer renders a missing
pair in its loader when it first needs it. Started beside a run (one process per spare
core), this renders the pairs in the order the run will ask for them, from its current
iteration on, so the loader only reads the cache. docs/training.md, "The long run".

    python -m training.prerender RUN_OR_CONFIG [--ahead 20000] [--worker 0 --workers 1]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from semarflow_core.errors import SemarflowError
from training.config import load_config
from training.datasets import SyntheticPairs, build_dataset
from training.train_stream import TrainView


def _iteration(run_dir: Path) -> int:
    """The run's last logged iteration (0 for a config or a new run)."""
    log = run_dir / "metrics.jsonl"
    if not log.is_file():
        return 0
    last = 0
    for line in log.read_text().splitlines():
        try:
            last = max(last, int(json.loads(line).get("iteration", 0)))
        except (ValueError, AttributeError):
            continue
    return last


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a run directory (its config.yaml) or a config file")
    ap.add_argument("--ahead", type=int, default=20000, help="samples to render ahead")
    ap.add_argument("--worker", type=int, default=0, help="this process's index")
    ap.add_argument("--workers", type=int, default=1, help="processes sharing the work")
    args = ap.parse_args(argv)
    try:
        is_run = args.run.is_dir()
        cfg = load_config(args.run / "config.yaml" if is_run else args.run)
        start = _iteration(args.run) if is_run else 0
        size = tuple(int(v) for v in cfg["data"]["size"])
        stages = sorted(cfg["data"]["stages"], key=lambda s: int(s.get("start", 0)))
        st = max(i for i, s in enumerate(stages) if start >= int(s.get("start", 0)))
        ds = build_dataset(stages[st]["dataset"], size, "optional")
    except (SemarflowError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not isinstance(ds, SyntheticPairs) or ds.cache_dir is None:
        print("error: the run's training set is not a cached synthetic dataset", file=sys.stderr)
        return 2
    view = TrainView(ds, seed=int(cfg["seed"]) * 7919 + st)  # the trainer's stream
    batch = int(cfg["optim"]["batch_size"])
    first = (start - int(stages[st].get("start", 0))) * batch
    t0 = time.perf_counter()
    counters = range(first + args.worker, first + args.ahead, args.workers)
    for done, n in enumerate(counters, 1):
        ds.ensure_cached(view.index_of(n))
        if done % 100 == 0:
            print(f"{done} samples from counter {first} ({time.perf_counter() - t0:.0f} s)",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
