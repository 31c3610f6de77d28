"""ONNX Runtime engine: the cached ONNX export run on the CPU in fp32."""

from __future__ import annotations

import numpy as np

from semarflow_core.checkpoint import Checkpoint
from semarflow_core.errors import CheckpointError, InputError

from . import cache


class OnnxRuntimeEngine:
    """uint8 frames (+ uint8 trainId maps) at network size in, 1 x 2 x h x w flow out."""

    name = "onnxruntime"

    def __init__(self, ckpt: Checkpoint, size: tuple[int, int], threads: int) -> None:
        try:
            import onnxruntime as ort
        except ImportError:
            raise InputError("engine onnxruntime needs the onnxruntime package "
                             "(pip install semarflow_ros[onnx])") from None
        path = cache.exported_onnx(ckpt, size)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        try:
            self.session = ort.InferenceSession(str(path), opts,
                                                providers=["CPUExecutionProvider"])
        except Exception as exc:
            path.unlink(missing_ok=True)
            raise CheckpointError(f"cached ONNX model {path} was unreadable and has been "
                                  f"removed; retry ({type(exc).__name__})") from None
        self.uses_semantics = len(self.session.get_inputs()) == 4

    def infer(self, img1: np.ndarray, img2: np.ndarray, lab1: np.ndarray | None,
              lab2: np.ndarray | None) -> np.ndarray:
        feeds = {"image1": _image(img1), "image2": _image(img2)}
        if self.uses_semantics:
            feeds["labels1"], feeds["labels2"] = (lab[None].astype(np.int64)
                                                  for lab in (lab1, lab2))
        return self.session.run(["flow"], feeds)[0]


def _image(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(img.transpose(2, 0, 1)[None], np.float32) / np.float32(255.0)
