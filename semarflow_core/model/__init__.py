"""The SemARFlow network (PWC-lite + semantic encoder + learned convex upsampler)."""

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
