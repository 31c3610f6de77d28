"""The torch engine's model preparation: eval mode, compute dtype, channels-last, fusion."""

from __future__ import annotations

import torch

from semarflow_core.model import SemARFlow
from semarflow_core.model.fusion import fuse_conv_leaky_relu

DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}


def prepare_for_inference(model: SemARFlow, device: str, precision: str,
                          fuse: bool = True) -> SemARFlow:
    """Eval mode, no grads, weights in the compute dtype, channels-last memory, and on the
    CPU conv + LeakyReLU fused into one oneDNN call (see `model.fusion`).

    bf16 / fp16 store weights and activations in that dtype (no per-call weight casts as
    with autocast); flow accumulation, warping and the output upsampling stay in fp32.
    (`torch.compile` was tried here and removed: it did not pay off on CPUs, see
    docs/node.md, "Engines".)
    """
    model = model.eval().to(device=device, dtype=DTYPES[precision])
    model = model.to(memory_format=torch.channels_last)
    for p in model.parameters():
        p.requires_grad_(False)
    if fuse and device == "cpu":
        fuse_conv_leaky_relu(model)
    return model
