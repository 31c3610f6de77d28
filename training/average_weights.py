"""The mean of the weights of several checkpoints of one model (checkpoint averaging).

    python -m training.average_weights A.pt B.pt [...] --out MEAN.pt

At a high learning rate consecutive checkpoints of one run scatter around the run's
trend; their mean is often better than each (docs/history.md, "Weight averaging"; the
trainer's running form of it is `optim.ema_decay`). Sources are our checkpoints or
long-run snapshots (`training.run_snapshot`'s model_fp16.pt, which hold one iteration's
weights in fp16); all must be the same model. The mean is taken in fp32 and written in our
checkpoint format, with the sources and their iterations in its metadata
(``averaged_from``; ``iteration`` is the newest's) and otherwise the metadata of the newest
full checkpoint among them (its ``input_size``, say); an existing OUT is
refused without --force, and OUT must not be one of the sources.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import torch

from semarflow_core.checkpoint import (
    Checkpoint,
    checkpoint_from_payload,
    safe_torch_load,
    save_checkpoint,
)
from semarflow_core.errors import CheckpointError, InputError
from semarflow_core.model import ModelConfig
from training.run_snapshot import is_snapshot


def load_weights(path: str | Path) -> Checkpoint:
    """One of our checkpoints, or a long-run snapshot as a checkpoint (its iteration in
    the metadata). The file is read once."""
    path = Path(path)
    obj = safe_torch_load(path)
    if not is_snapshot(obj):
        return checkpoint_from_payload(obj, path)
    return Checkpoint(ModelConfig.from_dict(obj["model_config"]),
                      {k: v.float() if v.is_floating_point() else v
                       for k, v in obj["model"].items()},
                      {"iteration": int(obj["iteration"]), "snapshot": True})


def average(sources: list[Checkpoint]) -> dict[str, torch.Tensor]:
    """The element-wise fp32 mean of the floating-point tensors (others from the first)."""
    if len(sources) < 2:
        raise InputError("averaging needs at least two checkpoints")
    config = sources[0].config
    for ck in sources[1:]:
        if ck.config != config:
            raise InputError(f"cannot average a {ck.config} checkpoint with a {config} one")
    out = {}
    for name, first in sources[0].state_dict.items():
        if first.is_floating_point():
            out[name] = sum(ck.state_dict[name].float() for ck in sources) / len(sources)
        else:
            out[name] = first
    return out


def average_files(paths: list[Path], out: Path, force: bool = False) -> Path:
    """Write the mean of the checkpoints at `paths` to `out` (see the module docstring)."""
    if any(out.resolve() == p.resolve() for p in paths if p.exists()):
        raise InputError(f"{out}: is one of the sources; write the mean elsewhere")
    if out.exists() and not force:
        raise InputError(f"{out}: exists (pass --force to replace it)")
    sources = [load_weights(p) for p in paths]
    # the newest full checkpoint's metadata (input_size, config_name, ...): snapshots have none
    full = [ck for ck in sources if not ck.metadata.get("snapshot")] or sources
    newest = max(full, key=lambda ck: ck.metadata.get("iteration", -1))
    meta: dict[str, Any] = {k: v for k, v in newest.metadata.items()
                            if k not in ("validation", "best", "weights", "snapshot")}
    meta["iteration"] = max(ck.metadata.get("iteration", -1) for ck in sources)
    meta["averaged_from"] = [{"file": p.name, "iteration": ck.metadata.get("iteration"),
                              "fp16_snapshot": bool(ck.metadata.get("snapshot"))}
                             for p, ck in zip(paths, sources, strict=True)]
    meta["weights"] = {"mean_of_iterations": [s["iteration"] for s in meta["averaged_from"]]}
    return save_checkpoint(out, sources[0].config, average(sources), meta)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sources", type=Path, nargs="+", help="checkpoints or run snapshots")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--force", action="store_true", help="replace an existing --out")
    args = ap.parse_args(argv)
    try:
        path = average_files(args.sources, args.out, args.force)
    except (InputError, CheckpointError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}: the mean of {len(args.sources)} checkpoints")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
