"""OpenVINO engine: the ONNX export compiled for the CPU, fp32 or bf16 (docs/node.md, "Engines").

Once per (checkpoint, network size) the cached ONNX export (`cache.exported_onnx`) is
converted to OpenVINO IR with the input conversion built in (uint8 H x W x 3 frames and
uint8 trainId maps in, so no float copy is made in Python) and saved in the cache; OpenVINO's
model cache (CACHE_DIR) then keeps the compiled network per precision and thread count,
so a restarted node loads it in well under a second instead of exporting and compiling.
bf16 is OpenVINO's INFERENCE_PRECISION_HINT (on AMX CPUs convolutions and matmuls run on
the AMX tiles); fp32 sets the hint to f32 explicitly (OpenVINO's own default on such
CPUs is bf16).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
from pathlib import Path

import numpy as np

from semarflow_core.checkpoint import Checkpoint
from semarflow_core.errors import CheckpointError, InputError

from . import cache

HINTS = {"fp32": "f32", "bf16": "bf16"}

# The CPU plugin of each OpenVINO Core gives the calling thread a new alternate signal
# stack and, when released, puts back the one it found; Cores released out of order left
# the thread on unmapped memory, so the next signal with a Python handler (SIGINT, SIGTERM,
# torch DataLoader's SIGCHLD) killed the process with SIGSEGV. One Core per process keeps
# the stack valid. Keyed by pid: a forked child makes its own and keeps the inherited one.
_CORES: dict[int, object] = {}
_CORES_LOCK = threading.Lock()  # estimators may be built on several threads at once


def _import_openvino():
    try:
        import openvino as ov
    except ImportError:
        raise InputError("engine openvino needs the openvino package "
                         "(pip install openvino; a dependency of semarflow_ros)") from None
    return ov


def shared_core():
    """This process's one OpenVINO Core (see _CORES): every read and compile goes through it."""
    pid = os.getpid()
    with _CORES_LOCK:
        if pid not in _CORES:
            _CORES[pid] = _import_openvino().Core()
        return _CORES[pid]


def ir_path(ckpt: Checkpoint, size: tuple[int, int]) -> Path:
    """Cached OpenVINO IR (.xml; its weights in the .bin beside it) of `ckpt` at `size`."""
    return cache.cache_dir() / "openvino" / f"{cache.stem(ckpt, size)}.xml"


def _with_uint8_inputs(ov, model):
    """Build the uint8 -> float conversion into the graph: frames 1 x H x W x 3 uint8 RGB
    (the layout the estimator holds them in), label maps 1 x H x W uint8 trainIds."""
    from openvino.preprocess import PrePostProcessor

    ppp = PrePostProcessor(model)
    for port in model.inputs:
        inp = ppp.input(port.get_any_name())
        inp.tensor().set_element_type(ov.Type.u8)
        if port.get_any_name().startswith("image"):
            inp.tensor().set_layout(ov.Layout("NHWC"))
            inp.model().set_layout(ov.Layout("NCHW"))
            inp.preprocess().convert_element_type(ov.Type.f32).scale(255.0)
        else:
            inp.preprocess().convert_element_type(port.get_element_type())
    return ppp.build()


def build_ir(ckpt: Checkpoint, size: tuple[int, int]) -> Path:
    """The cached IR of `ckpt` at `size`, converting the ONNX export first if missing.
    Both files are written under temporary names; the .xml is renamed last, so an
    existing .xml always has its complete .bin."""
    xml = ir_path(ckpt, size)
    if xml.exists() and xml.with_suffix(".bin").exists():
        cache.touch(xml)
        return xml
    ov = _import_openvino()
    model = _with_uint8_inputs(ov, shared_core().read_model(str(cache.exported_onnx(ckpt, size))))
    xml.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{xml.stem}.", suffix=".tmp.xml", dir=xml.parent)
    os.close(fd)
    tmp_xml = Path(tmp)
    tmp_bin = tmp_xml.with_suffix(".bin")
    try:
        ov.save_model(model, str(tmp_xml), compress_to_fp16=False)
        os.replace(tmp_bin, xml.with_suffix(".bin"))
        os.replace(tmp_xml, xml)
    finally:
        for p in (tmp_xml, tmp_bin):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
    cache.prune(xml.parent, "semarflow-*.xml", cache.KEEP)
    cache.prune(xml.parent / "compiled", "*.blob", cache.KEEP_COMPILED)
    return xml


class OpenVinoEngine:
    """uint8 frames (+ uint8 trainId maps) at network size in, 1 x 2 x h x w flow out."""

    name = "openvino"

    def __init__(self, ckpt: Checkpoint, size: tuple[int, int], precision: str,
                 threads: int) -> None:
        if precision not in HINTS:
            raise InputError(f"engine openvino runs fp32 or bf16, not {precision}")
        xml = build_ir(ckpt, size)
        config = {"INFERENCE_PRECISION_HINT": HINTS[precision],
                  "INFERENCE_NUM_THREADS": int(threads),
                  "PERFORMANCE_HINT": "LATENCY",
                  "CACHE_DIR": str(cache.cache_dir() / "openvino" / "compiled")}
        try:
            self.compiled = shared_core().compile_model(str(xml), "CPU", config)
        except RuntimeError as exc:
            for p in (xml, xml.with_suffix(".bin")):
                p.unlink(missing_ok=True)
            raise CheckpointError(f"cached OpenVINO model {xml} could not be compiled and "
                                  f"has been removed; retry ({str(exc).splitlines()[0]})"
                                  ) from None
        self.request = self.compiled.create_infer_request()
        self.input_names = [p.get_any_name() for p in self.compiled.inputs]
        self.uses_semantics = len(self.input_names) == 4
        self.precision = precision

    def infer(self, img1: np.ndarray, img2: np.ndarray, lab1: np.ndarray | None,
              lab2: np.ndarray | None) -> np.ndarray:
        feeds = {"image1": img1[None], "image2": img2[None]}
        if self.uses_semantics:
            feeds["labels1"] = lab1.astype(np.uint8, copy=False)[None]
            feeds["labels2"] = lab2.astype(np.uint8, copy=False)[None]
        out = self.request.infer(feeds, share_inputs=True)
        return out[self.compiled.output(0)]
