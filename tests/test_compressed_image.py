"""CompressedImage decoding (semarflow_core.compressed_image), as image_transport writes it."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from semarflow_core import compressed_image as ci
from semarflow_core.errors import InputError


def _rgb(h: int = 48, w: int = 64) -> np.ndarray:
    y, x = np.mgrid[:h, :w]
    return np.dstack([x * 4 % 256, y * 5 % 256, (x + y) % 256]).astype(np.uint8)


def _msg(fmt: str, data: bytes) -> SimpleNamespace:
    return SimpleNamespace(format=fmt, data=np.frombuffer(data, np.uint8))


def test_parse_format_as_image_transport_writes_it():
    assert ci.parse_format("rgb8; jpeg compressed bgr8") == ("rgb8", "jpeg", "bgr8")
    assert ci.parse_format("mono8; png compressed mono8") == ("mono8", "png", "mono8")
    assert ci.parse_format("jpeg") == (None, "jpeg", None)
    assert ci.parse_format("16UC1; compressedDepth png")[1] == "compresseddepth"


def test_png_camera_image_round_trips_exactly_and_jpeg_closely():
    rgb = _rgb()
    png = ci.encode_compressed(rgb, "png")
    assert png["format"] == "rgb8; png compressed bgr8"
    np.testing.assert_array_equal(ci.to_rgb(_msg(png["format"], png["data"])), rgb)
    jpg = ci.encode_compressed(rgb, "jpeg", quality=95)
    out = ci.to_rgb(_msg(jpg["format"], jpg["data"]))
    assert out.shape == rgb.shape and out.dtype == np.uint8
    assert np.abs(out.astype(int) - rgb).mean() < 4  # colour order right (else ~100)


def test_rgb_packed_jpeg_and_grey_and_format_free_data():
    rgb = _rgb()
    _, data = cv2.imencode(".png", rgb)  # RGB bytes handed to the encoder as they are
    np.testing.assert_array_equal(ci.to_rgb(_msg("rgb8; png compressed rgb8", data.tobytes())),
                                  rgb)
    grey = rgb[:, :, 0].copy()
    _, data = cv2.imencode(".png", grey)
    out = ci.to_rgb(_msg("", data.tobytes()))  # no format: codec from the magic bytes
    np.testing.assert_array_equal(out, np.repeat(grey[:, :, None], 3, axis=2))


def test_label_maps_only_lossless_png():
    labels = (np.arange(48 * 64).reshape(48, 64) % 19).astype(np.uint8)
    png = ci.encode_compressed(labels, "png")
    np.testing.assert_array_equal(ci.to_labels(_msg(png["format"], png["data"]), "trainid"),
                                  labels)
    wide = labels.astype(np.uint16)
    png16 = ci.encode_compressed(wide, "png")
    out = ci.to_labels(_msg(png16["format"], png16["data"]))
    assert out.dtype == np.uint16 and (out == wide).all()
    jpg = ci.encode_compressed(labels, "jpeg")
    with pytest.raises(InputError, match=r"JPEG-compressed label maps are lossy.*PNG"):
        ci.to_labels(_msg(jpg["format"], jpg["data"]))
    colour = ci.encode_compressed(_rgb(), "png")
    with pytest.raises(InputError, match="3 channels"):
        ci.to_labels(_msg(colour["format"], colour["data"]))


def test_bad_compressed_data_raises_one_line_errors():
    with pytest.raises(InputError, match="neither JPEG nor PNG"):
        ci.to_rgb(_msg("jpeg", b"GIF89a........"))
    jpg = ci.encode_compressed(_rgb(), "jpeg")["data"]
    with pytest.raises(InputError, match="cannot decode"):
        ci.to_rgb(_msg("jpeg", jpg[:20]))
    with pytest.raises(InputError, match="no data"):
        ci.to_rgb(_msg("jpeg", b""))
    with pytest.raises(InputError, match="compressedDepth"):
        ci.to_rgb(_msg("16UC1; compressedDepth png", b"\x89PNG\r\n\x1a\n...."))


@pytest.mark.parametrize("damage", ["flipped_byte", "truncated"])
def test_corrupt_png_is_one_line_and_libpng_stays_quiet(damage, capfd):
    """A PNG with a bad CRC or a missing end is refused before OpenCV decodes it, so the
    only line is ours (libpng would print its own 'libpng error: ...' to stderr first)."""
    png = bytearray(ci.encode_compressed(_rgb(), "png")["data"])
    if damage == "flipped_byte":
        png[len(png) // 2] ^= 0xFF
    else:
        png = png[:-30]
    capfd.readouterr()
    with pytest.raises(InputError, match=r"cannot decode \d+ bytes of PNG .*truncated or corrupt"):
        ci.to_rgb(_msg("png", bytes(png)))
    with pytest.raises(InputError, match="truncated or corrupt"):
        ci.to_labels(_msg("mono8; png compressed", bytes(png)))
    assert "libpng" not in capfd.readouterr().err
