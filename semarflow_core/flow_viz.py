"""Flow visualisation: the Middlebury colour wheel and KITTI-style error images.

`flow_to_color` follows the colour coding of Baker et al. (Middlebury), the one the
optical-flow community uses: hue encodes direction (right = red, down = yellow,
left = cyan-blue, up = violet), saturation the magnitude
normalised by the largest magnitude in the image or by a given `max_flow`.
"""

from __future__ import annotations

import cv2
import numpy as np

from semarflow_core.errors import InputError


def make_colorwheel() -> np.ndarray:
    """The 55-entry Middlebury colour wheel (RGB, float 0..255)."""
    segments = ((15, (255, 0, 0), (255, 255, 0)),  # red -> yellow
                (6, (255, 255, 0), (0, 255, 0)),  # yellow -> green
                (4, (0, 255, 0), (0, 255, 255)),  # green -> cyan
                (11, (0, 255, 255), (0, 0, 255)),  # cyan -> blue
                (13, (0, 0, 255), (255, 0, 255)),  # blue -> magenta
                (6, (255, 0, 255), (255, 0, 0)))  # magenta -> red
    rows = []
    for n, start, end in segments:
        t = np.arange(n, dtype=np.float64)[:, None] / n
        rows.append(np.asarray(start, np.float64) * (1 - t) + np.asarray(end, np.float64) * t)
    return np.floor(np.concatenate(rows, axis=0))


_COLORWHEEL = make_colorwheel()
_WHEEL32 = (_COLORWHEEL / 255.0).astype(np.float32)


def _check_flow(flow: np.ndarray) -> np.ndarray:
    arr = np.asarray(flow)
    if arr.ndim != 3 or arr.shape[2] != 2:
        raise InputError(f"flow must be H x W x 2, got shape {arr.shape}")
    return arr.astype(np.float32, copy=False)


def flow_to_color(flow: np.ndarray, max_flow: float | None = None) -> np.ndarray:
    """Render flow (H x W x 2, pixels) as an H x W x 3 uint8 RGB image.

    Magnitudes are divided by `max_flow` (default: the largest finite magnitude);
    pixels beyond it are drawn darker, non-finite pixels black. Computed in float32
    with OpenCV's polar transform: this runs on every published frame of the node.
    """
    arr = _check_flow(flow)
    u = np.ascontiguousarray(arr[..., 0])
    v = np.ascontiguousarray(arr[..., 1])
    finite = np.isfinite(u) & np.isfinite(v)
    all_finite = bool(finite.all())
    if not all_finite:
        u = np.where(finite, u, np.float32(0))
        v = np.where(finite, v, np.float32(0))
    rad, angle = cv2.cartToPolar(u, v)  # angle of (u, v) in [0, 2 pi)
    if max_flow is None:
        max_flow = float(rad.max()) if rad.size else 0.0
    rad *= np.float32(1.0 / max(float(max_flow), 1e-9))
    ncols = _COLORWHEEL.shape[0]
    # Middlebury: fk = (atan2(-v, -u) / pi + 1) / 2 * (ncols - 1) = angle / (2 pi) * (ncols - 1)
    fk = angle * np.float32((ncols - 1) / (2 * np.pi))
    k0 = fk.astype(np.int32)  # fk >= 0, so truncation is floor
    f = fk - k0
    k1 = k0 + 1
    k1[k1 >= ncols] = 0
    k0[k0 >= ncols] = 0
    inside = rad <= 1.0
    out = np.empty((*u.shape, 3), dtype=np.uint8)
    for ch in range(3):
        wheel = _WHEEL32[:, ch]
        col = wheel[k0] * (1 - f) + wheel[k1] * f
        col = np.where(inside, 1 - rad * (1 - col), col * np.float32(0.75))
        np.clip(col, 0.0, 1.0, out=col)
        out[..., ch] = (col * np.float32(255.0)).astype(np.uint8)
    if not all_finite:
        out[~finite] = 0
    return out


# KITTI devkit error colour map: (lower, upper, R, G, B) on the normalised error.
_KITTI_ERROR_MAP = np.array(
    [
        (0.0, 0.0625, 49, 54, 149), (0.0625, 0.125, 69, 117, 180),
        (0.125, 0.25, 116, 173, 209), (0.25, 0.5, 171, 217, 233),
        (0.5, 1.0, 224, 243, 248), (1.0, 2.0, 254, 224, 144),
        (2.0, 4.0, 253, 174, 97), (4.0, 8.0, 244, 109, 67),
        (8.0, 16.0, 215, 48, 39), (16.0, 1e9, 165, 0, 38),
    ],
    dtype=np.float64,
)


def error_image(flow: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """KITTI-style error image (H x W x 3 uint8 RGB); invalid ground-truth pixels black.

    The error is normalised as in the devkit, ``min(err / 3, 20 err / |gt|)``, so that
    blue means well within the outlier threshold and red means far outside it.
    """
    pred, ref = _check_flow(flow), _check_flow(gt)
    if pred.shape != ref.shape:
        raise InputError(f"flow shape {pred.shape} != ground-truth shape {ref.shape}")
    err = np.linalg.norm(pred.astype(np.float64) - ref, axis=2)
    mag = np.linalg.norm(ref.astype(np.float64), axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        n_err = np.minimum(err / 3.0, np.where(mag > 0, 20.0 * err / mag, np.inf))
    n_err = np.nan_to_num(n_err, nan=0.0, posinf=1e9)
    idx = np.searchsorted(_KITTI_ERROR_MAP[:, 1], n_err, side="right")
    idx = np.clip(idx, 0, len(_KITTI_ERROR_MAP) - 1)
    out = _KITTI_ERROR_MAP[idx, 2:].astype(np.uint8)
    out[~np.asarray(valid, dtype=bool)] = 0
    return out
