"""A new training run never writes into an earlier one (docs/data_safety.md).

`semarflow train CONFIG --out RUN` used to restart an existing RUN at iteration 0,
overwrite its checkpoints and append to its `metrics.jsonl` and `train.log`, mixing two
runs. `claim_new_run_dir` runs before a new run starts: an earlier run with checkpoints
is refused with a pointer to `--resume`, or with `--force` moved to a new sibling
`RUN.old-N`; the logs of one that never saved a checkpoint (nothing to resume) are moved
there too, so every run's logs have strictly increasing iterations.

`lock_run_dir` holds an flock while a process trains in a run directory, so a second
`train` / `train --resume` of the same run is refused instead of logging every iteration
twice. The kernel drops the lock when its process dies, so a lock file left by a killed
run never blocks the next one.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import sys
from collections.abc import Iterator
from pathlib import Path

from semarflow_core.errors import InputError
from semarflow_core.fileutil import LockHeld, acquire_lock_file, release_lock_file

RUN_FILES = ("config.yaml", "train.log", "metrics.jsonl", "tb", "checkpoints")


def _has_checkpoint(run_dir: Path) -> bool:
    ckpts = run_dir / "checkpoints"
    return ckpts.is_dir() and any(p.suffix == ".pt" for p in ckpts.iterdir())


def claim_new_run_dir(run_dir: str | os.PathLike[str], force: bool = False) -> Path | None:
    """Make `run_dir` ready for a new run; returns where an earlier run was moved, if any.

    Only the trainer's own files (`RUN_FILES`) are moved; anything else in the folder
    (the converted data of `semarflow adapt`, say) stays. Acts on rank 0 only: the other
    ranks of a torchrun job share the folder and must not race it."""
    run = Path(run_dir)
    if int(os.environ.get("RANK", "0")) != 0:
        return None
    if run.exists() and not run.is_dir():
        raise InputError(f"{run}: exists and is not a directory")
    present = [run / n for n in RUN_FILES if (run / n).exists()]
    if not present:
        return None
    if _has_checkpoint(run) and not force:
        raise InputError(f"{run}: holds a training run already; continue it with `semarflow "
                         f"train --resume {run}`, or pass --force to move it to {run.name}.old-N "
                         "and start a new run there")
    archive = next(run.with_name(f"{run.name}.old-{n}") for n in itertools.count(1)
                   if not run.with_name(f"{run.name}.old-{n}").exists())
    archive.mkdir()
    for p in present:
        os.replace(p, archive / p.name)
    print(f"moved the earlier run in {run} to {archive}", file=sys.stderr, flush=True)
    return archive


def _lock_path(run: Path) -> Path:
    real = Path(os.path.realpath(run))
    return real.parent / f".{real.name}.lock"  # as fileutil.exclusive_output locks


@contextlib.contextmanager
def lock_run_dir(run_dir: str | os.PathLike[str]) -> Iterator[None]:
    """Hold an exclusive lock on `run_dir` (a hidden `.RUN.lock` beside it) while
    training; refuse (InputError) when another process holds it. Rank 0 only: the ranks
    of one torchrun job share the folder."""
    run = Path(run_dir)
    if int(os.environ.get("RANK", "0")) != 0:
        yield
        return
    lock = _lock_path(run)
    lock.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = acquire_lock_file(lock)
    except LockHeld as busy:
        pid = f" (pid {busy.holder})" if busy.holder else ""
        raise InputError(f"{run}: another process{pid} is training in this run directory "
                         "right now; wait for it or stop it first") from None
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        release_lock_file(lock, fd)
