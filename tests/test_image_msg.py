"""Unit tests of the Image <-> numpy conversions (rclpy and rosbags message types)."""

import array
from types import SimpleNamespace

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import Image as RclpyImage

from semarflow_core.errors import InputError
from semarflow_core.image_msg import (
    flow_to_fields,
    image_to_flow,
    image_to_labels,
    image_to_rgb,
    mono8_to_fields,
    rgb_to_fields,
    to_fields,
    validate_labels,
)

_TS = get_typestore(Stores.ROS2_JAZZY)
BagImage = _TS.types["sensor_msgs/msg/Image"]
BagHeader = _TS.types["std_msgs/msg/Header"]
BagTime = _TS.types["builtin_interfaces/msg/Time"]

RNG = np.random.default_rng(0)
RGB = RNG.integers(0, 256, (5, 7, 3), dtype=np.uint8)


def pack(pixels: np.ndarray, encoding: str, pad: int = 0, big: bool = False):
    """Raw rows (with `pad` extra bytes per row) as (step, bytes)."""
    h = pixels.shape[0]
    dt = pixels.dtype.newbyteorder(">" if big else "<")
    rows = pixels.astype(dt).reshape(h, -1).view(np.uint8)
    rows = np.concatenate([rows, np.full((h, pad), 0xAB, np.uint8)], axis=1)
    return rows.shape[1], rows.tobytes()


def make(kind, pixels, encoding, pad=0, big=False):
    step, data = pack(pixels, encoding, pad, big)
    h, w = pixels.shape[:2]
    if kind == "rclpy":
        msg = RclpyImage(height=h, width=w, encoding=encoding, is_bigendian=int(big), step=step)
        msg.data = array.array("B", data)
        return msg
    if kind == "rosbags":
        return BagImage(header=BagHeader(stamp=BagTime(sec=0, nanosec=0), frame_id="cam"),
                        height=h, width=w, encoding=encoding, is_bigendian=int(big), step=step,
                        data=np.frombuffer(data, np.uint8).copy())
    return SimpleNamespace(height=h, width=w, encoding=encoding, is_bigendian=big, step=step,
                           data=data)


KINDS = ["rclpy", "rosbags", "bytes"]
COLOR_CASES = {
    "rgb8": RGB,
    "bgr8": RGB[:, :, ::-1],
    "rgba8": np.dstack([RGB, np.full(RGB.shape[:2], 9, np.uint8)]),
    "bgra8": np.dstack([RGB[:, :, ::-1], np.full(RGB.shape[:2], 9, np.uint8)]),
}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("encoding", list(COLOR_CASES))
@pytest.mark.parametrize("pad", [0, 3])
def test_color_encodings_to_rgb(kind, encoding, pad):
    out = image_to_rgb(make(kind, COLOR_CASES[encoding], encoding, pad))
    assert out.dtype == np.uint8 and out.shape == (5, 7, 3) and out.flags.c_contiguous
    np.testing.assert_array_equal(out, RGB)


@pytest.mark.parametrize("kind", KINDS)
def test_mono8_image_is_replicated_to_rgb(kind):
    gray = RGB[:, :, 0]
    out = image_to_rgb(make(kind, gray[:, :, None], "mono8", pad=1))
    np.testing.assert_array_equal(out, np.dstack([gray] * 3))


def test_rgb_result_is_an_independent_writable_copy():
    msg = make("rclpy", RGB, "rgb8")
    out = image_to_rgb(msg)
    out[:] = 0
    np.testing.assert_array_equal(image_to_rgb(msg), RGB)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("encoding", ["mono8", "8UC1"])
def test_labels_mono8(kind, encoding):
    lab = RNG.integers(0, 19, (4, 6), dtype=np.uint8)
    out = image_to_labels(make(kind, lab[:, :, None], encoding, pad=2), "trainid")
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, lab)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("big", [False, True])
@pytest.mark.parametrize("encoding", ["mono16", "16UC1"])
def test_labels_mono16_both_byte_orders(kind, big, encoding):
    lab = RNG.integers(0, 34, (4, 6)).astype(np.uint16)
    lab[0, 0] = 255
    out = image_to_labels(make(kind, lab[:, :, None], encoding, pad=2, big=big), "labelid")
    assert out.dtype == np.uint16 and out.dtype.isnative
    np.testing.assert_array_equal(out, lab)


def test_label_range_checked_per_format():
    lab = np.array([[0, 18, 255]], np.uint8)
    validate_labels(lab, "trainid")
    with pytest.raises(InputError, match="outside the trainid range"):
        validate_labels(np.array([[19]], np.uint8), "trainid")
    validate_labels(np.array([[33, 255]], np.uint16), "labelid")
    with pytest.raises(InputError, match="labelid"):
        image_to_labels(make("bytes", np.array([[[34]]], np.uint8), "mono8"), "labelid")
    with pytest.raises(InputError, match="unknown label format"):
        validate_labels(lab, "ade20k")
    # 16-bit values beyond 255 are out of range too
    with pytest.raises(InputError):
        validate_labels(np.array([[256 + 3]], np.uint16), "trainid")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("big", [False, True])
def test_flow_roundtrip_and_byte_order(kind, big):
    flow = RNG.normal(size=(3, 4, 2)).astype(np.float32) * 10
    out = image_to_flow(make(kind, flow, "32FC2", pad=4, big=big))
    assert out.dtype == np.float32 and out.dtype.isnative
    np.testing.assert_array_equal(out, flow)


def test_fields_roundtrip_through_both_message_types():
    flow = RNG.normal(size=(3, 4, 2)).astype(np.float32)
    for fields, back, ref in [
        (rgb_to_fields(RGB), image_to_rgb, RGB),
        (flow_to_fields(flow.astype(np.float64)), image_to_flow, flow),
    ]:
        assert isinstance(fields["data"], bytes)
        rmsg = RclpyImage(**{k: v for k, v in fields.items() if k != "data"})
        rmsg.data = array.array("B", fields["data"])
        np.testing.assert_array_equal(back(rmsg), ref)
        bmsg = BagImage(header=BagHeader(stamp=BagTime(sec=1, nanosec=2), frame_id="c"),
                        **{**fields, "data": np.frombuffer(fields["data"], np.uint8)})
        np.testing.assert_array_equal(back(bmsg), ref)
    f = flow_to_fields(flow)
    assert (f["encoding"], f["step"], f["height"], f["width"]) == ("32FC2", 32, 3, 4)
    assert f["is_bigendian"] is False


def test_mono8_fields_from_bool_and_uint8():
    mask = np.zeros((2, 3), bool)
    mask[1, 2] = True
    f = mono8_to_fields(mask)
    assert f["encoding"] == "mono8" and f["step"] == 3
    assert f["data"] == bytes([0, 0, 0, 0, 0, 255])
    assert mono8_to_fields(np.full((2, 3), 7, np.uint8))["data"] == bytes([7] * 6)


@pytest.mark.parametrize("bad", [
    lambda a: rgb_to_fields(a[:, :, :2]),
    lambda a: rgb_to_fields(a.astype(np.float32)),
    lambda a: mono8_to_fields(a),
    lambda a: flow_to_fields(a),
    lambda a: rgb_to_fields(a[:0]),
])
def test_fields_reject_wrong_arrays(bad):
    with pytest.raises(InputError):
        bad(RGB)


def _broken(**change):
    msg = make("bytes", RGB, "rgb8")
    for k, v in change.items():
        setattr(msg, k, v)
    return msg


@pytest.mark.parametrize("msg, match", [
    (_broken(encoding="yuv422"), "unsupported encoding"),
    (_broken(encoding="32FC1"), "unsupported encoding"),
    (_broken(data=b"\0" * (5 * 21 - 1)), "truncated"),
    (_broken(data=b"\0" * (5 * 21 + 1)), "padded"),
    (_broken(step=20), "step 20 is smaller"),
    (_broken(step=22), "truncated"),
    (_broken(height=0, data=b""), "zero-sized"),
    (_broken(width=0, step=0, data=b""), "zero-sized"),
    (SimpleNamespace(height=1), "not an Image-like"),
])
def test_malformed_messages_raise_input_error(msg, match):
    with pytest.raises(InputError, match=match):
        image_to_rgb(msg)


def test_wrong_kind_of_image_for_each_role():
    with pytest.raises(InputError, match="semantic map: unsupported encoding 'rgb8'"):
        image_to_labels(make("bytes", RGB, "rgb8"))
    with pytest.raises(InputError, match="flow"):
        image_to_flow(make("bytes", RGB, "rgb8"))
    with pytest.raises(InputError, match="dtype"):
        image_to_rgb(SimpleNamespace(height=1, width=1, encoding="rgb8", is_bigendian=0,
                                     step=3, data=np.zeros(3, np.int32)))


def test_to_fields_infers_the_encoding_and_writes_other_encodings_byte_for_byte():
    flow = RNG.normal(size=(3, 4, 2)).astype(np.float32)
    assert to_fields(RGB) == rgb_to_fields(RGB)
    assert to_fields(RGB[..., 0]) == mono8_to_fields(RGB[..., 0])
    assert to_fields(flow) == flow_to_fields(flow)
    big = np.arange(12, dtype=">u2").reshape(3, 4)  # a big-endian array: written native
    f = to_fields(big, "mono16")
    assert (f["encoding"], f["step"], f["is_bigendian"]) == ("mono16", 8, False)
    np.testing.assert_array_equal(image_to_labels(SimpleNamespace(**f)), big)
    bgr = to_fields(RGB[:, :, ::-1], "bgr8")
    np.testing.assert_array_equal(image_to_rgb(SimpleNamespace(**bgr)), RGB)
    with pytest.raises(InputError, match="cannot infer"):
        to_fields(np.zeros((2, 2, 5), np.int64))
    with pytest.raises(InputError, match="H x W or H x W x C"):
        to_fields(np.zeros((2, 2, 2, 2), np.uint8), "32FC4")

