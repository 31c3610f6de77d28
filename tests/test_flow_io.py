import numpy as np
import pytest

from semarflow_core import flow_io
from semarflow_core.errors import FlowIOError


def _flow(h=7, w=11, seed=0):
    rng = np.random.default_rng(seed)
    # multiples of 1/64: exactly representable in the KITTI encoding
    return (rng.integers(-64 * 200, 64 * 200, size=(h, w, 2)) / 64.0).astype(np.float32)


def test_kitti_png_round_trip_is_bit_exact_with_invalid_pixels(tmp_path):
    flow = _flow()
    valid = np.ones(flow.shape[:2], bool)
    valid[2, 3] = valid[0, 0] = False
    path = tmp_path / "f.png"
    flow_io.write_kitti_png(path, flow, valid)
    back, back_valid = flow_io.read_flow(path)
    np.testing.assert_array_equal(back_valid, valid)
    np.testing.assert_array_equal(back[valid], flow[valid])
    assert (back[~valid] == 0).all()
    assert back.dtype == np.float32


def test_kitti_png_matches_devkit_encoding(tmp_path):
    import cv2

    flow = np.array([[[1.5, -2.25], [0.0, 0.0]]], np.float32)
    path = tmp_path / "f.png"
    flow_io.write_kitti_png(path, flow)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    b, g, r = raw[0, 0]
    assert r == 32768 + 96 and g == 32768 - 144 and b == 1
    # sub-1/64 values truncate like the devkit's uint16 cast
    flow_io.write_kitti_png(path, np.array([[[0.01, -0.01]]], np.float32))
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw[0, 0, 2] == 32768 and raw[0, 0, 1] == 32767


def test_flo_round_trip_exact_including_subpixel_and_invalid(tmp_path):
    rng = np.random.default_rng(1)
    flow = rng.normal(scale=20, size=(5, 9, 2)).astype(np.float32)
    valid = rng.random((5, 9)) > 0.2
    path = tmp_path / "f.flo"
    flow_io.write_flow(path, flow, valid)
    back, back_valid = flow_io.read_flow(path)
    np.testing.assert_array_equal(back_valid, valid)
    np.testing.assert_array_equal(back[valid], flow[valid])
    assert path.stat().st_size == 12 + 8 * 5 * 9


def test_npy_round_trip(tmp_path):
    flow = np.random.default_rng(2).normal(size=(4, 6, 2)).astype(np.float32)
    valid = np.ones((4, 6), bool)
    valid[1, 1] = False
    path = tmp_path / "f.npy"
    flow_io.write_flow(path, flow, valid)
    back, back_valid = flow_io.read_flow(path)
    np.testing.assert_array_equal(back[valid], flow[valid])
    np.testing.assert_array_equal(back_valid, valid)


@pytest.mark.parametrize("content,match", [
    (b"PIEH", "too short"),
    (np.array([1.0], "<f4").tobytes() + np.array([2, 2], "<i4").tobytes(), "magic"),
    (np.array([202021.25], "<f4").tobytes() + np.array([4, 4], "<i4").tobytes() + b"\0" * 10,
     "truncated"),
])
def test_bad_flo_files_raise_clear_error(tmp_path, content, match):
    path = tmp_path / "bad.flo"
    path.write_bytes(content)
    with pytest.raises(FlowIOError, match=match):
        flow_io.read_flow(path)


def test_bad_png_and_wrong_shapes(tmp_path):
    import cv2

    path = tmp_path / "eight_bit.png"
    cv2.imwrite(str(path), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(FlowIOError, match="16-bit"):
        flow_io.read_flow(path)
    trunc = tmp_path / "trunc.png"
    flow_io.write_kitti_png(trunc, _flow())
    trunc.write_bytes(trunc.read_bytes()[:40])
    with pytest.raises(FlowIOError, match=r"trunc\.png"):
        flow_io.read_flow(trunc)
    with pytest.raises(FlowIOError, match="no such file"):
        flow_io.read_flow(tmp_path / "missing.png")
    with pytest.raises(FlowIOError, match="H x W x 2"):
        flow_io.write_flow(tmp_path / "x.flo", np.zeros((4, 4, 3), np.float32))
    with pytest.raises(FlowIOError, match="unknown flow file type"):
        flow_io.read_flow(tmp_path / "x.txt")
    bad_npy = tmp_path / "int.npy"
    np.save(bad_npy, np.zeros((3, 3, 2), np.int32))
    with pytest.raises(FlowIOError, match="floating"):
        flow_io.read_flow(bad_npy)


def test_failed_write_leaves_no_file(tmp_path):
    with pytest.raises(FlowIOError):
        flow_io.write_flow(tmp_path / "x.png", np.zeros((2, 2), np.float32))
    assert list(tmp_path.iterdir()) == []
