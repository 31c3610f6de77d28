"""`semarflow replay`: pairing, outputs, metrics, copy-input, windows and error handling.

Most tests use an oracle estimator (it returns the bag's known translation) so the
plumbing is checked exactly (EPE 0); one test runs the real FlowEstimator with a small
random-init checkpoint, through the command line."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from bags.errors import BagError
from bags.reader import BagReader
from bags.replay import METRICS_FILE, ReplayOptions, replay_bag
from bags.synthetic import T0_NS, translation_frames, write_translation_bag
from bags.typesys import header_stamp_ns
from bags.writer import BagWriter
from semarflow_core.errors import InputError
from semarflow_ros.cli import main

SHIFT = (2, 1)
SIZE = (32, 48)


@dataclass
class _Res:
    forward: np.ndarray
    backward: np.ndarray | None


class OracleEstimator:
    """Returns the true translation; counts calls and checks inputs like the real one."""

    uses_semantics = True
    device = "cpu"
    precision = "fp32"

    def __init__(self, shift: tuple[int, int] = SHIFT, bias: float = 0.0) -> None:
        self.shift, self.bias, self.calls = shift, bias, []

    def estimate(self, image1, image2, labels1=None, labels2=None, backward=False):
        assert image1.dtype == np.uint8 and image1.shape[2] == 3
        assert labels1 is not None and labels1.shape == image1.shape[:2]
        self.calls.append((image1, image2, labels1, labels2))
        h, w = image1.shape[:2]
        fw = np.empty((h, w, 2), np.float32)
        fw[..., 0], fw[..., 1] = self.shift[0] + self.bias, self.shift[1]
        return _Res(fw, -fw if backward else None)


def _bag(tmp_path: Path, name: str = "in", **kw) -> Path:
    kw.setdefault("size", SIZE)
    kw.setdefault("shift", SHIFT)
    return write_translation_bag(tmp_path / name, **kw)


def _read(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with BagReader(path) as r:
        for m in r.messages():
            out.setdefault(m.topic, []).append(m)
    return out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_replay_outputs_and_metrics(tmp_path: Path, storage: str) -> None:
    src = _bag(tmp_path, n=5, storage=storage, semantic_delay_ns=3_000_000)
    est = OracleEstimator()
    out = tmp_path / "out"
    s = replay_bag(src, out, ReplayOptions(storage=storage, occlusion=True), estimator=est,
                   progress=False, keep_results=2)
    assert s.pairs_processed == 4 and s.frames_synced == 5 and len(est.calls) == 4
    assert s.skipped == {"first frame (no previous frame)": 1}
    rgbs, sems, _ = translation_frames(5, SIZE, SHIFT)
    np.testing.assert_array_equal(est.calls[0][0], rgbs[0])
    np.testing.assert_array_equal(est.calls[0][1], rgbs[1])
    np.testing.assert_array_equal(est.calls[2][3], sems[3])
    got = _read(out)
    assert set(got) == {"/semarflow/flow", "/semarflow/flow_color",
                        "/semarflow/motion_boundary", "/semarflow/occlusion"}
    for topic, enc in [("/semarflow/flow", "32FC2"), ("/semarflow/flow_color", "rgb8"),
                       ("/semarflow/motion_boundary", "mono8"), ("/semarflow/occlusion", "mono8")]:
        msgs = got[topic]
        assert len(msgs) == 4
        assert [header_stamp_ns(m.msg) for m in msgs] == [T0_NS + i * 100_000_000
                                                          for i in range(1, 5)]
        assert [m.log_time_ns for m in msgs] == [T0_NS + i * 100_000_000 for i in range(1, 5)]
        assert all(m.msg.encoding == enc and m.msg.header.frame_id == "camera" for m in msgs)
    flow = got["/semarflow/flow"][0].msg.data.view(np.float32).reshape(*SIZE, 2)
    assert np.all(flow[..., 0] == 2) and np.all(flow[..., 1] == 1)
    occ = got["/semarflow/occlusion"][0].msg.data.reshape(SIZE)
    assert set(np.unique(occ)) <= {0, 255}
    # constant flow -> no motion boundary anywhere
    assert not got["/semarflow/motion_boundary"][0].msg.data.any()
    assert s.metrics is not None and s.pairs_evaluated == 4
    assert s.metrics["EPE_all"] == pytest.approx(0.0) and s.metrics["Fl_all"] == 0.0
    side = json.loads((out / METRICS_FILE).read_text())
    assert side["pairs_processed"] == 4 and side["metrics"]["EPE_all"] == pytest.approx(0.0)
    assert len(side["per_pair"]) == 4
    assert len(s.results) == 2 and s.results[0].metrics["EPE_all"] == pytest.approx(0.0)
    assert s.results[1].flow_color.shape == (*SIZE, 3)


def test_replay_metrics_detect_error_and_copy_input(tmp_path: Path) -> None:
    src = _bag(tmp_path, n=4)
    out = tmp_path / "out"
    s = replay_bag(src, out, ReplayOptions(copy_input=True), estimator=OracleEstimator(bias=4.0),
                   progress=False)
    # EPE is the bias on every valid pixel; all those pixels are outliers (> 3 px, > 5 %)
    assert s.metrics["EPE_all"] == pytest.approx(4.0, abs=1e-5)
    assert s.metrics["Fl_all"] == pytest.approx(100.0)
    with BagReader(src) as a, BagReader(out) as b:
        assert b.counts["/camera/image_raw"] == a.counts["/camera/image_raw"] == 4
        assert b.counts["/ground_truth/flow"] == 3 and b.counts["/camera/camera_info"] == 4
        ia = [m.raw for m in a.messages(["/camera/image_raw"])]
        ib = [m.raw for m in b.messages(["/camera/image_raw"])]
        assert ia == ib  # copied byte for byte
    assert s.copied_messages == 4 + 4 + 4 + 3
    # independent reader sees every topic of the combined recording
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    topics = set()
    with next(out.glob("*.mcap")).open("rb") as f:
        for _, channel, _, decoded in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            topics.add(channel.topic)
            if channel.topic == "/semarflow/flow":
                assert decoded.encoding == "32FC2" and decoded.width == SIZE[1]
    assert {"/camera/image_raw", "/semarflow/flow", "/semarflow/flow_color"} <= topics


def test_replay_window_and_cli_errors(tmp_path: Path, capsys) -> None:
    src = _bag(tmp_path, n=6)
    s = replay_bag(src, tmp_path / "w", ReplayOptions(start_s=0.15, end_s=0.45),
                   estimator=OracleEstimator(), progress=False)
    # frames at 0.2, 0.3, 0.4 s -> 2 pairs
    assert s.pairs_processed == 2
    with BagReader(tmp_path / "w") as r:
        stamps = [header_stamp_ns(m.msg) for m in r.messages(["/semarflow/flow"])]
    assert stamps == [T0_NS + 300_000_000, T0_NS + 400_000_000]
    with pytest.raises(BagError, match="exists already"):
        replay_bag(src, tmp_path / "w", estimator=OracleEstimator(), progress=False)
    with pytest.raises(BagError, match=r"topic /nope not in bag .*/camera/image_raw"):
        replay_bag(src, tmp_path / "x", ReplayOptions(image_topic="/nope"),
                   estimator=OracleEstimator())
    labelid_est = OracleEstimator()
    labelid_est.label_format = "labelid"  # labels are trainIds once decoded: refused
    with pytest.raises(BagError, match="estimator taking trainIds"):
        replay_bag(src, tmp_path / "x", ReplayOptions(semantic_format="labelid"),
                   estimator=labelid_est)
    assert not (tmp_path / "x").exists()
    # CLI: one line, exit 2, no traceback, no output left behind
    assert main(["replay", str(tmp_path / "missing"), str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such bag" in err and "Traceback" not in err
    (tmp_path / "plain").mkdir()
    assert main(["replay", str(tmp_path / "plain"), str(tmp_path / "y")]) == 2
    assert "no metadata.yaml" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()


def test_replay_missing_semantics_and_bad_messages(tmp_path: Path) -> None:
    rgbs, sems, _ = translation_frames(6, SIZE, SHIFT)
    src = tmp_path / "bad"
    with BagWriter(src) as w:
        for t in range(6):
            stamp = T0_NS + t * 100_000_000
            if t == 2:
                w.write_image("/camera/image_raw", stamp, "c", rgbs[t][..., 0].copy(), "mono16x")
            elif t == 3:
                w.write_raw("/camera/image_raw", "sensor_msgs/msg/Image", b"\0\1\0\0xx", stamp)
            else:
                w.write_image("/camera/image_raw", stamp, "c", rgbs[t])
            if t != 4:  # semantic map of frame 4 missing
                w.write_image("/camera/semantic", stamp, "c", sems[t])
    s = replay_bag(src, tmp_path / "o", estimator=OracleEstimator(), progress=False)
    assert s.skipped["bad image: unsupported encoding 'mono16x'"] == 1  # names the encoding
    assert s.skipped["undecodable /camera/image_raw message"] == 1
    assert s.skipped["image without matching semantic map"] == 1
    # frames 0, 1, 5 synchronized; 1->0 processed, 5 follows 1 within the frame gap
    assert s.frames_synced == 3 and s.pairs_processed == 2
    assert s.metrics is None
    # no semantic topic at all -> clear error naming the image topics
    only_img = tmp_path / "img_only"
    with BagWriter(only_img) as w:
        for t in range(3):
            w.write_image("/cam/left", T0_NS + t, "c", rgbs[t])
    with pytest.raises(BagError, match=r"semantic topic /camera/semantic not in bag.*/cam/left"):
        replay_bag(only_img, tmp_path / "o2", ReplayOptions(image_topic="/cam/left"),
                   estimator=OracleEstimator())
    # semantic topic present but every map invalid -> nothing to process: error, no bag
    badsem = tmp_path / "badsem"
    with BagWriter(badsem) as w:
        for t in range(3):
            w.write_image("/camera/image_raw", T0_NS + t, "c", rgbs[t])
            w.write_image("/camera/semantic", T0_NS + t, "c", np.full(SIZE, 77, np.uint8))
    with pytest.raises(BagError, match=r"no frame pairs could be processed.*bad semantic map.*: 3"):
        replay_bag(badsem, tmp_path / "o3", estimator=OracleEstimator(), progress=False)
    assert not (tmp_path / "o3").exists()
    assert isinstance(InputError("x"), ValueError)



def test_replay_real_model_cli(tmp_path: Path, capsys) -> None:
    from semarflow_core.checkpoint import save_checkpoint
    from semarflow_core.model import ModelConfig, build_model

    cfg = ModelConfig.final()
    ckpt = tmp_path / "m.pt"
    save_checkpoint(ckpt, cfg, build_model(cfg).state_dict(), {})
    src = _bag(tmp_path, n=3, size=(40, 72))
    out = tmp_path / "out"
    rc = main(["replay", str(src), str(out), "--checkpoint", str(ckpt), "--input-size", "64x128",
               "--device", "cpu", "--no-progress", "--storage", "sqlite3"])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    assert "pairs processed: 2" in printed and "EPE" in printed
    got = _read(out)
    flows = [m.msg.data.view(np.float32).reshape(40, 72, 2) for m in got["/semarflow/flow"]]
    assert len(flows) == 2 and all(np.isfinite(f).all() for f in flows)
    side = json.loads((out / METRICS_FILE).read_text())
    assert side["pairs_evaluated"] == 2 and side["metrics"]["EPE_all"] > 0


def test_foreign_types_are_copied_and_ros1_bags_read(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer as Ros1Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    # a message type no type store knows: copied with its embedded definition
    ts = get_typestore(Stores.EMPTY)
    ts.register(get_types_from_msg("int32 x\nstring name", "my_msgs/msg/Foo"))
    foo = ts.types["my_msgs/msg/Foo"](x=42, name="hello")
    msgdef, _ = ts.generate_msgdef("my_msgs/msg/Foo", ros_version=2)
    src = _bag(tmp_path, n=3)
    mixed = tmp_path / "mixed"
    with BagReader(src) as r, BagWriter(mixed) as w:
        for m in r.messages(decode=False):
            w.copy(r.copy_spec(m.topic), m.topic, m.raw, m.log_time_ns)
        w.write_raw("/foo", "my_msgs/msg/Foo", ts.serialize_cdr(foo, "my_msgs/msg/Foo"), T0_NS,
                    msgdef=msgdef, digest=ts.hash_rihs01("my_msgs/msg/Foo"))
    out = tmp_path / "out"
    s = replay_bag(mixed, out, ReplayOptions(copy_input=True), estimator=OracleEstimator(),
                   progress=False)
    assert s.pairs_processed == 2
    got = _read(out)
    (f,) = got["/foo"]
    assert f.msgtype == "my_msgs/msg/Foo" and f.msg.x == 42 and f.msg.name == "hello"

    # ROS 1 input bag (rosbags AnyReader), copied into a ROS 2 bag
    ros1 = get_typestore(Stores.ROS1_NOETIC)
    rgbs, sems, _ = translation_frames(3, SIZE, SHIFT)
    bag1 = tmp_path / "old.bag"
    Image, Header, Time = (ros1.types[t] for t in (
        "sensor_msgs/msg/Image", "std_msgs/msg/Header", "builtin_interfaces/msg/Time"))
    with Ros1Writer(bag1) as w:
        ci = w.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=ros1)
        cs = w.add_connection("/camera/semantic", "sensor_msgs/msg/Image", typestore=ros1)
        for t in range(3):
            stamp = T0_NS + t * 100_000_000
            hdr = Header(seq=t, stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9),
                         frame_id="cam")
            for conn, arr, enc in ((ci, rgbs[t], "rgb8"), (cs, sems[t], "mono8")):
                msg = Image(header=hdr, height=SIZE[0], width=SIZE[1], encoding=enc,
                            is_bigendian=0, step=arr.strides[0], data=arr.reshape(-1))
                w.write(conn, stamp, ros1.serialize_ros1(msg, "sensor_msgs/msg/Image"))
    s = replay_bag(bag1, tmp_path / "from_ros1", ReplayOptions(copy_input=True),
                   estimator=OracleEstimator(), progress=False)
    assert s.pairs_processed == 2 and s.copied_messages == 6
    got = _read(tmp_path / "from_ros1")
    img = got["/camera/image_raw"][2].msg
    np.testing.assert_array_equal(img.data.reshape(*SIZE, 3), rgbs[2])
    assert [header_stamp_ns(m.msg) for m in got["/semarflow/flow"]] == [
        T0_NS + 100_000_000, T0_NS + 200_000_000]


def test_replay_pairs_like_the_node_by_default(tmp_path: Path) -> None:
    """Default tolerance and frame gap are the node's: semantic stamps 15 ms late are not paired
    (node default 10 ms) and 1.5 fps frames (0.67 s apart, node max_frame_gap 0.5 s) are
    never compared, exactly what `flow_node` would do on the same stream."""
    from semarflow_ros.node_params import SPECS

    node = {name: spec.default for name, spec in SPECS.items()}
    delayed = _bag(tmp_path, "delayed", semantic_stamp_offset_ns=15_000_000)
    est = OracleEstimator()
    with pytest.raises(BagError, match="image without matching semantic map: 6"):
        replay_bag(delayed, tmp_path / "out1", estimator=est, progress=False)
    assert not est.calls and not (tmp_path / "out1").exists()
    summary = replay_bag(delayed, tmp_path / "out2", estimator=est, progress=False,
                         opts=ReplayOptions(sync_tolerance_s=node["sync_tolerance"] + 0.01))
    assert summary.pairs_processed == 5
    slow = _bag(tmp_path, "slow", fps=1.5)
    with pytest.raises(BagError, match="frame gap > max_frame_gap: 5"):
        replay_bag(slow, tmp_path / "out3", estimator=OracleEstimator(), progress=False)
    summary = replay_bag(slow, tmp_path / "out4", estimator=OracleEstimator(), progress=False,
                         opts=ReplayOptions(max_frame_gap_s=node["max_frame_gap"] + 0.5))
    assert summary.pairs_processed == 5
