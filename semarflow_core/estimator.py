"""`FlowEstimator`: uint8 RGB frames (+ label maps) at any size in, flow in input pixels out.

The one inference path of the project (node, `semarflow replay`, `semarflow infer`).
Pre-processing follows the release's test script: images resized bilinearly and label
maps with nearest neighbour (OpenCV) to the network size, labels one-hot encoded after
resizing, the network's output 0 resized back (bilinear, align_corners=True) with u
scaled by W_in / W_net and v by H_in / H_net. When the input already has the network
size nothing is resized, so the result is exactly the network's output 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from semarflow_core import labels as labels_mod
from semarflow_core.bundled_model import BUNDLED_CHECKPOINT, check_bundled
from semarflow_core.checkpoint import Checkpoint, load_checkpoint
from semarflow_core.engines import (
    DEVICES,
    ENGINES,
    PRECISIONS,
    check_device,
    resolve_engine,
    resolve_precision,
)
from semarflow_core.engines.torch_engine import DTYPES, prepare_for_inference
from semarflow_core.errors import InputError
from semarflow_core.flow_resize import resize_flow
from semarflow_core.labels import LABEL_FORMATS
from semarflow_core.model import SIZE_MULTIPLE, SemARFlow, one_hot_labels
from semarflow_core.refine import check_refine, network_scale, refine_flows

__all__ = ["DEFAULT_CHECKPOINT", "DEVICES", "ENGINES", "LABEL_FORMATS", "PRECISIONS",
           "FlowEstimator", "FlowResult", "prepare_for_inference"]

DEFAULT_CHECKPOINT = BUNDLED_CHECKPOINT


@dataclass
class FlowResult:
    """forward: H x W x 2 float32 (image1 -> image2, input pixels); backward likewise or None."""

    forward: np.ndarray
    backward: np.ndarray | None = None


def resolve_device(device: str) -> str:
    """'auto' -> 'cuda' when available else 'cpu'; error for a malformed name
    (`semarflow_core.engines.check_device`) or an unavailable 'cuda[:N]'."""
    check_device(device)
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(f"device {device!r} requested but CUDA is not available here")
    return device


DEFAULT_INPUT_SIZE = (256, 832)  # the paper's KITTI network size


def recommended_input_size(ckpt: Checkpoint) -> tuple[int, int]:
    """The network size a checkpoint is best run at: its metadata's `input_size` (written
    by `training.ship_model`; the bundled model's is 256 x 832, where it was trained),
    else the paper's 256 x 832."""
    size = ckpt.metadata.get("input_size") if isinstance(ckpt.metadata, dict) else None
    try:
        return check_input_size(tuple(size)) if size else DEFAULT_INPUT_SIZE
    except (InputError, TypeError):
        return DEFAULT_INPUT_SIZE


def check_input_size(size: tuple[int, int]) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in size)
    except (TypeError, ValueError):
        raise InputError(f"input_size must be (height, width), got {size!r}") from None
    if h <= 0 or w <= 0 or h % SIZE_MULTIPLE or w % SIZE_MULTIPLE:
        raise InputError(f"network input size must be positive multiples of 64, got {h}x{w}")
    return h, w


class FlowEstimator:
    """Load a checkpoint once; estimate flow for frame pairs of any size.

    checkpoint: path, a loaded `Checkpoint`, or None for DEFAULT_CHECKPOINT.
    device: auto | cpu | cuda; input_size: network (height, width), multiples of 64, or
    None for the checkpoint's `recommended_input_size`; label_format: trainid | labelid.
    engine: auto (OpenVINO on the CPU, torch on CUDA) | torch | openvino | onnxruntime;
    precision: auto (bf16 on CPUs with AMX / AVX512-BF16, else fp32; fp16 on CUDA) | fp32 |
    bf16 | fp16 (CUDA). See `semarflow_core.engines`; `engine` and `precision` hold what
    was chosen. The graph engines export the model once per (checkpoint, size) into the
    cache (`semarflow_core.engines.cache`). threads: CPU threads of the engine (default:
    torch's intra-op thread count; for the torch engine it sets that process-wide count).
    refine: none | variational | dis (`semarflow_core.refine`: OpenCV's variational
    refinement, or DIS seeded with the network's flow and bounded, at the input resolution;
    0.1-0.25 s per pair on one thread).
    """

    def __init__(self, checkpoint: str | Path | Checkpoint | None = None, device: str = "auto",
                 precision: str = "auto", input_size: tuple[int, int] | None = None,
                 label_format: str = "trainid", engine: str = "auto",
                 threads: int | None = None, refine: str = "none") -> None:
        self.refine = check_refine(refine)
        if engine not in ENGINES:
            raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
        if threads is not None and int(threads) < 1:
            raise InputError(f"threads must be >= 1, got {threads}")
        self.device = resolve_device("cpu" if engine in ("onnxruntime", "openvino")
                                     and device == "auto" else device)
        self.engine = resolve_engine(engine, self.device)
        self.precision = resolve_precision(precision, self.engine, self.device)
        if input_size is not None:
            input_size = check_input_size(input_size)
        if label_format not in LABEL_FORMATS:
            raise InputError(f"label_format must be {' or '.join(LABEL_FORMATS)}, "
                             f"got {label_format!r}")
        self.label_format = label_format
        if checkpoint is None:
            checkpoint = check_bundled(DEFAULT_CHECKPOINT)
        ckpt = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
        self.checkpoint = ckpt
        self.input_size = input_size or recommended_input_size(ckpt)
        self.config = ckpt.config
        self.dtype = DTYPES[self.precision]
        self.threads = int(threads) if threads else torch.get_num_threads()
        self.model: SemARFlow | None = None
        self.session = None  # graph engine: .infer(img1, img2, lab1, lab2) -> 1 x 2 x h x w
        if self.engine == "torch":
            if threads:
                torch.set_num_threads(self.threads)  # torch's pool is per process
            self.model = prepare_for_inference(ckpt.build_model(), self.device, self.precision)
        elif self.engine == "openvino":
            from semarflow_core.engines.openvino_engine import OpenVinoEngine

            self.session = OpenVinoEngine(ckpt, self.input_size, self.precision, self.threads)
        else:
            from semarflow_core.engines.onnxruntime_engine import OnnxRuntimeEngine

            self.session = OnnxRuntimeEngine(ckpt, self.input_size, self.threads)

    def describe(self) -> str:
        """e.g. 'openvino bf16 on cpu, 128x384, 2 threads' (diagnostics, logs)."""
        h, w = self.input_size
        refined = "" if self.refine == "none" else f", {self.refine} refinement"
        return (f"{self.engine} {self.precision} on {self.device}, {h}x{w}, "
                f"{self.threads} thread{'s' if self.threads != 1 else ''}{refined}")

    @property
    def uses_semantics(self) -> bool:
        return self.config.uses_semantics

    # ------------------------------------------------------------------ validation
    @staticmethod
    def _check_image(img: np.ndarray, name: str) -> np.ndarray:
        if not isinstance(img, np.ndarray):
            raise InputError(f"{name} must be a numpy array, got {type(img).__name__}")
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise InputError(f"{name} must be H x W x 3 uint8 RGB, got {img.shape} {img.dtype}")
        if img.shape[0] < 2 or img.shape[1] < 2:
            raise InputError(f"{name} is too small: {img.shape[0]}x{img.shape[1]}")
        return img

    def _check_labels(self, lab: np.ndarray, shape: tuple[int, int], name: str) -> np.ndarray:
        if not isinstance(lab, np.ndarray):
            raise InputError(f"{name} must be a numpy array, got {type(lab).__name__}")
        if lab.ndim == 3 and lab.shape[2] == 1:
            lab = lab[..., 0]
        if lab.ndim != 2 or lab.shape != shape:
            raise InputError(f"{name} must be an H x W label map of the image size {shape}, "
                             f"got shape {lab.shape}")
        if lab.dtype not in (np.uint8, np.uint16):
            raise InputError(f"{name} must be uint8 or uint16, got {lab.dtype}")
        if self.label_format == "labelid":
            return labels_mod.labelid_to_trainid(lab)
        try:
            return labels_mod.check_trainids(lab)
        except InputError as exc:
            raise InputError(f"{name}: {exc}") from None

    # ------------------------------------------------------------------ pipeline
    def _resize_image(self, img: np.ndarray) -> np.ndarray:
        h, w = self.input_size
        if img.shape[:2] != (h, w):
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR)
        return np.ascontiguousarray(img)

    def _resize_labels(self, lab: np.ndarray) -> np.ndarray:
        h, w = self.input_size
        if lab.shape != (h, w):
            lab = cv2.resize(lab, (w, h), interpolation=cv2.INTER_NEAREST)
        return np.ascontiguousarray(lab)

    def _image_tensor(self, img: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(img).to(self.device)
        t = t.permute(2, 0, 1).unsqueeze(0).float().div_(255.0).to(self.dtype)
        return t.contiguous(memory_format=torch.channels_last)

    def _label_tensor(self, lab: np.ndarray) -> torch.Tensor:
        sem = one_hot_labels(torch.from_numpy(lab).to(self.device)[None])
        return sem.to(self.dtype).contiguous(memory_format=torch.channels_last)

    def _to_input_pixels(self, flow: torch.Tensor, shape: tuple[int, int]) -> np.ndarray:
        """B x 2 x h x w network flow -> H x W x 2 float32 numpy in input pixels."""
        flow = resize_flow(flow.float(), tuple(shape))
        return flow[0].permute(1, 2, 0).contiguous().cpu().numpy()

    def _run_torch(self, imgs, labs, backward):
        img1, img2 = (self._image_tensor(i) for i in imgs)
        sem1, sem2 = (self._label_tensor(lab) for lab in labs) if labs else (None, None)
        out = self.model(img1, img2, sem1, sem2, with_backward=backward, finest_only=True)
        return out["flows_fw"][0], out["flows_bw"][0] if backward else None

    def _run_graph(self, imgs, labs, backward):
        lab1, lab2 = labs if labs else (None, None)
        fw = torch.from_numpy(self.session.infer(imgs[0], imgs[1], lab1, lab2))
        if not backward:
            return fw, None
        return fw, torch.from_numpy(self.session.infer(imgs[1], imgs[0], lab2, lab1))

    def estimate(self, image1: np.ndarray, image2: np.ndarray, labels1: np.ndarray | None = None,
                 labels2: np.ndarray | None = None, backward: bool = False) -> FlowResult:
        """Flow image1 -> image2 (and image2 -> image1 if `backward`), see class docstring."""
        self._check_image(image1, "image1")
        self._check_image(image2, "image2")
        if image1.shape != image2.shape:
            raise InputError(f"image1 and image2 differ in size: {image1.shape} vs {image2.shape}")
        shape = image1.shape[:2]
        labs = None
        if self.uses_semantics:
            if labels1 is None or labels2 is None:
                raise InputError(f"the {self.config.name} model needs labels1 and labels2 "
                                 "(semantic maps)")
            labs = (self._resize_labels(self._check_labels(labels1, shape, "labels1")),
                    self._resize_labels(self._check_labels(labels2, shape, "labels2")))
        imgs = (self._resize_image(image1), self._resize_image(image2))
        with torch.inference_mode():
            run = self._run_torch if self.engine == "torch" else self._run_graph
            fw, bw = run(imgs, labs, backward)
            fw = self._to_input_pixels(fw, shape)
            bw = self._to_input_pixels(bw, shape) if backward else None
        scale = network_scale(shape, self.input_size)
        return FlowResult(*refine_flows(self.refine, image1, image2, fw, bw, scale))
