"""ONNX export: the network plus one-hot encoding as one graph, forward flow output 0.

Graph inputs: `image1`, `image2` (B x 3 x H x W float32 in [0, 1], RGB) and, for models
with semantics, `labels1`, `labels2` (B x H x W int64 trainIds, 255 = ignore).
Output: `flow` (B x 2 x H x W float32, pixels at network resolution).
"""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from pathlib import Path

import torch
from torch import nn

from .semarflow import SemARFlow, build_model, one_hot_labels

OPSET = 18


class OnnxFlowModel(nn.Module):
    """Wraps SemARFlow for export: label maps in, finest forward flow out."""

    def __init__(self, model: SemARFlow) -> None:
        super().__init__()
        self.model = model
        self.uses_semantics = model.config.uses_semantics

    def forward(self, image1: torch.Tensor, image2: torch.Tensor,
                labels1: torch.Tensor | None = None,
                labels2: torch.Tensor | None = None) -> torch.Tensor:
        sem1 = sem2 = None
        if self.uses_semantics:
            sem1, sem2 = one_hot_labels(labels1), one_hot_labels(labels2)
        return self.model(image1, image2, sem1, sem2, finest_only=True)["flows_fw"][0]


def export_onnx(model: SemARFlow, path: str | Path, size: tuple[int, int],
                batch: int = 1) -> Path:
    """Write `model` (fp32, CPU copy; the original is untouched) as ONNX to `path`."""
    h, w = size
    clean = build_model(model.config)
    clean.load_state_dict({k: v.float().cpu() for k, v in model.state_dict().items()})
    wrapper = OnnxFlowModel(clean.eval())
    args: tuple[torch.Tensor, ...] = (torch.rand(batch, 3, h, w), torch.rand(batch, 3, h, w))
    names = ["image1", "image2"]
    if wrapper.uses_semantics:
        lab = torch.randint(0, 19, (batch, h, w), dtype=torch.int64)
        args = (*args, lab, lab.flip(-1))
        names += ["labels1", "labels2"]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx_logger = logging.getLogger("torch.onnx")
    level = onnx_logger.level
    onnx_logger.setLevel(logging.ERROR)  # e.g. "torchvision is not installed" notices
    try:
        with torch.no_grad(), warnings.catch_warnings(), \
                contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            program = torch.onnx.export(wrapper, args, input_names=names,
                                        output_names=["flow"], opset_version=OPSET,
                                        dynamo=True)
            program.save(str(path), external_data=False)  # one self-contained file
    finally:
        onnx_logger.setLevel(level)
    return path
