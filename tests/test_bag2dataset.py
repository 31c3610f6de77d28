"""`semarflow bag2dataset`: layout, stamps, label conversion, stride, static-frame filter,
split, parallel bags, refusal/--force, resume after an interruption, and loading by the
training dataset class."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from bags.errors import BagError
from bags.synthetic import T0_NS, translation_frames, write_translation_bag
from bags.to_dataset import MARKER, ConvertOptions, convert_bags, split_sequences
from bags.writer import BagWriter
from semarflow_core.dataset_layout import SequenceLayout
from semarflow_ros.cli import main

SIZE = (32, 48)
DT = 100_000_000


def _rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def test_convert_two_bags_parallel_and_load(tmp_path: Path, capsys) -> None:
    a = write_translation_bag(tmp_path / "drive_a", n=7, size=SIZE, storage="mcap")
    b = write_translation_bag(tmp_path / "drive_b", n=5, size=SIZE, storage="sqlite3", seed=3)
    out = tmp_path / "ds"
    rc = main(["bag2dataset", str(a), str(b), str(out), "--stride", "2", "--val-fraction", "0.5",
               "--jobs", "2", "--no-progress"])
    assert rc == 0
    assert "wrote 7 frames in 2 sequence(s)" in capsys.readouterr().out
    layout = SequenceLayout(out)
    meta = layout.read_meta()
    assert meta["sequences"] == ["drive_a", "drive_b"] and meta["label_format"] == "trainid"
    assert meta["split"] == split_sequences(["drive_a", "drive_b"], 0.5)
    assert sorted(meta["split"]["train"] + meta["split"]["val"]) == ["drive_a", "drive_b"]
    assert len(meta["split"]["val"]) == 1
    src = meta["source"]
    assert src["image_topic"] == "/camera/image_raw" and src["stride"] == 2
    assert [x["path"] for x in src["bags"]] == [str(a), str(b)]
    assert not (out / MARKER).exists()
    rows = layout.read_index("drive_a")
    assert rows == [("000000", T0_NS), ("000001", T0_NS + 2 * DT), ("000002", T0_NS + 4 * DT),
                    ("000003", T0_NS + 6 * DT)]
    rgbs, sems, _ = translation_frames(7, SIZE, (2, 1))
    np.testing.assert_array_equal(_rgb(layout.image_path("drive_a", "000002")), rgbs[4])
    lab = cv2.imread(str(layout.semantic_path("drive_a", "000002")), cv2.IMREAD_UNCHANGED)
    assert lab.dtype == np.uint8
    np.testing.assert_array_equal(lab, sems[4])
    assert len(layout.read_index("drive_b")) == 3
    # the training side reads it
    from training.datasets import sequences

    ds = sequences({"root": str(out), "split": "all"}, (32, 64), "required")
    assert len(ds) == 3 + 2 and ds.has_semantics
    item = ds[0]
    assert tuple(item["img1"].shape) == (3, 32, 64) and tuple(item["sem1"].shape) == (32, 64)
    # a second run into the finished directory is refused
    assert main(["bag2dataset", str(a), str(out), "--no-progress"]) == 2
    assert "not empty (pass --force" in capsys.readouterr().err
    assert main(["bag2dataset", str(a), str(out), "--no-progress", "--force"]) == 0
    assert SequenceLayout(out).sequences() == ["drive_a"]
    assert not (out / "drive_b").exists()


def test_labelid_conversion_and_static_filter(tmp_path: Path) -> None:
    rgbs, _, _ = translation_frames(4, SIZE, (4, 0))
    frames = [rgbs[0], rgbs[0], rgbs[0], rgbs[1], rgbs[2], rgbs[2], rgbs[3]]
    label_ids = np.full(SIZE, 7, np.uint8)  # labelId 7 = road -> trainId 0
    label_ids[:, :10] = 26  # car -> 13
    label_ids[0, 0] = 0  # unlabeled -> 255
    bag = tmp_path / "stop_and_go"
    with BagWriter(bag) as w:
        for t, img in enumerate(frames):
            w.write_image("/cam/img", T0_NS + t * DT, "c", img)
            w.write_image("/cam/seg", T0_NS + t * DT, "c", label_ids)
    out = tmp_path / "ds"
    opts = ConvertOptions(image_topic="/cam/img", semantic_topic="/cam/seg",
                          semantic_format="labelid", min_flow_px=1.0)
    s = convert_bags([bag], out, opts, progress=False)
    (res,) = s.sequences
    # frames 1, 2 (same as 0) and 5 (same as 4) are near-static
    assert res.frames == 4 and res.skipped["near-static (below --min-flow-px)"] == 3
    layout = SequenceLayout(out)
    assert [st for _, st in layout.read_index("stop_and_go")] == [
        T0_NS + t * DT for t in (0, 3, 4, 6)]
    lab = cv2.imread(str(layout.semantic_path("stop_and_go", "000001")), cv2.IMREAD_UNCHANGED)
    assert lab[5, 5] == 13 and lab[5, 20] == 0 and lab[0, 0] == 255
    assert layout.read_meta()["source"]["semantic_format"] == "labelid"


def test_resume_after_interruption(tmp_path: Path, monkeypatch) -> None:
    import bags.to_dataset as to_dataset

    a = write_translation_bag(tmp_path / "a", n=4, size=SIZE)
    b = write_translation_bag(tmp_path / "b", n=4, size=SIZE, seed=5)
    convert = to_dataset._convert_job

    def interrupted(args):  # Ctrl-C while bag b is converted
        if args[2] == "b":
            raise KeyboardInterrupt
        return convert(args)

    monkeypatch.setattr(to_dataset, "_convert_job", interrupted)
    out = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        convert_bags([a, b], out, progress=False)
    assert (out / MARKER).exists() and not (out / "meta.json").exists()
    assert SequenceLayout(out).index_path("a").exists()
    assert not SequenceLayout(out).index_path("b").exists()
    # other arguments: refused; same arguments: resumed, with a's real counts
    with pytest.raises(BagError, match="interrupted conversion with other arguments"):
        convert_bags([a, b], out, ConvertOptions(stride=2), progress=False)
    monkeypatch.setattr(to_dataset, "_convert_job", convert)
    s = convert_bags([a, b], out, progress=False)
    line_a = s.lines()[1]
    assert "kept from an earlier run" in line_a and "4 frames of 4 synchronized" in line_a
    ra, rb = s.sequences
    assert ra.reused == ra.frames == 4 and rb.frames == 4 and rb.reused == 0
    assert SequenceLayout(out).sequences() == ["a", "b"]
    assert not (out / MARKER).exists()
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_errors(tmp_path: Path, capsys) -> None:
    bag = write_translation_bag(tmp_path / "bag", n=3, size=SIZE)
    out = tmp_path / "ds"
    assert main(["bag2dataset", str(bag), str(out), "--semantic-topic", "/seg",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "semantic topic /seg not in bag" in err and "/camera/image_raw" in err
    assert err.count("\n") == 1
    (tmp_path / "empty").mkdir()
    assert main(["bag2dataset", str(tmp_path / "empty"), str(tmp_path / "ds2")]) == 2
    assert "no metadata.yaml" in capsys.readouterr().err
    assert not (tmp_path / "ds2").exists()
    assert main(["bag2dataset", str(bag), str(tmp_path / "ds3"), "--stride", "0"]) == 2
    assert "--stride must be >= 1" in capsys.readouterr().err
    # semantic maps with values outside the format: every frame dropped -> clear error
    bad = tmp_path / "badsem"
    rgbs, _, _ = translation_frames(3, SIZE, (2, 1))
    with BagWriter(bad) as w:
        for t in range(3):
            w.write_image("/camera/image_raw", T0_NS + t * DT, "c", rgbs[t])
            w.write_image("/camera/semantic", T0_NS + t * DT, "c", np.full(SIZE, 40, np.uint8))
    with pytest.raises(BagError, match=r"fewer than 2 usable frames .*bad semantic map: .*: 3"):
        convert_bags([bad], tmp_path / "ds4", progress=False)
    assert json.loads((tmp_path / "ds4" / MARKER).read_text())["options"]["stride"] == 1


def test_image_size_change_starts_a_new_sequence_as_the_node_resets(tmp_path: Path) -> None:
    """The node's pair gate refuses a pair across a resolution change, so bag2dataset
    starts `<name>.part2` there (training pairs consecutive rows of a sequence)."""
    small, _, _ = translation_frames(3, SIZE, (2, 1))
    big, _, _ = translation_frames(3, (64, 96), (2, 1))
    bag = tmp_path / "resize"
    with BagWriter(bag) as w:
        for k, rgb in enumerate(small + big):
            stamp = T0_NS + k * DT
            w.write_image("/camera/image_raw", stamp, "cam", rgb, "rgb8")
            w.write_image("/camera/semantic", stamp, "cam",
                          np.zeros(rgb.shape[:2], np.uint8), "mono8")
    summary = convert_bags([bag], tmp_path / "ds", ConvertOptions(), progress=False)
    layout = SequenceLayout(tmp_path / "ds")
    assert layout.sequences() == ["resize", "resize.part2"]
    assert [len(layout.read_index(n)) for n in layout.sequences()] == [3, 3]
    res = summary.sequences[0]
    assert res.skipped == {"image size changed (new sequence, no frame lost)": 1}
    assert _rgb(layout.image_path("resize.part2", "000000")).shape[:2] == (64, 96)
