"""`semarflow synth`: benchmark, sequences and bag outputs, determinism, refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from semarflow_core.dataset_layout import FlowBenchmarkLayout, SequenceLayout
from semarflow_core.errors import InputError
from semarflow_core.flow_io import read_flow
from semarflow_ros.cli import main
from training.synth import SYNTH_VAL, SynthSplit, render_pair, split_pairs

SIZE = "64x208"


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "bench"
    assert main(["synth", str(out), "--pairs", "2", "--seed", "7", "--size", SIZE,
                 "--no-progress"]) == 0
    return out


def test_benchmark_layout_and_contents(bench):
    lay = FlowBenchmarkLayout(bench)
    assert lay.pair_ids() == ["000000", "000001"]
    meta = lay.read_meta()
    assert meta["seeds"] == [7, 8] and meta["size"] == [64, 208]
    assert meta["label_format"] == "trainid" and meta["generator"]
    assert {"fx", "fy", "cx", "cy"} <= set(meta["intrinsics"])
    assert "pose1" in meta["pairs"][0] and "ego_speed_mps" in meta["pairs"][0]
    ref = render_pair(8, (64, 208), noise=False)
    import cv2

    img = cv2.imread(str(lay.image_path("000001", 11)))[..., ::-1]
    assert np.array_equal(img, ref["image2"])
    sem = cv2.imread(str(lay.semantic_path("000001", 10)), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(sem, ref["sem1"])
    flow, valid = read_flow(lay.flow_occ_path("000001"))
    assert np.array_equal(valid, ref["valid_occ"])
    assert np.abs(flow - ref["flow_occ"])[valid].max() <= 1 / 64 + 1e-6  # 16-bit encoding
    _, noc = read_flow(lay.flow_noc_path("000001"))
    assert np.array_equal(noc, ref["valid_noc"])
    obj = cv2.imread(str(lay.obj_map_path("000001")), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(obj, ref["obj_map"])


def test_same_seed_same_bytes(bench, tmp_path):
    """Same seed -> byte-identical files, also when rendered by two worker processes."""
    again = tmp_path / "again"
    assert main(["synth", str(again), "--pairs", "2", "--seed", "7", "--size", SIZE,
                 "--no-progress", "--jobs", "2"]) == 0
    assert _files(bench) == _files(again)


def test_eval_reads_the_benchmark(bench, capsys):
    lay = FlowBenchmarkLayout(bench)
    capsys.readouterr()
    code = main(["eval", str(bench / "flow_occ"), str(bench / "flow_occ"), "--noc",
                 str(bench / "flow_noc"), "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["EPE_all"] == pytest.approx(0.0, abs=1e-6) and res["Fl_all"] == 0.0
    assert lay.meta_path.exists()


def test_refuses_non_empty_and_force_replaces(bench, tmp_path, capsys):
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    assert main(["synth", str(other), "--pairs", "1", "--size", SIZE, "--no-progress"]) == 2
    assert main(["synth", str(other), "--pairs", "1", "--size", SIZE, "--no-progress",
                 "--force"]) == 2  # not ours: never deleted
    assert (other / "notes.txt").read_text() == "keep"
    assert "not empty" in capsys.readouterr().err
    out = tmp_path / "b"
    assert main(["synth", str(out), "--pairs", "1", "--size", SIZE, "--no-progress"]) == 0
    assert main(["synth", str(out), "--pairs", "1", "--size", SIZE, "--no-progress"]) == 2
    assert main(["synth", str(out), "--pairs", "1", "--seed", "3", "--size", SIZE,
                 "--no-progress", "--force"]) == 0
    assert FlowBenchmarkLayout(out).read_meta()["seeds"] == [3]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no leftovers


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert main(["synth", str(tmp_path / "x"), "--split", "synth-val", "--seed", "3"]) == 2
    assert main(["synth", str(tmp_path / "x"), "--sequences", "1", "--seed", "1000005"]) == 2
    assert "reserved" in capsys.readouterr().err
    assert main(["synth", str(tmp_path / "x"), "--pairs", "0"]) == 2
    assert main(["synth", "--bag", str(tmp_path / "b"), "--length", "101"]) == 2
    assert not (tmp_path / "b").exists()
    assert main(["synth"]) == 2
    with pytest.raises(SystemExit) as exc:
        main(["synth", str(tmp_path / "x"), "--size", "big"])
    assert exc.value.code == 2


def test_split_constants():
    assert SYNTH_VAL.size == (256, 832) and SYNTH_VAL.pairs == 200
    assert list(SYNTH_VAL.seeds)[:2] == [1_000_000, 1_000_001]
    small = SynthSplit("tiny", 1_000_000, 1, (32, 96))
    (pair,) = list(split_pairs(small))
    assert np.array_equal(pair["sem1"], render_pair(1_000_000, (32, 96), noise=False)["sem1"])
    with pytest.raises(InputError):
        next(split_pairs("nope"))


def test_sequences_layout(tmp_path):
    out = tmp_path / "seq"
    assert main(["synth", str(out), "--sequences", "2", "--length", "3", "--seed", "4",
                 "--size", SIZE, "--val-fraction", "0.5", "--no-progress"]) == 0
    lay = SequenceLayout(out)
    meta = lay.read_meta()
    names = lay.sequences()
    assert len(names) == 2 and meta["split"]["val"] == names[1:]
    rows = lay.read_index(names[0])
    assert [r[0] for r in rows] == ["000000", "000001", "000002"]
    assert rows[1][1] - rows[0][1] == 100_000_000
    import cv2

    img = cv2.imread(str(lay.image_path(names[0], "000002")))
    sem = cv2.imread(str(lay.semantic_path(names[0], "000002")), cv2.IMREAD_UNCHANGED)
    assert img.shape == (64, 208, 3) and sem.shape == (64, 208) and sem.max() < 19


def test_bag_output(tmp_path):
    from bags.reader import BagReader

    bag = tmp_path / "sample"
    assert main(["synth", "--bag", str(bag), "--length", "3", "--seed", "2", "--size", SIZE,
                 "--no-progress"]) == 0
    with BagReader(bag) as r:
        counts = r.counts
        assert counts["/camera/image_raw"] == 3 and counts["/camera/semantic"] == 3
        assert counts["/camera/camera_info"] == 3 and counts["/ground_truth/flow"] == 2
        stamps = {}
        flows = []
        for m in r.messages():
            stamps.setdefault(m.topic, []).append(m.msg.header.stamp.sec * 10**9
                                                  + m.msg.header.stamp.nanosec)
            if m.topic == "/ground_truth/flow":
                assert m.msg.encoding == "32FC2"
                flows.append(np.frombuffer(m.msg.data, np.float32).reshape(64, 208, 2))
            if m.topic == "/camera/image_raw":
                assert m.msg.encoding == "rgb8"
    assert stamps["/camera/image_raw"] == stamps["/camera/semantic"]
    assert stamps["/ground_truth/flow"] == stamps["/camera/image_raw"][1:]
    assert np.diff(stamps["/camera/image_raw"]).tolist() == [100_000_000] * 2
    assert np.isfinite(flows[0]).mean() > 0.5 and np.isnan(flows[0]).any()  # sky is NaN
