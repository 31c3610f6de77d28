"""Conversions between sensor_msgs/Image-like objects and numpy arrays (no ROS needed;
CompressedImage: `semarflow_core.compressed_image`).

Works with anything that has the Image attributes `height, width, encoding,
is_bigendian, step, data`: rclpy messages (`data` is an `array.array('B')`), rosbags
messages (`data` is a numpy uint8 array), bytes, or lists. Every check that a malformed
message could fail raises `InputError` with a one-line reason, so a node can warn and
drop the message instead of crashing.

Outgoing messages are described by plain field dicts
(`height, width, encoding, is_bigendian, step, data: bytes`) that a caller copies into
whatever Image type it publishes (the node) or writes (`bags.writer`): `to_fields` for
any array, `rgb_to_fields` / `mono8_to_fields` / `flow_to_fields` for the node's outputs.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from semarflow_core.errors import InputError

# encoding -> (channels, numpy dtype). Names as in sensor_msgs/image_encodings.hpp.
_LAYOUT: dict[str, tuple[int, np.dtype]] = {
    "rgb8": (3, np.dtype(np.uint8)),
    "bgr8": (3, np.dtype(np.uint8)),
    "rgba8": (4, np.dtype(np.uint8)),
    "bgra8": (4, np.dtype(np.uint8)),
    "mono8": (1, np.dtype(np.uint8)),
    "8uc1": (1, np.dtype(np.uint8)),
    "mono16": (1, np.dtype(np.uint16)),
    "16uc1": (1, np.dtype(np.uint16)),
    "32fc2": (2, np.dtype(np.float32)),
}

IMAGE_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8")
LABEL_ENCODINGS = ("mono8", "8UC1", "mono16", "16UC1")
FLOW_ENCODING = "32FC2"

_NATIVE_BIG = sys.byteorder == "big"


def _decode(msg: Any, allowed: tuple[str, ...], what: str) -> tuple[np.ndarray, str]:
    """Validate `msg` and return its pixels as an H x W x C array (a view when possible)."""
    try:
        height, width = int(msg.height), int(msg.width)
        step, encoding = int(msg.step), str(msg.encoding)
        big = bool(msg.is_bigendian)
        data = msg.data
    except (AttributeError, TypeError, ValueError) as exc:
        raise InputError(f"{what}: not an Image-like message ({exc})") from None
    enc = encoding.lower()
    if enc not in {a.lower() for a in allowed}:
        raise InputError(
            f"{what}: unsupported encoding {encoding!r} (expected one of {', '.join(allowed)})"
        )
    if height <= 0 or width <= 0:
        raise InputError(f"{what}: zero-sized image ({height}x{width}, HxW)")
    channels, dtype = _LAYOUT[enc]
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes:
        raise InputError(
            f"{what}: step {step} is smaller than width x pixel size = {row_bytes} bytes"
        )
    buf = _as_bytes(data, what)
    if buf.size != step * height:
        raise InputError(
            f"{what}: data has {buf.size} bytes, expected step x height = {step * height}"
            f" ({'truncated' if buf.size < step * height else 'padded'} message)"
        )
    rows = buf.reshape(height, step)[:, :row_bytes]
    if dtype.itemsize > 1:
        dt = dtype.newbyteorder(">" if big else "<")
        pixels = np.ascontiguousarray(rows).view(dt).reshape(height, width, channels)
        if dt.byteorder not in ("=", "|") and (dt.byteorder == ">") != _NATIVE_BIG:
            pixels = pixels.astype(dtype)  # to native byte order
    else:
        pixels = rows.reshape(height, width, channels)
    return pixels, enc


def _as_bytes(data: Any, what: str) -> np.ndarray:
    """Flat uint8 view of a message's `data` field (buffer, numpy array or int list)."""
    if isinstance(data, np.ndarray):
        if data.dtype != np.uint8:
            raise InputError(f"{what}: data array has dtype {data.dtype}, expected uint8")
        return data.reshape(-1)
    try:
        return np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)
    except TypeError:
        try:
            return np.asarray(data, dtype=np.uint8).reshape(-1)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"{what}: unreadable data field ({exc})") from None


def image_to_rgb(msg: Any) -> np.ndarray:
    """Camera Image (rgb8, bgr8, rgba8, bgra8, mono8) -> H x W x 3 uint8 RGB (a copy)."""
    pixels, enc = _decode(msg, IMAGE_ENCODINGS, "image")
    if enc == "rgb8":
        return np.array(pixels)
    if enc == "bgr8":
        return np.ascontiguousarray(pixels[:, :, ::-1])
    if enc == "rgba8":
        return np.ascontiguousarray(pixels[:, :, :3])
    if enc == "bgra8":
        return np.ascontiguousarray(pixels[:, :, 2::-1])
    return np.repeat(pixels, 3, axis=2)  # mono8


def image_to_labels(msg: Any, label_format: str | None = None) -> np.ndarray:
    """Label-map Image (mono8/8UC1 -> uint8, mono16/16UC1 -> uint16) -> H x W (a copy).

    With `label_format` ("trainid" or "labelid") the values are also checked
    (see `validate_labels`).
    """
    pixels, _ = _decode(msg, LABEL_ENCODINGS, "semantic map")
    labels = np.array(pixels[:, :, 0])
    if label_format is not None:
        validate_labels(labels, label_format)
    return labels


def validate_labels(labels: np.ndarray, label_format: str) -> None:
    """Raise InputError unless every value is a valid id of `label_format` or 255 (ignore).

    trainid: 0..18 (Cityscapes trainIds); labelid: 0..33 (Cityscapes labelIds). The one
    validator is `semarflow_core.labels.validate_label_map`.
    """
    from semarflow_core.labels import validate_label_map

    validate_label_map(labels, label_format, source="semantic map",
                       hint="--semantic-format labelid (node: -p semantic_format:=labelid)")


def image_to_flow(msg: Any) -> np.ndarray:
    """Flow Image (32FC2, u v in pixels) -> H x W x 2 float32 (a copy)."""
    pixels, _ = _decode(msg, (FLOW_ENCODING,), "flow")
    return np.array(pixels, dtype=np.float32)


def _fields(arr: np.ndarray, encoding: str) -> dict[str, Any]:
    """The one field writer: rows of `arr` in native byte order (a non-native array is
    converted), `is_bigendian` saying which that is."""
    arr = np.ascontiguousarray(arr)
    if arr.dtype.byteorder not in ("=", "|") and (arr.dtype.byteorder == ">") != _NATIVE_BIG:
        arr = arr.astype(arr.dtype.newbyteorder("="))
    height, width = arr.shape[:2]
    if height == 0 or width == 0:
        raise InputError(f"cannot encode a zero-sized {encoding} image ({height}x{width}, HxW)")
    return {
        "height": int(height),
        "width": int(width),
        "encoding": encoding,
        "is_bigendian": bool(_NATIVE_BIG and arr.dtype.itemsize > 1),
        "step": int(arr.strides[0]),
        "data": arr.tobytes(),
    }


def rgb_to_fields(arr: np.ndarray) -> dict[str, Any]:
    """H x W x 3 uint8 RGB -> rgb8 Image fields."""
    arr = np.asarray(arr)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise InputError(f"rgb image must be H x W x 3 uint8, got {arr.shape} {arr.dtype}")
    return _fields(arr, "rgb8")


def mono8_to_fields(arr: np.ndarray) -> dict[str, Any]:
    """H x W uint8 (or bool, written as 0/255) -> mono8 Image fields."""
    arr = np.asarray(arr)
    if arr.dtype == np.bool_:
        arr = arr.astype(np.uint8) * np.uint8(255)
    if arr.ndim != 2 or arr.dtype != np.uint8:
        raise InputError(f"mono8 image must be H x W uint8 or bool, got {arr.shape} {arr.dtype}")
    return _fields(arr, "mono8")


def flow_to_fields(flow: np.ndarray) -> dict[str, Any]:
    """H x W x 2 flow (u, v in pixels) -> 32FC2 Image fields (native byte order)."""
    flow = np.asarray(flow)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise InputError(f"flow must be H x W x 2, got {flow.shape}")
    return _fields(flow.astype(np.float32, copy=False), FLOW_ENCODING)


def to_fields(array: np.ndarray, encoding: str | None = None) -> dict[str, Any]:
    """Image fields of any array: rgb8 (H x W x 3 uint8), mono8 (H x W uint8) and 32FC2
    (H x W x 2 float32) checked as above; other encodings (bgr8, mono16, 32FC1, ...) byte
    for byte. Without `encoding` it follows from the array's shape and dtype."""
    arr = np.asarray(array)
    if encoding is None:
        if arr.dtype == np.uint8 and arr.ndim == 3 and arr.shape[2] == 3:
            encoding = "rgb8"
        elif arr.dtype == np.uint8 and arr.ndim == 2:
            encoding = "mono8"
        elif arr.dtype == np.float32 and arr.ndim == 3 and arr.shape[2] == 2:
            encoding = FLOW_ENCODING
        else:
            raise InputError(f"cannot infer an image encoding for an array of shape "
                             f"{arr.shape} and dtype {arr.dtype}; pass encoding=")
    if encoding == "rgb8":
        return rgb_to_fields(arr)
    if encoding == "mono8":
        return mono8_to_fields(arr)
    if encoding == FLOW_ENCODING:
        return flow_to_fields(arr)
    if arr.ndim not in (2, 3):
        raise InputError(f"image array must be H x W or H x W x C, got shape {arr.shape}")
    return _fields(arr, encoding)
