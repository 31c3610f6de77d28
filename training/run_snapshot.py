"""A long training run carried between working stretches: a small committed snapshot.

``save RUN DEST`` writes DEST/model_fp16.pt (the run's current weights in fp16, its
iteration and best score; about 5 MB, loadable with ``weights_only=True``), and copies
the run's config.yaml, metrics.jsonl and train.log, replacing an earlier snapshot there.
``restore DEST RUN`` rebuilds a run directory from it, so that ``semarflow train --resume
RUN`` continues at the saved iteration on the same schedule (no learning-rate restart);
Adam's moments and the occluder cache start empty (they refill in a few iterations).
A run that averages its weights (``optim.ema_decay``) carries the average, not the raw
weights (one fp16 copy of the network fits the size limit): the restored run continues
from the averaged weights, and its average starts again from them.
docs/training.md, "The long run".

    python -m training.run_snapshot save runs/synth_v2 snapshots/long_run
    python -m training.run_snapshot restore snapshots/long_run runs/synth_v2
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import torch

from semarflow_core.checkpoint import safe_torch_load
from semarflow_core.errors import CheckpointError, InputError
from semarflow_core.fileutil import atomic_write

SNAPSHOT = "model_fp16.pt"
CARRIED = ("config.yaml", "metrics.jsonl", "train.log")


def _carried_weights(state: dict) -> dict[str, torch.Tensor]:
    """The weights a snapshot carries: the moving average where the run keeps one (what it
    exports; one copy fits the size limit), else the trained weights."""
    if "ema" not in state:
        return state["model"]
    return {k.removeprefix("module."): v for k, v in state["ema"].items()
            if k.startswith("module.")}


def is_snapshot(obj: object) -> bool:
    """Whether a loaded file is a snapshot written by `save_snapshot`."""
    return isinstance(obj, dict) and bool(obj.get("partial")) and "model" in obj


def save_snapshot(run_dir: str | Path, dest: str | Path) -> Path:
    """Write the snapshot of `run_dir`'s latest trainer state into `dest`."""
    run_dir, dest = Path(run_dir), Path(dest)
    state_path = run_dir / "checkpoints" / "state_rank0.pt"
    if not state_path.is_file():
        raise InputError(f"{state_path}: missing (a run directory with a saved state expected)")
    if dest.resolve() == run_dir.resolve():
        raise InputError("the snapshot folder must not be the run directory itself")
    st = torch.load(state_path, map_location="cpu", weights_only=True)
    snap = {"version": st["version"], "iteration": int(st["iteration"]), "best": st["best"],
            "world_size": 1, "rank": 0, "partial": True, "model_config": st["model_config"],
            "weights": "ema" if "ema" in st else "trained",
            "model": {k: (v.half() if v.is_floating_point() else v)
                      for k, v in _carried_weights(st).items()}}
    dest.mkdir(parents=True, exist_ok=True)
    with atomic_write(dest / SNAPSHOT) as tmp:
        torch.save(snap, tmp)
    for name in CARRIED:
        if (run_dir / name).is_file():
            with atomic_write(dest / name) as tmp:
                shutil.copyfile(run_dir / name, tmp)
    return dest / SNAPSHOT


def restore_snapshot(src: str | Path, run_dir: str | Path) -> int:
    """Rebuild `run_dir` from snapshot folder `src`; returns the iteration it continues at.
    Refuses an existing run directory (it would mix two runs)."""
    src, run_dir = Path(src), Path(run_dir)
    if not (src / SNAPSHOT).is_file() or not (src / "config.yaml").is_file():
        raise InputError(f"{src}: not a run snapshot ({SNAPSHOT} and config.yaml expected)")
    if run_dir.exists():
        raise InputError(f"{run_dir}: exists; resume it with `semarflow train --resume "
                         f"{run_dir}` or restore into a new directory")
    snap = safe_torch_load(src / SNAPSHOT)  # truncated or foreign: a CheckpointError
    if not is_snapshot(snap):
        raise CheckpointError(f"{src / SNAPSHOT}: not a run snapshot")
    tmp_dir = run_dir.with_name(run_dir.name + ".restoring")
    shutil.rmtree(tmp_dir, ignore_errors=True)
    (tmp_dir / "checkpoints").mkdir(parents=True)
    for name in CARRIED:
        if (src / name).is_file():
            shutil.copyfile(src / name, tmp_dir / name)
    torch.save(snap, tmp_dir / "checkpoints" / "state_rank0.pt")
    tmp_dir.rename(run_dir)
    return int(snap["iteration"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("save", help="snapshot RUN into DEST")
    s.add_argument("run")
    s.add_argument("dest")
    r = sub.add_parser("restore", help="rebuild RUN from snapshot SRC")
    r.add_argument("src")
    r.add_argument("run")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "save":
            path = save_snapshot(args.run, args.dest)
            print(f"snapshot {path} ({path.stat().st_size / 2**20:.1f} MiB)")
        else:
            it = restore_snapshot(args.src, args.run)
            print(f"restored {args.run} at iteration {it}: continue with "
                  f"`semarflow train --resume {args.run}`")
    except (InputError, CheckpointError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
