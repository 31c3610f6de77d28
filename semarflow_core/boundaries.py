"""Occlusion from forward/backward flow and semantics-gated motion boundaries.

Shared by the ROS node and the bag replay, so both publish identical masks.

Occlusion (the forward-backward test of the SemARFlow/ARFlow losses): a pixel p of
frame 1 is occluded in frame 2 where

    |F12(p) + F21w(p)|^2 > 0.01 (|F12(p)|^2 + |F21w(p)|^2) + 0.5,

with F21w(p) = F21(p + F12(p)) sampled bilinearly, zero outside the image.

Motion boundary: a pixel p is on a motion boundary where
1. the local flow difference D(p) = sqrt(range(u)^2 + range(v)^2), the ranges taken over
   the 3 x 3 neighbourhood of p, exceeds `threshold` pixels, AND
2. D(p) exceeds `relative` x |F(p)| (so the smooth but large flow gradients near the
   image borders while driving forward do not count), AND
3. with a label map: p lies within `semantic_radius` pixels (Euclidean) of a semantic
   boundary involving one of `classes` (trainIds), i.e. a pixel whose 3 x 3 neighbourhood
   holds two different labels, at least one of them in `classes`. Without a label map
   (networks that take no semantics) step 3 is skipped: the boundary is ungated.
Both sides of an edge are marked, so a boundary is about two pixels wide before gating.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from semarflow_core.errors import InputError
from semarflow_core.labels import BOUNDARY_CLASSES, NUM_CLASSES

DEFAULT_THRESHOLD = 1.0
DEFAULT_RELATIVE = 0.05
DEFAULT_SEMANTIC_RADIUS = 3
# the forward-backward occlusion test (docs/method.md, "Occlusion")
OCC_ALPHA1 = 0.01
OCC_ALPHA2 = 0.5
_KERNEL3 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class BoundarySettings:
    """Validated motion-boundary parameters (see the module docstring)."""

    threshold: float = DEFAULT_THRESHOLD
    relative: float = DEFAULT_RELATIVE
    semantic_radius: int = DEFAULT_SEMANTIC_RADIUS
    classes: tuple[int, ...] = field(default=BOUNDARY_CLASSES)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.threshold) and self.threshold >= 0):
            raise InputError(f"boundary threshold must be >= 0 px, got {self.threshold}")
        if not (np.isfinite(self.relative) and self.relative >= 0):
            raise InputError(f"boundary relative factor must be >= 0, got {self.relative}")
        if int(self.semantic_radius) != self.semantic_radius or self.semantic_radius < 0:
            raise InputError(
                f"boundary semantic radius must be an integer >= 0 px, got {self.semantic_radius}"
            )
        bad = [c for c in self.classes if not 0 <= int(c) < NUM_CLASSES]
        if bad:
            raise InputError(f"boundary classes must be trainIds 0..{NUM_CLASSES - 1}, got {bad}")


def fb_occluded(fu: Any, fv: Any, bu: Any, bv: Any) -> Any:
    """The forward-backward test of docs/method.md, "Occlusion", the one place it is
    written: True where |F12 + W|^2 > 0.01 (|F12|^2 + |W|^2) + 0.5, given F12 = (fu, fv)
    and W = (bu, bv), the backward flow sampled at p + F12(p). Element-wise on numpy arrays
    or torch tensors of one shape."""
    su, sv = fu + bu, fv + bv
    return su * su + sv * sv > OCC_ALPHA1 * ((fu * fu + fv * fv) + (bu * bu + bv * bv)) + OCC_ALPHA2


def occlusion_from_fb(flow_fw: Any, flow_bw: Any) -> Any:
    """Occlusion mask of frame 1 from forward (1->2) and backward (2->1) flow (`fb_occluded`).

    numpy: H x W x 2 arrays -> H x W bool (the backward flow sampled with OpenCV's remap).
    torch: (..., 2, H, W) tensors (the network's layout) -> (..., H, W) bool tensor on the
    same device, computed in fp32 (sampled with `semarflow_core.model.warp.warp`, the
    training losses' sampler, so it equals `training.losses.occlusion_fb`).
    """
    if type(flow_fw).__module__.startswith("torch"):
        return _occlusion_torch(flow_fw, flow_bw)
    fw = np.asarray(flow_fw, dtype=np.float32)
    bw = np.asarray(flow_bw, dtype=np.float32)
    if fw.ndim != 3 or fw.shape[2] != 2 or fw.shape != bw.shape:
        raise InputError(
            f"forward and backward flow must both be H x W x 2, got {fw.shape} and {bw.shape}"
        )
    h, w = fw.shape[:2]
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    bw_warped = cv2.remap(bw, gx + fw[..., 0], gy + fw[..., 1], cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return fb_occluded(fw[..., 0], fw[..., 1], bw_warped[..., 0], bw_warped[..., 1])


def occlusion_fb_torch(flow_fw: Any, flow_bw: Any) -> Any:
    """B x 2 x H x W forward and backward flow -> B x 1 x H x W bool occlusion of frame 1,
    in the dtype of the flows (the training losses' form of `occlusion_from_fb`)."""
    from semarflow_core.model.warp import warp

    bw_warped = warp(flow_bw, flow_fw, padding="zeros")
    return fb_occluded(flow_fw[:, 0:1], flow_fw[:, 1:2], bw_warped[:, 0:1], bw_warped[:, 1:2])


def _occlusion_torch(flow_fw: Any, flow_bw: Any) -> Any:
    if flow_fw.shape != flow_bw.shape or flow_fw.dim() < 3 or flow_fw.shape[-3] != 2:
        raise InputError(
            f"forward and backward flow must both be (..., 2, H, W), got "
            f"{tuple(flow_fw.shape)} and {tuple(flow_bw.shape)}"
        )
    lead = flow_fw.shape[:-3]
    h, w = flow_fw.shape[-2:]
    fw = flow_fw.reshape(-1, 2, h, w).float()
    bw = flow_bw.reshape(-1, 2, h, w).float()
    return occlusion_fb_torch(fw, bw).reshape(*lead, h, w)


def flow_difference(flow: np.ndarray) -> np.ndarray:
    """Local flow difference D (H x W float32): the 3 x 3 range of u and v combined."""
    flow = np.asarray(flow, dtype=np.float32)
    if flow.ndim != 3 or flow.shape[2] != 2 or flow.shape[0] == 0 or flow.shape[1] == 0:
        raise InputError(f"flow must be H x W x 2, got {flow.shape}")
    flow = _finite(flow)
    ranges = cv2.dilate(flow, _KERNEL3) - cv2.erode(flow, _KERNEL3)
    return cv2.magnitude(ranges[..., 0], ranges[..., 1])


def _finite(flow: np.ndarray) -> np.ndarray:
    """`flow` with non-finite values replaced by 0 (no copy when all are finite)."""
    if np.isfinite(flow.sum()):
        return flow
    return np.where(np.isfinite(flow), flow, 0.0).astype(np.float32)


def _within_radius(edges: np.ndarray, radius: int) -> np.ndarray:
    """H x W bool: pixels within Euclidean `radius` px of a True pixel of `edges`."""
    if radius <= 10:  # dilation by a disk: exact and fast for small radii
        yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
        disk = (xx * xx + yy * yy <= radius * radius).astype(np.uint8)
        return cv2.dilate(edges.view(np.uint8), disk) > 0
    dist = cv2.distanceTransform((~edges).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return dist <= radius


def semantic_edges(labels: np.ndarray, classes: Iterable[int]) -> np.ndarray:
    """H x W bool: pixels whose 3 x 3 neighbourhood holds two labels, one of them in `classes`."""
    lab = np.asarray(labels)
    if lab.ndim != 2 or not np.issubdtype(lab.dtype, np.integer):
        raise InputError(f"label map must be an H x W integer array, got {lab.shape} {lab.dtype}")
    lab = lab.astype(np.uint16, copy=False) if lab.dtype != np.uint8 else lab
    differs = cv2.dilate(lab, _KERNEL3) != cv2.erode(lab, _KERNEL3)
    lut = np.zeros(65536 if lab.dtype == np.uint16 else 256, np.uint8)
    lut[np.asarray(tuple(classes), dtype=np.intp)] = 1
    in_cls = lut[lab]
    return differs & (cv2.dilate(in_cls, _KERNEL3) > 0)


def motion_boundaries(
    flow: np.ndarray,
    labels: np.ndarray | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    relative: float = DEFAULT_RELATIVE,
    semantic_radius: int = DEFAULT_SEMANTIC_RADIUS,
    classes: Iterable[int] = BOUNDARY_CLASSES,
) -> np.ndarray:
    """H x W bool motion-boundary mask of `flow` (H x W x 2), gated by trainId `labels`.

    `labels` are Cityscapes trainIds on the pixel grid of `flow`, i.e. of the frame the
    flow starts from (the previous frame of a pair); None gives the ungated boundary.
    See the module docstring.
    """
    s = BoundarySettings(float(threshold), float(relative), semantic_radius, tuple(classes))
    diff = flow_difference(flow)
    flow = _finite(np.asarray(flow, dtype=np.float32))
    mag = cv2.magnitude(flow[..., 0], flow[..., 1])
    mask = (diff > s.threshold) & (diff > s.relative * mag)
    if labels is None:
        return mask
    lab = np.asarray(labels)
    if lab.shape != diff.shape:
        raise InputError(f"label map {lab.shape} and flow {diff.shape[:2]} differ in size")
    edges = semantic_edges(lab, s.classes)
    if not edges.any():
        return np.zeros_like(mask)
    if s.semantic_radius == 0:
        return mask & edges
    return mask & _within_radius(edges, int(s.semantic_radius))
