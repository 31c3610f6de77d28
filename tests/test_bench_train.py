"""benchmarks/bench_train.py runs against the current trainer (it once broke silently when
a Trainer attribute was renamed) and its channels-last comparison reports both formats."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_train.py"


def test_bench_train_reports_every_pass_for_both_memory_formats():
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--size", "64x128", "--batch", "1", "--iters", "1",
         "--warmup", "0", "--threads", "1", "--device", "cpu", "--compare-channels-last",
         "--json"],
        capture_output=True, text=True, timeout=600, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    passes = ("first_pass", "ar_pass", "sem_pass", "backward")
    for timings in (res, res["channels_last"]):
        assert all(timings[k] > 0 for k in passes)  # every pass of an iteration ran
        assert timings["total"] >= sum(timings[k] for k in passes) * 0.99
    assert res["channels_last_ratio"] > 0
