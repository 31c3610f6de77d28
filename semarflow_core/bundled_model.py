"""The bundled default model: where it lies, the sha256 it must have, and the check made
before it is loaded (a truncated download or a file replaced by mistake gives a clear
error, not a traceback or silently different flow).

`training/ship_model.py` writes the file and records its hash here (`record_sha256`)."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from semarflow_core.errors import CheckpointError
from semarflow_core.fileutil import atomic_write

BUNDLED_CHECKPOINT = Path(__file__).resolve().parent / "weights" / "semarflow_synth.pt"
#: sha256 of BUNDLED_CHECKPOINT as shipped (rewritten by `record_sha256`)
BUNDLED_SHA256 = "24a81c76b6bee78f6a4806b2143fa7120142a8ab93ea313171c4b79426a94c9d"

_SHA_LINE = re.compile(r'^BUNDLED_SHA256 = "[0-9a-f]{64}"$', re.MULTILINE)


def sha256_of(path: str | Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_bundled(path: Path = BUNDLED_CHECKPOINT, expected: str | None = None) -> Path:
    """`path` if it is the bundled model as shipped, else a CheckpointError that says
    what is wrong and how to get the right file back."""
    expected = expected or BUNDLED_SHA256
    if not path.is_file():
        raise CheckpointError(
            f"the default checkpoint {path} is not installed; pass a checkpoint explicitly "
            "(train one with `semarflow train` or convert a released one with "
            "`semarflow import-official`)")
    actual = sha256_of(path)
    if actual != expected:
        raise CheckpointError(
            f"the bundled model {path} is damaged or was replaced (sha256 {actual[:12]}..., "
            f"shipped {expected[:12]}...): restore it (`git checkout -- "
            "semarflow_core/weights/semarflow_synth.pt`, or reinstall the package), or pass "
            "your own model with --checkpoint / the checkpoint parameter")
    return path


def record_sha256(sha: str, module: Path = Path(__file__)) -> None:
    """Write `sha` as BUNDLED_SHA256 into this module's source (atomically)."""
    if not re.fullmatch(r"[0-9a-f]{64}", sha):
        raise ValueError(f"not a sha256: {sha!r}")
    text = module.read_text(encoding="utf-8")
    new, count = _SHA_LINE.subn(f'BUNDLED_SHA256 = "{sha}"', text)
    if count != 1:
        raise ValueError(f"{module}: no single BUNDLED_SHA256 line to update")
    with atomic_write(module) as tmp:
        tmp.write_text(new, encoding="utf-8")
