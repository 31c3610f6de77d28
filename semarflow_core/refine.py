"""Optional refinement of the network's flow at the input resolution (docs/method.md,
"Additions of this project"). The network predicts at a quarter of its input size and is
upsampled, so its flow is right in the large but a pixel or two off almost everywhere;
classical methods are precise where the frames are textured but lose large and occluded
motions. Two refiners start from the network's flow:

- "variational": OpenCV's variational refinement (the last stage of DIS: a brightness- and
  gradient-constancy data term with a smoothness term, fixed-point and SOR iterations).
- "dis": OpenCV's DIS (medium preset) seeded with the network's flow, its correction
  bounded to DIS_BOUND_NETWORK_PX network pixels per pixel, then the variational pass.
  Unbounded, DIS drifts in occluded and textureless regions (synth-val EPE 9.1 -> 11.8 on
  the dev pairs); the bound keeps the network's answer there and lets DIS fix the
  small errors that make up most of the Fl outliers. The bound was chosen on synth-val's
  first 50 pairs (docs/history.md, "Choosing the DIS bound").

Both are off by default (`refine="none"`): they cost 0.1-0.25 s per pair on one CPU
thread, as much as the network itself on the default path."""

from __future__ import annotations

import cv2
import numpy as np

from semarflow_core.errors import InputError

REFINERS = ("none", "variational", "dis")

#: Largest correction the "dis" refiner may make, in pixels of the network's input (so
#: 3 image pixels for a 1242-wide KITTI frame run at 832): about the network's own error.
DIS_BOUND_NETWORK_PX = 2.0


def network_scale(image_shape: tuple[int, ...], input_size: tuple[int, int]) -> float:
    """Image pixels per network input pixel (the larger of the two axes), which sets the
    "dis" bound in image pixels."""
    return max(image_shape[0] / input_size[0], image_shape[1] / input_size[1])


def check_refine(name: str) -> str:
    """`name` if it is one of REFINERS, else an InputError naming them."""
    if name not in REFINERS:
        raise InputError(f"refine must be one of {', '.join(REFINERS)}, got {name!r}")
    return name


def _grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)


def _own_copy(flow: np.ndarray) -> np.ndarray:
    # OpenCV's calc refines its flow argument in place: it gets a copy
    return np.array(flow, dtype=np.float32, order="C", copy=True)


def bound_correction(start: np.ndarray, corrected: np.ndarray, bound_px: float) -> np.ndarray:
    """`corrected`, with each pixel's change from `start` shortened to at most `bound_px`
    (its direction kept)."""
    delta = corrected - start
    length = np.sqrt(np.einsum("hwc,hwc->hw", delta, delta))[..., None]
    return start + delta * np.minimum(1.0, bound_px / np.maximum(length, 1e-6))


class _Refiner:
    """One refiner's OpenCV objects, made once for a forward and a backward flow."""

    def __init__(self, name: str, bound_px: float) -> None:
        self.variational = cv2.VariationalRefinement_create()
        self.dis = None
        if name == "dis":
            self.dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        self.bound_px = bound_px

    def __call__(self, grey1: np.ndarray, grey2: np.ndarray, flow: np.ndarray) -> np.ndarray:
        # a flow given to DIS's calc is its initial flow; DIS refuses frames whose width
        # and height are both under 12 px, which keep the variational pass only
        if self.dis is not None and max(grey1.shape) >= 12:
            flow = bound_correction(flow, self.dis.calc(grey1, grey2, _own_copy(flow)),
                                    self.bound_px)
        return self.variational.calc(grey1, grey2, _own_copy(flow))


def variational_refine(image1: np.ndarray, image2: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Flow image1 -> image2 refined from `flow` (H x W x 2 float32, pixels of the images;
    RGB uint8 images). OpenCV's default weights and iteration counts (not tuned here).
    `flow` is left as it is."""
    return _Refiner("variational", 0.0)(_grey(image1), _grey(image2), flow)


def dis_refine(image1: np.ndarray, image2: np.ndarray, flow: np.ndarray,
               bound_px: float = DIS_BOUND_NETWORK_PX) -> np.ndarray:
    """Flow image1 -> image2: DIS (medium) started from `flow`, each pixel's correction
    bounded to `bound_px` image pixels, then variational refinement. `flow` is left as
    it is."""
    return _Refiner("dis", bound_px)(_grey(image1), _grey(image2), flow)


def refine_flows(name: str, image1: np.ndarray, image2: np.ndarray, forward: np.ndarray,
                 backward: np.ndarray | None = None,
                 network_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray | None]:
    """The refiner `name` (REFINERS) applied to the forward flow image1 -> image2 and, if
    given, the backward flow image2 -> image1 (the grey frames are made once for both);
    "none" returns both unchanged. `network_scale`: image pixels per network input pixel
    (the larger of the two axes), which sets the "dis" bound in image pixels."""
    if check_refine(name) == "none":
        return forward, backward
    refiner = _Refiner(name, DIS_BOUND_NETWORK_PX * network_scale)
    grey1, grey2 = _grey(image1), _grey(image2)
    fw = refiner(grey1, grey2, forward)
    bw = None if backward is None else refiner(grey2, grey1, backward)
    return fw, bw
