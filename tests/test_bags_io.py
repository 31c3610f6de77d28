"""bags.reader + bags.writer: round trips on small MCAP and sqlite3 bags, atomic writing,
error lines, and interoperability with the independent `mcap` + `mcap_ros2` reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bags.errors import BAG_IO_ERRORS, BagError
from bags.reader import BagReader
from bags.typesys import IMAGE_TYPE, header_stamp_ns, jazzy_typestore
from bags.writer import BagWriter
from semarflow_core.errors import SemarflowError

T0 = 1_700_000_000_000_000_000
DT = 100_000_000
H, W = 6, 8


def _frames(n: int = 3) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    rng = np.random.default_rng(0)
    rgb = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(n)]
    sem = [rng.integers(0, 19, (H, W), dtype=np.uint8) for _ in range(n)]
    flow = [rng.normal(size=(H, W, 2)).astype(np.float32) for _ in range(n)]
    return rgb, sem, flow


def _write_bag(path: Path, storage: str, n: int = 3) -> None:
    rgb, sem, flow = _frames(n)
    with BagWriter(path, storage) as w:
        for i in range(n):
            stamp = T0 + i * DT
            w.write_image("/camera/image_raw", stamp, "cam", rgb[i], "rgb8", log_time_ns=stamp + 5)
            w.write_image("/camera/semantic", stamp, "cam", sem[i], "mono8")
            w.write_camera_info(
                "/camera/camera_info", stamp, "cam", [[500, 0, 4], [0, 500, 3], [0, 0, 1]], W, H
            )
            if i > 0:
                w.write_image("/ground_truth/flow", stamp, "cam", flow[i], "32FC2")
        w.set_metadata("semarflow.test", "yes")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    _write_bag(bag, storage)
    assert (bag / "metadata.yaml").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]  # no temporary left behind
    rgb, sem, flow = _frames()
    with BagReader(bag) as r:
        assert r.storage == storage
        assert r.topics == {
            "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
            "/camera/image_raw": IMAGE_TYPE,
            "/camera/semantic": IMAGE_TYPE,
            "/ground_truth/flow": IMAGE_TYPE,
        }
        assert r.counts["/camera/image_raw"] == 3 and r.counts["/ground_truth/flow"] == 2
        assert r.image_topics() == ["/camera/image_raw", "/camera/semantic", "/ground_truth/flow"]
        msgs = list(r.messages())
        assert len(msgs) == 11 == r.message_count
        assert [m.log_time_ns for m in msgs] == sorted(m.log_time_ns for m in msgs)
        imgs = [m for m in msgs if m.topic == "/camera/image_raw"]
        assert [m.index for m in imgs] == [0, 1, 2]
        for i, m in enumerate(imgs):
            assert header_stamp_ns(m.msg) == T0 + i * DT
            assert m.log_time_ns == T0 + i * DT + 5
            assert m.msg.encoding == "rgb8" and m.msg.step == W * 3
            assert m.msg.header.frame_id == "cam"
            np.testing.assert_array_equal(m.msg.data.reshape(H, W, 3), rgb[i])
        sems = [m.msg for m in msgs if m.topic == "/camera/semantic"]
        assert all(s.encoding == "mono8" for s in sems)
        np.testing.assert_array_equal(sems[2].data.reshape(H, W), sem[2])
        flows = [m.msg for m in msgs if m.topic == "/ground_truth/flow"]
        assert flows[0].encoding == "32FC2" and flows[0].step == W * 8
        np.testing.assert_array_equal(flows[0].data.view(np.float32).reshape(H, W, 2), flow[1])
        info = next(m.msg for m in msgs if m.topic == "/camera/camera_info")
        assert info.k[0] == 500 and info.p[2] == 4 and (info.width, info.height) == (W, H)
        only = list(r.messages(["/camera/semantic"], start_ns=T0 + DT))
        assert [m.index for m in only] == [0, 1]
        assert all(m.topic == "/camera/semantic" for m in only)


def test_independent_mcap_reader(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = tmp_path / "bag"
    _write_bag(bag, "mcap")
    rgb, _, flow = _frames()
    files = list(bag.glob("*.mcap"))
    assert len(files) == 1
    seen: dict[str, list] = {}
    with files[0].open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert channel.message_encoding == "cdr"
            seen.setdefault(channel.topic, []).append((schema.name, message, decoded))
    schema, message, img = seen["/camera/image_raw"][1]
    assert schema == "sensor_msgs/msg/Image"
    assert message.log_time == T0 + DT + 5
    assert img.header.stamp.sec * 10**9 + img.header.stamp.nanosec == T0 + DT
    assert img.encoding == "rgb8"
    got = np.frombuffer(bytes(img.data), np.uint8).reshape(H, W, 3)
    np.testing.assert_array_equal(got, rgb[1])
    _, _, fl = seen["/ground_truth/flow"][0]
    got = np.frombuffer(bytes(fl.data), np.float32).reshape(H, W, 2)
    np.testing.assert_array_equal(got, flow[1])
    assert len(seen["/camera/camera_info"]) == 3


def test_writer_is_atomic(tmp_path: Path) -> None:
    bag = tmp_path / "out"
    with pytest.raises(RuntimeError), BagWriter(bag) as w:
        w.write_image("/a", T0, "f", np.zeros((2, 2), np.uint8))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    _write_bag(bag, "mcap", n=1)
    with pytest.raises(BagError, match="exists already"):
        BagWriter(bag)
    with BagWriter(bag, overwrite=True) as w:
        w.write_image("/b", T0, "f", np.zeros((2, 2), np.uint8))
    with BagReader(bag) as r:
        assert list(r.topics) == ["/b"]


def test_writer_rejects_bad_input(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as w:
        with pytest.raises(BagError, match="unknown message type"):
            w.write("/x", "nope_msgs/msg/Nope", object(), T0)
        with pytest.raises(BagError, match="cannot infer"):
            w.write_image("/x", T0, "f", np.zeros((2, 2, 5), np.int64))
        with pytest.raises(BagError, match="9 values"):
            w.write_camera_info("/i", T0, "f", [1, 2, 3], 4, 4)
        w.write_image("/raw16", T0, "f", np.arange(6, dtype=np.uint16).reshape(2, 3), "mono16")
    with BagReader(tmp_path / "b") as r:
        (m,) = list(r.messages())
        assert m.msg.encoding == "mono16" and m.msg.step == 6
        np.testing.assert_array_equal(m.msg.data.view(np.uint16), np.arange(6))


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no such bag"):
        BagReader(tmp_path / "missing")
    (tmp_path / "plain").mkdir()
    with pytest.raises(BagError, match=r"no metadata\.yaml"):
        BagReader(tmp_path / "plain")
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(BagError, match="not a bag"):
        BagReader(tmp_path / "file.txt")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information: [1, 2\n")
    with pytest.raises(BagError, match="cannot open bag") as ei:
        BagReader(broken).__enter__()
    assert "\n" not in str(ei.value) and isinstance(ei.value, SemarflowError)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_truncated_bag(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    _write_bag(bag, storage, n=6)
    (data,) = [p for p in bag.iterdir() if p.suffix in (".mcap", ".db3")]
    raw = data.read_bytes()
    data.write_bytes(raw[: len(raw) // 2])
    pattern = r"bag: (cannot open bag|bag is) .*(truncated|corrupt)"
    with pytest.raises(BagError, match=pattern) as ei, BagReader(bag) as r:
        list(r.messages())
    assert str(bag) in str(ei.value) and "\n" not in str(ei.value)
    # the rosbags / I/O error that caused it is kept (not `from None`)
    assert isinstance(ei.value.__cause__, BAG_IO_ERRORS)


def test_programming_errors_are_not_disguised_as_bag_errors() -> None:
    assert not any(issubclass(t, (TypeError, AttributeError, NameError))
                   for t in BAG_IO_ERRORS)


def test_bad_message_is_skipped_or_reported(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    ts = jazzy_typestore()
    with BagWriter(bag) as w:
        w.write_image("/cam", T0, "f", np.zeros((2, 2), np.uint8))
        w.write_raw("/cam", IMAGE_TYPE, b"\x00\x01\x00\x00garbage", T0 + 1)
        w.write_image("/cam", T0 + 2, "f", np.ones((2, 2), np.uint8))
    assert ts is w.typestore
    with BagReader(bag) as r, pytest.raises(BagError, match=r"topic /cam message 1: cannot"):
        list(r.messages())
    with BagReader(bag) as r:
        got = list(r.messages(on_error="skip"))
        assert [m.index for m in got] == [0, 2]
        assert r.skipped["/cam"] == 1 and "message 1" in r.first_errors[0]


def test_require_topic_lists_image_topics(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    _write_bag(bag, "mcap", n=1)
    with BagReader(bag) as r:
        r.require_topic("/camera/image_raw")
        pattern = r"/nope not in bag .*/camera/image_raw, /camera/semantic"
        with pytest.raises(BagError, match=pattern):
            r.require_topic("/nope")
        with pytest.raises(BagError, match="expected sensor_msgs/msg/Image"):
            r.require_topic("/camera/camera_info")
