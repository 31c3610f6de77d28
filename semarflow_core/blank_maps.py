"""Camera-only operation of a model with semantic input: all-"ignore" label maps.

`semantic_source:=none` of the node and `--semantic-topic none` of `replay` and
`bag2dataset` run without label maps. A model with semantic input still needs a map per
frame; it gets an all-255 ("ignore") one, which it was trained with for 10 % of its
pairs (docs/training.md), at a measured cost in precision (docs/node.md, "Camera
only"). Frames keep `labels=None` up to the estimator, so their motion boundaries are
ungated (`pipeline.PairOutputs.motion_boundary`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

NO_SEMANTICS = "none"  # the --semantic-topic value that means camera only
IGNORE = 255


def blank_labels(shape: tuple[int, ...]) -> np.ndarray:
    """An all-ignore H x W uint8 label map for an image of `shape` (H, W[, C])."""
    return np.full(shape[:2], IGNORE, np.uint8)


class BlankMapModel:
    """An estimator wrapper that gives frames without a label map blank ones."""

    def __init__(self, estimator: Any) -> None:
        self.estimator = estimator

    def __getattr__(self, name: str) -> Any:  # device, engine, uses_semantics, ...
        return getattr(self.estimator, name)

    def estimate(self, image1: np.ndarray, image2: np.ndarray, labels1: Any = None,
                 labels2: Any = None, backward: bool = False) -> Any:
        """`estimator.estimate`, with blank maps for missing ones (semantic models)."""
        if self.estimator.uses_semantics:
            labels1 = blank_labels(image1.shape) if labels1 is None else labels1
            labels2 = blank_labels(image2.shape) if labels2 is None else labels2
        return self.estimator.estimate(image1, image2, labels1, labels2, backward=backward)
