"""Inference engines behind `FlowEstimator` and how `auto` picks one (docs/node.md, "Engines").

torch        the PyTorch network (CPU or CUDA; fp32, bf16, fp16 on CUDA)
openvino     the ONNX export compiled by OpenVINO for the CPU (fp32 or bf16), see
             `openvino_engine`; the default on CPUs
onnxruntime  the ONNX export run by ONNX Runtime (CPU, fp32), see `onnxruntime_engine`

`engine="auto"`: OpenVINO on the CPU (torch where OpenVINO is not installed), torch on
CUDA. `precision="auto"`: bf16 on a CPU with native bf16 arithmetic (AMX or AVX512-BF16),
fp32 on other CPUs, fp16 on CUDA.
"""

from __future__ import annotations

import importlib.util
import logging
import re

from semarflow_core.cpu_features import BF16_FLAGS, cpu_flags
from semarflow_core.errors import InputError

log = logging.getLogger(__name__)

ENGINES = ("auto", "torch", "onnxruntime", "openvino")
PRECISIONS = ("auto", "fp32", "bf16", "fp16")
# device names; "cuda:N" (any GPU index) is accepted as well, see `check_device`
DEVICES = ("auto", "cpu", "cuda")
DEVICE_HELP = "auto, cpu, cuda or cuda:N"
_DEVICE_RE = re.compile(r"^(auto|cpu|cuda|cuda:\d+)$")
# what each engine runs, by device kind
SUPPORTED = {
    ("torch", "cpu"): ("fp32", "bf16"),
    ("torch", "cuda"): ("fp32", "bf16", "fp16"),
    ("onnxruntime", "cpu"): ("fp32",),
    ("openvino", "cpu"): ("fp32", "bf16"),
}


def check_device(device: str) -> str:
    """`device` if it names a device (auto, cpu, cuda, cuda:N), else `InputError`.

    The one syntax check of a device name (command line, node parameter, estimator);
    whether CUDA is present is decided when the device is resolved."""
    if not isinstance(device, str) or not _DEVICE_RE.match(device):
        raise InputError(f"device must be {DEVICE_HELP}, got {device!r}")
    return device


def cpu_has_native_bf16() -> bool:
    """True where the CPU computes in bf16 natively (AMX or AVX512-BF16), so bf16 is both
    fast and the hardware's own rounding (`semarflow_core.cpu_features`). Without
    /proc/cpuinfo, OpenVINO's OPTIMIZATION_CAPABILITIES decides (it lists BF16 only for
    such CPUs)."""
    flags = cpu_flags()
    if flags:
        return any(f in flags for f in BF16_FLAGS)
    if not openvino_available():
        return False
    from .openvino_engine import shared_core

    return "BF16" in shared_core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")


def openvino_available() -> bool:
    return importlib.util.find_spec("openvino") is not None


def resolve_engine(engine: str, device: str) -> str:
    """The engine that runs on `device` ('cpu' or 'cuda[:N]', already resolved)."""
    if engine not in ENGINES:
        raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    kind = "cuda" if device.startswith("cuda") else "cpu"
    if engine == "auto":
        return "openvino" if kind == "cpu" and openvino_available() else "torch"
    if (engine, kind) not in SUPPORTED:
        raise InputError(f"engine {engine} runs on the CPU only (device {device!r} given)")
    return engine


def resolve_precision(precision: str, engine: str, device: str) -> str:
    """`precision` checked against what `engine` supports on `device`; 'auto' resolved."""
    if precision not in PRECISIONS:
        raise InputError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    kind = "cuda" if device.startswith("cuda") else "cpu"
    supported = SUPPORTED[(engine, kind)]
    if precision == "auto":
        if kind == "cuda":
            return "fp16"
        return "bf16" if "bf16" in supported and cpu_has_native_bf16() else "fp32"
    if precision == "fp16" and kind == "cpu":
        raise InputError("precision fp16 needs a CUDA device; on CPU use fp32 or bf16")
    if precision not in supported:
        raise InputError(f"engine {engine} on {kind} runs {' or '.join(supported)} only, "
                         f"not {precision}")
    if precision == "bf16" and kind == "cpu" and not cpu_has_native_bf16():
        # measured on an AVX2-only EPYC (docs/results.md): torch bf16 8x slower than fp32,
        # OpenVINO runs fp32 whatever the hint
        log.warning("bf16 on a CPU without AMX or AVX512-BF16: %s", {
            "torch": "emulated, several times slower than fp32 (precision auto picks fp32)",
            "openvino": "OpenVINO computes in fp32 here"}.get(engine, "emulated"))
    return precision
