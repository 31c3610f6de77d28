"""sensor_msgs/CompressedImage (JPEG / PNG, as image_transport writes them) -> arrays.

Works with anything that has the CompressedImage attributes `format` and `data` (rclpy
or rosbags messages, bytes or arrays). `format` is what compressed_image_transport
writes, `"<original encoding>; <jpeg|png> compressed <compressed encoding>"`
(e.g. `rgb8; jpeg compressed bgr8`, `mono8; png compressed mono8`), or just `jpeg` /
`png` from older drivers; the codec is read from the data's magic bytes, so a missing
or odd `format` does not matter. `compressedDepth` (16-bit depth) is refused.

Camera images decode to H x W x 3 RGB uint8. Semantic maps are accepted only lossless
(PNG, one channel, 8 or 16 bit): JPEG would blur label ids at every edge into ids of
other classes, so it is refused with an InputError naming the fix (docs/node.md).

`to_rgb` / `to_labels` take either message type, so the node, `semarflow replay` and
`semarflow bag2dataset` decode the camera stream through one function.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from semarflow_core import image_msg
from semarflow_core.errors import InputError

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
CAMERA_TYPES = (IMAGE_TYPE, COMPRESSED_TYPE)

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"


def is_compressed(msg: Any) -> bool:
    """True for a CompressedImage-like message (has `format`, no `encoding`)."""
    return hasattr(msg, "format") and not hasattr(msg, "encoding")


def parse_format(fmt: str) -> tuple[str | None, str | None, str | None]:
    """image_transport `format` -> (original encoding, codec, compressed encoding).

    `rgb8; jpeg compressed bgr8` -> ("rgb8", "jpeg", "bgr8"); `png` -> (None, "png", None);
    an unknown string gives Nones (the codec is then read from the data).
    """
    text = " ".join(str(fmt).lower().split())
    original = None
    if ";" in text:
        original, text = (part.strip() for part in text.split(";", 1))
    words = text.split()
    codec = next((w for w in words if w in ("jpeg", "jpg", "png", "compresseddepth")), None)
    codec = "jpeg" if codec == "jpg" else codec
    compressed = words[-1] if len(words) >= 3 and words[-2] == "compressed" else None
    return original or None, codec, compressed


def _payload(msg: Any, what: str) -> tuple[np.ndarray, str, str]:
    """(data as uint8 array, codec from the magic bytes, format string)."""
    try:
        fmt, data = str(msg.format), msg.data
    except AttributeError as exc:
        raise InputError(f"{what}: not a CompressedImage-like message ({exc})") from None
    buf = image_msg._as_bytes(data, what)
    if buf.size == 0:
        raise InputError(f"{what}: compressed image has no data")
    head = buf[:8].tobytes()
    if parse_format(fmt)[1] == "compresseddepth":
        raise InputError(f"{what}: compressedDepth images are not supported (format {fmt!r})")
    if head.startswith(_PNG_MAGIC):
        codec = "png"
    elif head.startswith(_JPEG_MAGIC):
        codec = "jpeg"
    else:
        raise InputError(
            f"{what}: compressed data is neither JPEG nor PNG (format {fmt!r}, first bytes "
            f"{head[:4].hex()})")
    return buf, codec, fmt


def _check_header_size(buf: np.ndarray, codec: str, fmt: str, what: str) -> None:
    """Refuse data whose header claims more pixels than `image_io.MAX_IMAGE_PIXELS`,
    before decoding it (a few bytes can claim gigabytes; docs/data_safety.md), and PNG
    data with a truncated or corrupt chunk (so libpng never prints its own error first)."""
    import io

    from PIL import Image

    from semarflow_core.image_io import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, png_chunk_problem

    data = buf.tobytes()
    try:
        with Image.open(io.BytesIO(data)) as im:
            w, h = im.size
    except Image.DecompressionBombError:
        raise InputError(f"{what}: {codec.upper()} header claims more than "
                         f"{MAX_IMAGE_PIXELS // 1_000_000} megapixels (the limit); "
                         "not decoded") from None
    except Exception:  # Pillow cannot parse the header: OpenCV's decode will say so
        return
    if w > MAX_IMAGE_SIDE or h > MAX_IMAGE_SIDE or w * h > MAX_IMAGE_PIXELS:
        raise InputError(f"{what}: {codec.upper()} header claims {w} x {h} pixels, more than "
                         f"the limit of {MAX_IMAGE_PIXELS // 1_000_000} megapixels; not decoded")
    why = png_chunk_problem(io.BytesIO(data)) if codec == "png" else None
    if why is not None:
        raise InputError(f"{what}: cannot decode {buf.size} bytes of PNG (format {fmt!r}; "
                         f"truncated or corrupt: {why})")


def _decode(buf: np.ndarray, codec: str, fmt: str, what: str) -> np.ndarray:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Pillow's DecompressionBombWarning
        _check_header_size(buf, codec, fmt, what)
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    if img is None or img.size == 0:
        raise InputError(
            f"{what}: cannot decode {buf.size} bytes of {codec.upper()} (format {fmt!r}; "
            "truncated or corrupt)")
    return img


def compressed_to_rgb(msg: Any) -> np.ndarray:
    """Camera CompressedImage (JPEG or PNG; colour or grey) -> H x W x 3 uint8 RGB."""
    buf, codec, fmt = _payload(msg, "image")
    img = _decode(buf, codec, fmt, "image")
    if img.dtype == np.uint16:  # 16-bit PNG camera image: keep the high byte
        img = (img >> 8).astype(np.uint8)
    if img.dtype != np.uint8:
        raise InputError(f"image: compressed image has unsupported pixel type {img.dtype}")
    if img.ndim == 2:
        return np.repeat(img[:, :, None], 3, axis=2)
    if img.shape[2] == 4:
        img = img[:, :, :3]
    if img.shape[2] != 3:
        raise InputError(f"image: compressed image has {img.shape[2]} channels")
    _, _, packed = parse_format(fmt)
    if packed is not None and packed.startswith("rgb"):
        return np.ascontiguousarray(img)  # the encoder was given RGB bytes
    return np.ascontiguousarray(img[:, :, ::-1])  # OpenCV decodes to BGR


def compressed_to_labels(msg: Any, label_format: str | None = None) -> np.ndarray:
    """Label-map CompressedImage -> H x W uint8/uint16; PNG only (lossless), one channel."""
    buf, codec, fmt = _payload(msg, "semantic map")
    if codec != "png":
        raise InputError(
            f"semantic map: {codec.upper()}-compressed label maps are lossy (ids change at "
            f"every edge; format {fmt!r}); record or publish them as PNG (image_transport "
            "png, `mono8; png compressed mono8`) or as a raw sensor_msgs/Image")
    img = _decode(buf, codec, fmt, "semantic map")
    if img.ndim != 2:
        raise InputError(
            f"semantic map: PNG has {img.shape[2]} channels; expected a single-channel "
            "label map (mono8 or mono16)")
    if img.dtype not in (np.uint8, np.uint16):
        raise InputError(f"semantic map: PNG has unsupported pixel type {img.dtype}")
    labels = np.ascontiguousarray(img)
    if label_format is not None:
        image_msg.validate_labels(labels, label_format)
    return labels


def to_rgb(msg: Any) -> np.ndarray:
    """Camera Image or CompressedImage -> H x W x 3 uint8 RGB."""
    return compressed_to_rgb(msg) if is_compressed(msg) else image_msg.image_to_rgb(msg)


def to_labels(msg: Any, label_format: str | None = None) -> np.ndarray:
    """Label-map Image or (PNG) CompressedImage -> H x W uint8/uint16."""
    if is_compressed(msg):
        return compressed_to_labels(msg, label_format)
    return image_msg.image_to_labels(msg, label_format)


def encode_compressed(array: np.ndarray, codec: str = "jpeg", quality: int = 90
                      ) -> dict[str, Any]:
    """H x W x 3 RGB or H x W grey/label uint8 -> CompressedImage fields `format`, `data`,
    as compressed_image_transport writes them (colour is compressed as bgr8)."""
    arr = np.ascontiguousarray(array)
    if codec not in ("jpeg", "png"):
        raise InputError(f"unknown codec {codec!r} (expected jpeg or png)")
    if arr.ndim == 3 and arr.shape[2] == 3 and arr.dtype == np.uint8:
        src, original, packed = arr[:, :, ::-1], "rgb8", "bgr8"
    elif arr.ndim == 2 and arr.dtype in (np.uint8, np.uint16):
        src = arr
        original = packed = "mono8" if arr.dtype == np.uint8 else "mono16"
    else:
        raise InputError(f"cannot compress an array of shape {arr.shape} and dtype {arr.dtype}")
    params = ([cv2.IMWRITE_JPEG_QUALITY, int(quality)] if codec == "jpeg"
              else [cv2.IMWRITE_PNG_COMPRESSION, 1])
    ok, data = cv2.imencode(".jpg" if codec == "jpeg" else ".png", src, params)
    if not ok:
        raise InputError(f"OpenCV cannot encode a {arr.shape} {arr.dtype} array as {codec}")
    return {"format": f"{original}; {codec} compressed {packed}", "data": data.tobytes()}
