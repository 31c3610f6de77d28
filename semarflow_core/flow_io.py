"""Read and write optical flow files: KITTI 16-bit PNG, Middlebury .flo, NumPy .npy.

All readers return ``(flow, valid)``: flow is H x W x 2 float32 (u, v in pixels),
valid is H x W bool. Invalid pixels carry zero flow. Any unreadable or malformed
file raises `FlowIOError` naming the file.

KITTI encoding (devkit ``io_flow.h``): 16-bit RGB PNG, ``u = (R - 2^15) / 64``,
``v = (G - 2^15) / 64``, valid where ``B > 0``; writing clamps ``64 u + 2^15`` to
[0, 65535] and truncates to uint16 exactly as the devkit does.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from semarflow_core.errors import FlowIOError
from semarflow_core.fileutil import atomic_write

FLO_MAGIC = 202021.25
FLO_UNKNOWN = 1e10  # Middlebury's value for "unknown flow"
FLO_UNKNOWN_THRESHOLD = 1e9
FLOW_EXTENSIONS = (".png", ".flo", ".npy")

PathLike = str | os.PathLike[str]


def _check_flow(flow: np.ndarray, path: PathLike) -> np.ndarray:
    arr = np.asarray(flow)
    if arr.ndim != 3 or arr.shape[2] != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise FlowIOError(f"{path}: flow must be H x W x 2, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.floating):
        raise FlowIOError(f"{path}: flow must be floating point, got {arr.dtype}")
    return arr.astype(np.float32, copy=False)


def _check_valid(valid: np.ndarray | None, flow: np.ndarray, path: PathLike) -> np.ndarray:
    finite = np.isfinite(flow).all(axis=2)
    if valid is None:
        return finite
    mask = np.asarray(valid)
    if mask.shape != flow.shape[:2]:
        raise FlowIOError(f"{path}: valid mask shape {mask.shape} != flow shape {flow.shape[:2]}")
    return mask.astype(bool) & finite


def read_kitti_png(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a KITTI 16-bit flow PNG."""
    if not Path(path).is_file():
        raise FlowIOError(f"{path}: no such file")
    from semarflow_core.image_io import check_image_file

    check_image_file(path, "flow PNG", error=FlowIOError)  # size from the header, chunks whole
    raw = cv2.imread(os.fspath(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise FlowIOError(f"{path}: not a readable PNG image (truncated or corrupt?)")
    if raw.dtype != np.uint16 or raw.ndim != 3 or raw.shape[2] != 3:
        raise FlowIOError(
            f"{path}: not a KITTI flow PNG (need 16-bit, 3 channels; got {raw.dtype}, "
            f"shape {raw.shape})"
        )
    b, g, r = raw[..., 0], raw[..., 1], raw[..., 2]  # OpenCV stores BGR
    valid = b > 0
    flow = np.stack([r, g], axis=2).astype(np.float32)
    flow = (flow - 32768.0) / 64.0
    flow[~valid] = 0.0
    return flow, valid


def write_kitti_png(path: PathLike, flow: np.ndarray, valid: np.ndarray | None = None) -> None:
    """Write a KITTI 16-bit flow PNG (devkit encoding, atomic)."""
    flow = _check_flow(flow, path)
    valid = _check_valid(valid, flow, path)
    safe = np.where(valid[..., None], flow, 0.0).astype(np.float32)
    enc = np.clip(safe * np.float32(64.0) + np.float32(32768.0), 0.0, 65535.0).astype(np.uint16)
    out = np.zeros((*flow.shape[:2], 3), dtype=np.uint16)
    out[..., 2] = np.where(valid, enc[..., 0], 0)
    out[..., 1] = np.where(valid, enc[..., 1], 0)
    out[..., 0] = valid.astype(np.uint16)
    with atomic_write(path) as tmp:
        if not cv2.imwrite(os.fspath(tmp), out):
            raise FlowIOError(f"{path}: could not write PNG")


def read_flo(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a Middlebury .flo file (magic 202021.25, int32 width, height, float32 u v)."""
    from semarflow_core.image_io import MAX_IMAGE_PIXELS

    try:
        if not Path(path).is_file():
            raise FlowIOError(f"{path}: no such file")
        if os.path.getsize(path) > 12 + 8 * MAX_IMAGE_PIXELS:  # before reading it whole
            raise FlowIOError(f"{path}: {os.path.getsize(path):,} bytes is larger than a "
                              f".flo of {MAX_IMAGE_PIXELS // 1_000_000} megapixels (the limit)")
        data = Path(path).read_bytes()
    except OSError as exc:
        raise FlowIOError(f"{path}: cannot read ({exc.strerror})") from None
    if len(data) < 12:
        raise FlowIOError(f"{path}: too short for a .flo header ({len(data)} bytes)")
    magic = np.frombuffer(data, dtype="<f4", count=1)[0]
    if magic != np.float32(FLO_MAGIC):
        raise FlowIOError(f"{path}: wrong magic number {magic!r} (not a Middlebury .flo file)")
    width, height = (int(x) for x in np.frombuffer(data, dtype="<i4", count=2, offset=4))
    if width <= 0 or height <= 0 or width > 100_000 or height > 100_000:
        raise FlowIOError(f"{path}: implausible size {width} x {height}")
    expected = 12 + 8 * width * height
    if len(data) != expected:
        raise FlowIOError(
            f"{path}: {len(data)} bytes, expected {expected} for {width} x {height} "
            "(truncated or padded)"
        )
    flow = np.frombuffer(data, dtype="<f4", offset=12).reshape(height, width, 2).astype(np.float32)
    valid = np.isfinite(flow).all(axis=2) & (np.abs(flow) < FLO_UNKNOWN_THRESHOLD).all(axis=2)
    flow = np.where(valid[..., None], flow, 0.0).astype(np.float32)
    return flow, valid


def write_flo(path: PathLike, flow: np.ndarray, valid: np.ndarray | None = None) -> None:
    """Write a Middlebury .flo file; invalid pixels get Middlebury's unknown value 1e10."""
    flow = _check_flow(flow, path)
    valid = _check_valid(valid, flow, path)
    body = np.where(valid[..., None], flow, np.float32(FLO_UNKNOWN)).astype("<f4")
    header = np.array([FLO_MAGIC], "<f4").tobytes() + np.array(
        [flow.shape[1], flow.shape[0]], "<i4"
    ).tobytes()
    with atomic_write(path) as tmp:
        tmp.write_bytes(header + body.tobytes())


def read_npy(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read an H x W x 2 float32 .npy flow (NaN marks invalid pixels)."""
    from semarflow_core.image_io import load_npy

    if not Path(path).is_file():
        raise FlowIOError(f"{path}: no such file")
    flow = _check_flow(load_npy(path, "flow", error=FlowIOError), path)
    valid = np.isfinite(flow).all(axis=2)
    return np.where(valid[..., None], flow, 0.0).astype(np.float32), valid


def write_npy(path: PathLike, flow: np.ndarray, valid: np.ndarray | None = None) -> None:
    """Write an H x W x 2 float32 .npy flow; invalid pixels become NaN."""
    flow = _check_flow(flow, path)
    valid = _check_valid(valid, flow, path)
    out = np.where(valid[..., None], flow, np.nan).astype(np.float32)
    with atomic_write(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, out, allow_pickle=False)


_READERS = {".png": read_kitti_png, ".flo": read_flo, ".npy": read_npy}
_WRITERS = {".png": write_kitti_png, ".flo": write_flo, ".npy": write_npy}


def _suffix(path: PathLike) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in _READERS:
        raise FlowIOError(
            f"{path}: unknown flow file type {suffix or '(none)'!r}; use .png (KITTI), .flo or .npy"
        )
    return suffix


def read_flow(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a flow file by extension; returns (flow H x W x 2 float32, valid H x W bool)."""
    return _READERS[_suffix(path)](path)


def write_flow(path: PathLike, flow: np.ndarray, valid: np.ndarray | None = None) -> None:
    """Write a flow file by extension (.png KITTI 16-bit, .flo, .npy), atomically."""
    _WRITERS[_suffix(path)](path, flow, valid)
