"""`replay` and `bag2dataset` on bags as other tools write them (issue: real camera streams).

Every bag here is written with `rosbags` directly (tests/rosbag_fixtures.py), never with
our BagWriter; replay outputs are read back with the `mcap` library. Covered: compressed
camera and label topics, bare .mcap files, KITTI-style bags (bgr8 + camera_info, no
semantics), clock jumps, label maps that arrive just before their image, out-of-order
stamps, and the messages that name the fix.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import rosbag_fixtures as rf
from node_helpers import make_checkpoint

from bags.errors import BagError
from bags.replay import ReplayOptions, replay_bag
from bags.to_dataset import ConvertOptions, convert_bags
from semarflow_core.dataset_layout import SequenceLayout
from semarflow_ros.cli import main

DT = 100_000_000  # 10 Hz
T0 = 1_700_000_000 * 1_000_000_000
CAM, SEM = "/camera/image_raw", "/camera/semantic"


class RecordingEstimator:
    """Zero flow; records every pair it is given (stamps checked by the tests)."""

    uses_semantics = True
    device, precision, engine = "cpu", "fp32", "test"

    def __init__(self, uses_semantics: bool = True) -> None:
        self.uses_semantics = uses_semantics
        self.calls: list[tuple[np.ndarray, np.ndarray, object, object]] = []

    def estimate(self, image1, image2, labels1=None, labels2=None, backward=False):
        from types import SimpleNamespace

        self.calls.append((image1, image2, labels1, labels2))
        h, w = image1.shape[:2]
        return SimpleNamespace(forward=np.zeros((h, w, 2), np.float32), backward=None)


def _frames(n: int, stamps=None, cam_codec=None, sem_codec=None, sem_offset_ns: int = 0,
            cam=CAM, sem=SEM, log_jump_free: bool = True):
    """Messages of an n-frame drive; codecs None = raw Image."""
    stamps = stamps or [T0 + k * DT for k in range(n)]
    out = []
    for k, st in enumerate(stamps):
        log = T0 + k * DT  # the recorder's clock runs on, whatever the stamps do
        rgb, lab = rf.textured(k), rf.labels()
        if sem is not None:
            s_msg = (rf.image(st + sem_offset_ns, lab, "mono8") if sem_codec is None
                     else rf.compressed(st + sem_offset_ns, lab, sem_codec))
            out.append((sem, rf.COMPRESSED if sem_codec else rf.IMAGE, log, s_msg))
        c_msg = (rf.image(st, rgb, "rgb8") if cam_codec is None
                 else rf.compressed(st, rgb, cam_codec))
        out.append((cam, rf.COMPRESSED if cam_codec else rf.IMAGE, log + 1000, c_msg))
    return out


# ----------------------------------------------------------------- compressed images
def test_replay_and_bag2dataset_decode_compressed_camera_and_png_labels(tmp_path: Path):
    cam, sem = "/cam/image_raw/compressed", "/cam/semantic/compressed"
    bag = rf.write_bag(tmp_path / "c", _frames(4, cam_codec="jpeg", sem_codec="png",
                                               cam=cam, sem=sem))
    with pytest.raises(BagError) as ei:  # the default topic is absent: listing + option
        replay_bag(bag, tmp_path / "o0", estimator=RecordingEstimator(), progress=False)
    line = str(ei.value)
    assert "/cam/image_raw/compressed (CompressedImage)" in line and "--image-topic" in line
    assert "\n" not in line

    est = RecordingEstimator()
    s = replay_bag(bag, tmp_path / "o", ReplayOptions(image_topic=cam, semantic_topic=sem),
                   estimator=est, progress=False)
    assert s.pairs_processed == 3 and len(est.calls) == 3
    for k, (img1, _img2, lab1, _) in enumerate(est.calls):
        assert _err(img1, rf.textured(k)) < 0.5 * _err(img1[:, :, ::-1], rf.textured(k))
        np.testing.assert_array_equal(lab1, rf.labels())  # PNG: exact
    out = rf.read_mcap(tmp_path / "o")
    assert [rf.stamp(m) for m in out["/semarflow/flow"]] == [T0 + k * DT for k in (1, 2, 3)]

    convert_bags([bag], tmp_path / "ds", ConvertOptions(image_topic=cam, semantic_topic=sem),
                 progress=False)
    layout = SequenceLayout(tmp_path / "ds")
    seq = layout.sequences()[0]
    assert len(layout.read_index(seq)) == 4
    first = cv2.cvtColor(cv2.imread(str(layout.image_path(seq, "000000"))), cv2.COLOR_BGR2RGB)
    assert _err(first, rf.textured(0)) < 0.5 * _err(first[:, :, ::-1], rf.textured(0))


def _err(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute difference (JPEG: small in the right colour order, large swapped)."""
    return float(np.abs(a.astype(int) - b.astype(int)).mean())


def test_jpeg_label_maps_are_refused_with_the_fix(tmp_path: Path, capsys):
    sem = "/cam/semantic/compressed"
    bag = rf.write_bag(tmp_path / "j", _frames(3, sem_codec="jpeg", sem=sem))
    with pytest.raises(BagError, match=r"JPEG-compressed label maps are lossy.*PNG"):
        replay_bag(bag, tmp_path / "o", ReplayOptions(semantic_topic=sem),
                   estimator=RecordingEstimator(), progress=False)
    assert main(["bag2dataset", str(bag), str(tmp_path / "ds"), "--semantic-topic", sem,
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "lossy" in err and err.count("\n") == 1
    assert not (tmp_path / "ds").exists()


# ----------------------------------------------------------------- bare MCAP files
def test_bare_mcap_without_metadata_is_read(tmp_path: Path, capsys):
    bag = rf.write_bag(tmp_path / "drive", _frames(4), bare=True)
    assert bag.suffix == ".mcap" and not (tmp_path / "metadata.yaml").exists()
    s = replay_bag(bag, tmp_path / "o", estimator=RecordingEstimator(), progress=False)
    assert s.pairs_processed == 3
    assert len(rf.read_mcap(tmp_path / "o")["/semarflow/flow"]) == 3
    assert main(["bag2dataset", str(bag), str(tmp_path / "ds"), "--no-progress"]) == 0
    assert "drive <- " in capsys.readouterr().out
    assert len(SequenceLayout(tmp_path / "ds").read_index("drive")) == 4
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file")
    assert main(["replay", str(tmp_path / "junk.mcap"), str(tmp_path / "o2")]) == 2
    assert "cannot open bag" in capsys.readouterr().err


# ----------------------------------------------------------------- KITTI-style bags
def _kitti_bag(tmp_path: Path) -> Path:
    cam = "/kitti/camera_color_left/image_raw"
    msgs = []
    for k in range(4):
        st = T0 + k * DT
        bgr = np.ascontiguousarray(rf.textured(k)[:, :, ::-1])
        msgs.append((cam, rf.IMAGE, st, rf.image(st, bgr, "bgr8", "camera_color_left")))
        msgs.append(("/kitti/camera_color_left/camera_info", rf.CAMERA_INFO, st,
                     rf.camera_info(st, 32, 48, "camera_color_left")))
    return rf.write_bag(tmp_path / "kitti", msgs)


def test_kitti_style_bag_says_what_to_do_and_replays_without_semantics(tmp_path, capsys):
    bag = _kitti_bag(tmp_path)
    cam = "/kitti/camera_color_left/image_raw"
    assert main(["replay", str(bag), str(tmp_path / "o1")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{cam} (Image)" in err and "--image-topic" in err
    assert main(["replay", str(bag), str(tmp_path / "o2"), "--image-topic", cam]) == 2
    err = capsys.readouterr().err  # the bundled model needs semantics: both ways out
    assert err.count("\n") == 1 and "--semantic-topic" in err
    assert "model without semantic input" in err
    ck = make_checkpoint(tmp_path / "baseline.pt", "baseline")
    assert main(["replay", str(bag), str(tmp_path / "o3"), "--image-topic", cam,
                 "--checkpoint", str(ck), "--input-size", "64x64", "--device", "cpu",
                 "--engine", "torch", "--no-progress"]) == 0
    out = rf.read_mcap(tmp_path / "o3")
    flows = out["/semarflow/flow"]
    assert [rf.stamp(m) for m in flows] == [T0 + k * DT for k in (1, 2, 3)]
    assert flows[0].encoding == "32FC2" and flows[0].header.frame_id == "camera_color_left"
    assert (flows[0].height, flows[0].width) == (32, 48)


# ----------------------------------------------------------------- clocks that jump
def test_backward_clock_jump_breaks_pairs_and_starts_a_new_sequence(tmp_path, monkeypatch):
    stamps = [T0 + k * DT for k in range(5)] + [T0 - 9_000_000_000 + k * DT for k in range(4)]
    bag = rf.write_bag(tmp_path / "jump", _frames(9, stamps=stamps))
    est = RecordingEstimator()
    s = replay_bag(bag, tmp_path / "o", estimator=est, progress=False)
    assert s.pairs_processed == 7 and s.skipped["clock jumped backwards"] == 1
    flows = rf.read_mcap(tmp_path / "o")["/semarflow/flow"]
    got = [rf.stamp(m) for m in flows]
    assert got == stamps[1:5] + stamps[6:]  # never a flow across the jump

    def interrupted(self, meta):  # Ctrl-C after the sequences, before meta.json
        raise KeyboardInterrupt

    with monkeypatch.context() as mp:
        mp.setattr(SequenceLayout, "write_meta", interrupted)
        with pytest.raises(KeyboardInterrupt):
            convert_bags([bag], tmp_path / "ds", progress=False)
    summary = convert_bags([bag], tmp_path / "ds", progress=False)  # resumes
    layout = SequenceLayout(tmp_path / "ds")
    assert layout.sequences() == ["jump", "jump.part2"]
    assert [st for _, st in layout.read_index("jump")] == stamps[:5]
    assert [st for _, st in layout.read_index("jump.part2")] == stamps[5:]
    meta = json.loads((tmp_path / "ds" / "meta.json").read_text())
    assert meta["split"]["train"] == ["jump", "jump.part2"]
    assert summary.lines()[0].startswith("wrote 9 frames in 2 sequence(s)")
    res = summary.sequences[0]  # resumed: the real totals of the first run, parts included
    assert res.reused == summary.frames == 9 and res.parts == ["jump.part2"]
    assert res.skipped["clock jumped backwards (new sequence, no frame lost)"] == 1


def test_labels_just_before_the_image_keep_the_last_frame(tmp_path: Path):
    bag = rf.write_bag(tmp_path / "early", _frames(5, sem_offset_ns=-3_000_000))
    s = replay_bag(bag, tmp_path / "o", estimator=RecordingEstimator(), progress=False)
    assert s.frames_synced == 5 and s.pairs_processed == 4
    assert "image without matching semantic map" not in s.skipped
    summary = convert_bags([bag], tmp_path / "ds", progress=False)
    assert summary.frames == 5


def test_out_of_order_stamps_are_counted_like_replay(tmp_path: Path):
    stamps = [T0 + k * DT for k in range(6)]
    stamps[3] = stamps[2]  # a duplicate stamp
    bag = rf.write_bag(tmp_path / "dup", _frames(6, stamps=stamps))
    s = replay_bag(bag, tmp_path / "o", estimator=RecordingEstimator(), progress=False)
    summary = convert_bags([bag], tmp_path / "ds", progress=False)
    dropped = summary.sequences[0].skipped
    for key in (f"out-of-order {CAM} stamp", f"out-of-order {SEM} stamp"):
        assert dropped[key] == s.skipped[key] == 1


# ----------------------------------------------------------------- messages
def test_messages_name_the_encoding_the_option_and_absent_topics(tmp_path: Path, capsys):
    msgs = _frames(5)
    yuv = rf.image(T0 + 2 * DT, np.zeros((32, 96), np.uint8), "yuv422")
    msgs = [m if not (m[0] == CAM and rf.stamp(m[3]) == T0 + 2 * DT) else (CAM, rf.IMAGE,
            m[2], yuv) for m in msgs]
    bag = rf.write_bag(tmp_path / "enc", msgs)
    s = replay_bag(bag, tmp_path / "o", estimator=RecordingEstimator(), progress=False)
    assert s.skipped["bad image: unsupported encoding 'yuv422'"] == 1
    labelid = rf.write_bag(tmp_path / "lid", [
        (t, ty, log, rf.image(rf.stamp(m), np.full((32, 48), 26, np.uint8), "mono8")
         if t == SEM else m) for t, ty, log, m in _frames(3)])
    with pytest.raises(BagError, match="pass --semantic-format labelid"):
        replay_bag(labelid, tmp_path / "o2", estimator=RecordingEstimator(), progress=False)
    assert main(["replay", str(bag), str(tmp_path / "o3"), "--gt-topic", "/nope"]) == 2
    assert "--gt-topic /nope not in bag" in capsys.readouterr().err
    with pytest.raises(SystemExit) as ei:  # argparse: usage line + one error line
        main(["bag2dataset", str(bag), str(tmp_path / "ds"), "--max-frame-gap", "0"])
    assert ei.value.code == 2 and "--max-frame-gap" in capsys.readouterr().err


def test_bare_mcap_from_the_mcap_library_with_compressed_camera(tmp_path: Path):
    """A bare .mcap written by another tool (mcap_ros2's writer, ros2msg schemas, no
    rosbag2 metadata at all), compressed camera only, replayed with --copy-input."""
    from mcap_ros2.writer import Writer

    from semarflow_core.compressed_image import encode_compressed

    cam = "/cam/image_raw/compressed"
    path = tmp_path / "foxglove.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        schema = w.register_msgdef(rf.COMPRESSED, rf.TS.generate_msgdef(rf.COMPRESSED,
                                                                         ros_version=2)[0])
        for k in range(4):
            f = encode_compressed(rf.textured(k), "png")
            sec, nsec = divmod(T0 + k * DT, 1_000_000_000)
            w.write_message(topic=cam, schema=schema, log_time=T0 + k * DT,
                            publish_time=T0 + k * DT, message={
                                "header": {"stamp": {"sec": sec, "nanosec": nsec},
                                           "frame_id": "c"},
                                "format": f["format"], "data": f["data"]})
        w.finish()
    est = RecordingEstimator(uses_semantics=False)
    s = replay_bag(path, tmp_path / "o", ReplayOptions(image_topic=cam, copy_input=True),
                   estimator=est, progress=False)
    assert s.pairs_processed == 3
    np.testing.assert_array_equal(est.calls[0][0], rf.textured(0))  # PNG: exact, RGB
    out = rf.read_mcap(tmp_path / "o")
    assert len(out[cam]) == 4 and len(out["/semarflow/flow"]) == 3
