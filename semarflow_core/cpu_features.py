"""What the CPU can do for reduced precision: bf16 on AMX or AVX512-BF16.

Used to resolve ``precision: auto`` (inference) and ``run.amp: auto`` (training): bf16 pays
off only where the CPU has native bf16 matrix instructions (docs/method.md, "Precision").
"""

from __future__ import annotations

import functools
import platform
from pathlib import Path

BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def cpu_flags(cpuinfo: str | None = None) -> set[str]:
    """The flags of the first CPU in /proc/cpuinfo (empty where that file does not exist)."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return set()
    for line in cpuinfo.splitlines():
        if line.startswith("flags") and ":" in line:
            return set(line.split(":", 1)[1].split())
    return set()


@functools.lru_cache(maxsize=1)
def cpu_has_fast_bf16() -> bool:
    """True where the CPU has AMX-BF16 or AVX512-BF16 (x86 Linux); False elsewhere."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    return any(flag in cpu_flags() for flag in BF16_FLAGS)
