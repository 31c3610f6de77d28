"""The run's time budget and its outputs under ``--out``.

The device machine returns at most 8 files from its output folder, at most two folders
deep, and may cut a command off at its time limit; so every output is written atomically
(a cut-off run leaves the previous complete version, never a torn file), the script
writes 7 files in all (one slot spare for a temporary file left by a cut-off write), and
the whole state is rewritten every few seconds of the run.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from semarflow_core.fileutil import atomic_write

# every file the script leaves in --out (7; a reader finds them at these names)
REPORT_JSON = "report.json"
REPORT_MD = "report.md"
CHECKPOINT = "checkpoint_fp16.pt"  # our checkpoint format: score or infer with it
SNAPSHOT_DIR = "snapshot"  # training.run_snapshot's folder: restore it as a run
SNAPSHOT_FILES = ("model_fp16.pt", "config.yaml", "metrics.jsonl", "train.log")


class Deadline:
    """Seconds since the start and left until `minutes` have passed."""

    def __init__(self, minutes: float, start: float | None = None) -> None:
        self.start = time.monotonic() if start is None else float(start)
        self.total = float(minutes) * 60.0

    def elapsed(self) -> float:
        return time.monotonic() - self.start

    def left(self) -> float:
        return self.total - self.elapsed()


def log(msg: str) -> None:
    """One progress line on stdout (the device returns the tail of it), flushed."""
    print(f"[device_run] {msg}", flush=True)


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


class OutDir:
    """The output folder: atomic JSON / text writes and copies into it."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)

    def write_json(self, name: str, data: Any) -> Path:
        text = json.dumps(_json_safe(data), indent=1, allow_nan=False)
        return self.write_text(name, text + "\n")

    def write_text(self, name: str, text: str) -> Path:
        target = self.path / name
        with atomic_write(target) as tmp:
            tmp.write_text(text)
        return target

    def copy_in(self, src: Path, name: str) -> Path:
        target = self.path / name
        with atomic_write(target) as tmp:
            shutil.copyfile(src, tmp)
        return target


def fail_line(what: str, exc: BaseException) -> str:
    """A one-line record of a failed step (kept in the report; the run goes on)."""
    line = f"{what}: {type(exc).__name__}: {exc}".splitlines()[0][:400]
    print(f"[device_run] FAILED {line}", file=sys.stderr, flush=True)
    return line
