"""The SemARFlow network (PWC-lite + semantic encoder + learned convex upsampler)."""

import os

# Idle OpenMP threads sleep instead of spinning. On shared CPUs (robots running many
# nodes, CI machines) spinning threads of PyTorch's pool made inference 5-10x slower in
# our measurements. Only effective before torch is first imported; users may override.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .config import ModelConfig
from .correlation import correlation
from .semarflow import SIZE_MULTIPLE, SemARFlow, build_model, one_hot_labels
from .warp import flow_warp

__all__ = [
    "SIZE_MULTIPLE",
    "ModelConfig",
    "SemARFlow",
    "build_model",
    "correlation",
    "flow_warp",
    "one_hot_labels",
]
