"""Optional refinement of the network's flow at the input resolution (docs/method.md,
"Additions of this project"): OpenCV's variational refinement (the last stage of DIS:
a brightness- and gradient-constancy data term with a smoothness term, solved by fixed-point
and SOR iterations) started from the network's flow. The network predicts at a quarter of
its input size and is upsampled; this pass restores sub-pixel precision where the frames
are textured, and changes little where they are not. It costs about 0.1 s per 256 x 832
pair on one CPU thread, so it is off by default (`refine="none"`)."""

from __future__ import annotations

import cv2
import numpy as np

from semarflow_core.errors import InputError

REFINERS = ("none", "variational")


def check_refine(name: str) -> str:
    """`name` if it is one of REFINERS, else an InputError naming them."""
    if name not in REFINERS:
        raise InputError(f"refine must be one of {', '.join(REFINERS)}, got {name!r}")
    return name


def _grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)


def _refine_grey(refiner: cv2.VariationalRefinement, grey1: np.ndarray, grey2: np.ndarray,
                 flow: np.ndarray) -> np.ndarray:
    init = np.array(flow, dtype=np.float32, order="C", copy=True)  # calc works in place
    return refiner.calc(grey1, grey2, init)


def variational_refine(image1: np.ndarray, image2: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Flow image1 -> image2 refined from `flow` (H x W x 2 float32, pixels of the images;
    RGB uint8 images). OpenCV's default weights and iteration counts (not tuned here).
    `flow` is left as it is (OpenCV refines its argument in place: it gets a copy)."""
    return _refine_grey(cv2.VariationalRefinement_create(), _grey(image1), _grey(image2), flow)


def refine_flows(name: str, image1: np.ndarray, image2: np.ndarray, forward: np.ndarray,
                 backward: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """The refiner `name` (REFINERS) applied to the forward flow image1 -> image2 and, if
    given, the backward flow image2 -> image1 (the grey frames are made once for both);
    "none" returns both unchanged."""
    if check_refine(name) == "none":
        return forward, backward
    refiner = cv2.VariationalRefinement_create()
    grey1, grey2 = _grey(image1), _grey(image2)
    fw = _refine_grey(refiner, grey1, grey2, forward)
    bw = None if backward is None else _refine_grey(refiner, grey2, grey1, backward)
    return fw, bw
