"""ONNX export: the network plus one-hot encoding as one graph, forward flow output 0.

Graph inputs: `image1`, `image2` (B x 3 x H x W float32 in [0, 1], RGB) and, for models
with semantics, `labels1`, `labels2` (B x H x W int64 trainIds, 255 = ignore).
Output: `flow` (B x 2 x H x W float32, pixels at network resolution).

Two parts are written differently in the exported graph than in the PyTorch model, with
the same values (tests/test_onnx.py), because graph compilers (OpenVINO, docs/node.md
"Engines") run them faster: the one-hot encoding as one fused element-wise expression
instead of a comparison and a type conversion, and the correlation with gathers instead
of slices and concatenations and without a transpose of the expanded neighbourhood
tensor (see `export_correlation`): about 20 % less time in OpenVINO bf16 together.
"""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from . import semarflow as semarflow_module
from .config import NUM_SEMANTIC_CLASSES
from .correlation import RADIUS, TILE
from .semarflow import SemARFlow, build_model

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
            sem1, sem2 = export_one_hot(labels1), export_one_hot(labels2)
        return self.model(image1, image2, sem1, sem2, finest_only=True)["flows_fw"][0]


def export_one_hot(labels: torch.Tensor, num_classes: int = NUM_SEMANTIC_CLASSES) -> torch.Tensor:
    """`one_hot_labels` for integer labels: max(0, 1 - |label - c|) is 1 where label == c
    and 0 elsewhere (255 = ignore gives all zeros), one element-wise kernel in a graph.
    Built channels-last and then permuted, which is the layout the first convolution
    reads, so OpenVINO writes it there directly instead of reordering it afterwards."""
    classes = torch.arange(num_classes, dtype=torch.float32)
    return torch.relu(1.0 - (labels.float().unsqueeze(-1) - classes).abs()).permute(0, 3, 1, 2)


def export_correlation(f1: torch.Tensor, f2: torch.Tensor, radius: int = RADIUS,
                       tile: int = TILE) -> torch.Tensor:
    """`model.correlation` (same tiles, same products, same band; see its docstring) in
    graph-friendly form: the 2r+1 shifted rows, the tiles and the band are each cut out
    with one Gather (instead of 9 slices and a stack, slices and a concat, pad + reshape +
    slice), and the row displacements stay a batch dimension that f1's tile broadcasts
    over in the matmul, so the 13.5x-expanded neighbourhood tensor is never transposed."""
    b, c, h, w = f1.shape
    d, r = 2 * radius + 1, radius
    t = max(tile, 2 * r)
    wp = -(-w // t) * t
    nt = wp // t
    a = f1.permute(0, 2, 3, 1)
    if wp != w:
        a = F.pad(a, (0, 0, 0, wp - w))
    a = a.reshape(b, h, 1, nt, t, c)
    p = F.pad(f2, (r, r + wp - w, r, r)).permute(0, 2, 3, 1)  # B (H+2r) (wp+2r) C
    rows_at = (torch.arange(h).view(h, 1) + torch.arange(d).view(1, d)).reshape(-1)
    rows = torch.index_select(p, 1, rows_at).reshape(b, h, d, wp + 2 * r, c)
    cols_at = (torch.arange(nt).view(nt, 1) * t + torch.arange(t + 2 * r).view(1, -1))
    tiles = torch.index_select(rows, 3, cols_at.reshape(-1))
    tiles = tiles.reshape(b, h, d, nt, t + 2 * r, c)
    m = torch.matmul(a, tiles.transpose(-1, -2))  # B H d nt t (t+2r)
    # band m[..., k, k + dx]: flat index k * (t + 2r + 1) + dx
    band_at = (torch.arange(t).view(t, 1) * (t + 2 * r + 1) + torch.arange(d).view(1, d))
    band = torch.index_select(m.reshape(b, h, d, nt, t * (t + 2 * r)), 4, band_at.reshape(-1))
    out = band.reshape(b, h, d, nt, t, d).permute(0, 2, 5, 1, 3, 4).reshape(b, d * d, h, wp)
    if wp != w:
        out = out[..., :w]
    return out * (1.0 / c)


@contextlib.contextmanager
def _export_correlation():
    """The network calls `export_correlation` while it is traced for export. (Exports run
    once per model and size, before any inference of that process, so swapping the
    module's function for the duration is safe.)"""
    old = semarflow_module.correlation
    semarflow_module.correlation = export_correlation
    try:
        yield
    finally:
        semarflow_module.correlation = old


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
        with torch.no_grad(), warnings.catch_warnings(), _export_correlation(), \
                contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            program = torch.onnx.export(wrapper, args, input_names=names,
                                        output_names=["flow"], opset_version=OPSET,
                                        dynamo=True)
            program.save(str(path), external_data=False)  # one self-contained file
    finally:
        onnx_logger.setLevel(level)
    return path
