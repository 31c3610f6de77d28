"""The data step of `semarflow adapt` (semarflow_ros.adapt_data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bags.to_dataset import ConvertOptions
from semarflow_core.dataset_layout import SequenceLayout
from semarflow_core.errors import InputError
from semarflow_core.flow_io import read_flow
from semarflow_ros.adapt_data import convert_or_reuse, split_bags, write_ground_truth
from semarflow_ros.cli import main
from training.nogt_validation import gt_flow_path


def test_split_bags():
    bags = [Path(f"/d/drive{i}") for i in range(5)]
    train, val, held = split_bags(bags, [], 0.2)
    assert held and len(val) == 1 and sorted(train + val) == bags
    assert split_bags(bags, [], 0.2) == (train, val, held)  # deterministic
    assert split_bags(bags[:1], [], 0.2) == (bags[:1], bags[:1], False)  # nothing to hold out
    assert split_bags(bags, [Path("/d/x")], 0.2) == (bags, [Path("/d/x")], True)
    with pytest.raises(InputError, match="both as a training and a --val-bag"):
        split_bags(bags, [bags[0]], 0.2)


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("adapt_data") / "drive"
    assert main(["synth", "--bag", str(path), "--length", "5", "--seed", "3", "--size",
                 "48x96", "--no-progress"]) == 0
    return path


def test_ground_truth_only_for_consecutive_frames(bag, tmp_path):
    from training.synth import render_sequence

    opts = ConvertOptions()
    out = tmp_path / "all"
    convert_or_reuse([bag], out, opts, progress=False)
    seq = SequenceLayout(out).sequences()[0]
    assert write_ground_truth(bag, out, seq, opts.image_topic) == 4
    ref = list(render_sequence(3, 5, (48, 96), with_flow=True))
    flow, valid = read_flow(gt_flow_path(SequenceLayout(out).image_path(seq, "000002")))
    assert np.array_equal(valid, ref[2]["valid_occ"])  # previous frame -> this frame
    assert np.abs(flow - ref[2]["flow"])[valid].max() <= 1 / 64 + 1e-6
    # every second frame kept: the bag's flow is not the pair's flow, none is written
    opts2 = ConvertOptions(stride=2)
    out2 = tmp_path / "stride2"
    convert_or_reuse([bag], out2, opts2, progress=False)
    assert write_ground_truth(bag, out2, seq, opts2.image_topic) == 0
    assert not (out2 / seq / "flow_gt").exists()


def test_finished_conversion_is_reused_and_other_bags_refused(bag, tmp_path):
    opts = ConvertOptions()
    out = tmp_path / "d"
    convert_or_reuse([bag], out, opts, progress=False)
    before = (out / "meta.json").read_bytes()
    assert "reused" in convert_or_reuse([bag], out, opts, progress=False)[0]
    assert (out / "meta.json").read_bytes() == before
    with pytest.raises(InputError, match="other bags or topics"):
        convert_or_reuse([bag], out, ConvertOptions(stride=3), progress=False)
