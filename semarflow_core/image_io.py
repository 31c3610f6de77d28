"""Image files in: the size checked from the header before anything is decoded, then read
as the image it is (8- or 16-bit grey, RGB, RGBA, palette).

A 661-byte PNG can claim 100000 x 100000 pixels; decoding it would need 30 GB. Every
command that reads image files (`infer`, `eval`, flow PNGs) first opens them lazily with
Pillow, which parses only the header, and refuses anything over `MAX_IMAGE_PIXELS`
(50 megapixels, e.g. 8192 x 6104) or `MAX_IMAGE_SIDE` (16384 px) with one line, and PNGs
whose chunks are truncated or corrupt (so libpng never prints its own error first).
Limits and formats: docs/data_safety.md.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path
from typing import BinaryIO

import numpy as np

from semarflow_core.errors import InputError

MAX_IMAGE_PIXELS = 50_000_000
MAX_IMAGE_SIDE = 16384
_BOMB_SIZE = re.compile(r"\((\d+) pixels\)")

PathLike = str | os.PathLike[str]


def _too_large(path: PathLike, width: int, height: int) -> str | None:
    if width > MAX_IMAGE_SIDE or height > MAX_IMAGE_SIDE or width * height > MAX_IMAGE_PIXELS:
        return (f"{path}: image of {width} x {height} pixels (from its header) is larger than "
                f"the limit of {MAX_IMAGE_PIXELS // 1_000_000} megapixels and "
                f"{MAX_IMAGE_SIDE} px a side; refusing to decode it")
    return None


def open_image(path: PathLike, what: str = "image", error: type[Exception] = InputError):
    """`PIL.Image` of `path`, opened lazily (header only) with its size checked; PNGs are
    also checked for truncated or corrupt chunks. Use as a context manager."""
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    if not p.exists():
        raise error(f"{what} not found: {p}")
    if p.is_dir():
        raise error(f"{p}: is a directory, not an {what} file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(p)
    except Image.DecompressionBombError as exc:
        m = _BOMB_SIZE.search(str(exc))
        pixels = f"{int(m.group(1)):,} pixels" if m else "too many pixels"
        raise error(f"{p}: header claims {pixels}, more than the limit of "
                    f"{MAX_IMAGE_PIXELS // 1_000_000} megapixels; refusing to decode it") from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise error(f"cannot read {what} {p}: {_why(exc)}") from None
    problem = _too_large(p, *im.size)
    if problem is None and im.format == "PNG":
        problem = _png_problem(p)
    if problem is not None:
        im.close()
        raise error(problem)
    return im


def png_chunk_problem(source: PathLike | BinaryIO) -> str | None:
    """None if every chunk of the PNG (a path or a binary file object) is complete with a
    correct CRC, else why not; decodes nothing, so libpng never prints its own error."""
    from PIL import Image

    try:
        with Image.open(source) as probe:
            probe.verify()
    except Exception as exc:  # Pillow raises many kinds here (struct.error, EOFError, ...)
        return _why(exc)
    return None


def _png_problem(path: Path) -> str | None:
    why = png_chunk_problem(path)
    return None if why is None else f"cannot read PNG {path}: {why} (truncated or corrupt file)"


def _why(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def check_image_file(path: PathLike, what: str = "image",
                     error: type[Exception] = InputError) -> tuple[int, int]:
    """(width, height) of an image file, checked as `open_image` checks it."""
    with open_image(path, what, error) as im:
        return im.size


def to_rgb8(im, path: PathLike) -> np.ndarray:
    """H x W x 3 uint8 RGB of a Pillow image of any common mode: 16-bit grey (`I;16*`,
    or `I` holding 16-bit values) is scaled to 8 bits, not clipped to white; RGBA and
    LA lose their alpha; palette images are expanded. Float images are refused."""
    mode = im.mode
    if mode.startswith("I;16") or mode == "I":
        arr = np.asarray(im).astype(np.int64)
        if arr.size and (arr.min() < 0 or arr.max() > 65535):
            raise InputError(f"{path}: {mode} image with values outside 0..65535; "
                             "give an 8- or 16-bit image")
        grey = ((arr * 255 + 32767) // 65535).astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=2)
    if mode == "F":
        raise InputError(f"{path}: floating-point image (mode F); give an 8- or 16-bit image")
    return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()


def read_rgb(path: PathLike) -> np.ndarray:
    """H x W x 3 uint8 RGB from any image file Pillow reads (size checked first)."""
    with open_image(path) as im:
        try:
            im.load()
        except (OSError, ValueError, SyntaxError) as exc:
            raise InputError(f"cannot read image {path}: {_why(exc)}") from None
        return to_rgb8(im, path)


def load_npy(path: PathLike, what: str = "array",
             error: type[Exception] = InputError) -> np.ndarray:
    """A .npy array whose header shape is checked against the file size and the image
    limits before it is read (a tiny file can claim 75 GB). No pickles."""
    p = Path(path)
    try:
        arr = np.load(p, mmap_mode="r", allow_pickle=False)
    except FileNotFoundError:
        raise error(f"{what} not found: {p}") from None
    except (OSError, ValueError, EOFError) as exc:
        raise error(f"{p}: not a readable .npy {what} ({_why(exc)}; truncated?)") from None
    if not isinstance(arr, np.ndarray):
        raise error(f"{p}: not a single .npy array")
    h, w = arr.shape[:2] if arr.ndim >= 2 else (arr.size, 1)
    problem = _too_large(p, int(w), int(h))
    if problem is None and arr.size > 4 * MAX_IMAGE_PIXELS:
        problem = f"{p}: array of shape {arr.shape} is too large to be an image"
    if problem is not None:
        raise error(problem)
    return np.array(arr)
