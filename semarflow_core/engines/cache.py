"""On-disk cache of exported models, keyed by checkpoint weights, network size and graph
version, so a restarted node does not pay the export again (docs/node.md, "Engines").

Location: $SEMARFLOW_CACHE if set, else $XDG_CACHE_HOME/semarflow, else
~/.cache/semarflow. Layout:
  onnx/semarflow-<variant>-<H>x<W>-<key>.onnx            ONNX export (ONNX Runtime, OpenVINO)
  openvino/semarflow-<variant>-<H>x<W>-<key>.xml/.bin    OpenVINO IR with the pre-processing
  openvino/compiled/                                     OpenVINO's own CACHE_DIR (compiled blobs
                                                         per IR, precision and thread count)
Every entry is written under a temporary name and renamed into place, so a killed export
never leaves a half-written model that a later run would load. The cache stays bounded:
after a new entry is written, only the KEEP most recently used models of its kind (and
KEEP_COMPILED compiled networks) are kept; an evicted model is simply exported again.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from pathlib import Path

from semarflow_core.checkpoint import Checkpoint
from semarflow_core.fileutil import atomic_write

# bump when the exported graph changes (model code, export wrapper, pre-processing)
GRAPH_VERSION = 5
KEEP = 16
KEEP_COMPILED = 32


def cache_dir() -> Path:
    """$SEMARFLOW_CACHE, else $XDG_CACHE_HOME/semarflow, else ~/.cache/semarflow."""
    env = os.environ.get("SEMARFLOW_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "semarflow"


def model_key(ckpt: Checkpoint, size: tuple[int, int]) -> str:
    """16 hex digits of a SHA-256 over config, size, graph version and every weight."""
    digest = hashlib.sha256(repr((ckpt.config.to_dict(), tuple(size), GRAPH_VERSION)).encode())
    for name in sorted(ckpt.state_dict):
        digest.update(name.encode())
        digest.update(ckpt.state_dict[name].detach().float().cpu().numpy().tobytes())
    return digest.hexdigest()[:16]


def stem(ckpt: Checkpoint, size: tuple[int, int]) -> str:
    return f"semarflow-{ckpt.config.name}-{size[0]}x{size[1]}-{model_key(ckpt, size)}"


def onnx_path(ckpt: Checkpoint, size: tuple[int, int]) -> Path:
    """Cache file of the ONNX export of `ckpt` at network `size`."""
    return cache_dir() / "onnx" / f"{stem(ckpt, size)}.onnx"


def exported_onnx(ckpt: Checkpoint, size: tuple[int, int]) -> Path:
    """The cached ONNX export of `ckpt` at `size`, exporting it first if missing."""
    from semarflow_core.model.export import export_onnx

    path = onnx_path(ckpt, size)
    if path.exists():
        touch(path)
        return path
    with atomic_write(path) as tmp:
        export_onnx(ckpt.build_model(), tmp, size)
    prune(path.parent, "semarflow-*.onnx", KEEP)
    return path


def touch(path: Path) -> None:
    """Mark a cache entry as used now (what `prune` keeps)."""
    with contextlib.suppress(OSError):
        os.utime(path)


def prune(folder: Path, pattern: str, keep: int) -> None:
    """Remove all but the `keep` most recently used files matching `pattern` in `folder`
    (with their .bin for OpenVINO IR); races with another process are harmless."""
    entries = []
    for p in folder.glob(pattern):
        with contextlib.suppress(OSError):
            entries.append((p.stat().st_mtime, p))
    for _, p in sorted(entries, reverse=True)[keep:]:
        for f in (p, p.with_suffix(".bin")) if p.suffix == ".xml" else (p,):
            with contextlib.suppress(OSError):
                f.unlink()
