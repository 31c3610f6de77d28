"""Nothing a user types destroys data (issue 14, docs/data_safety.md): outputs never are,
contain or lie inside an input, nor coincide; `--force` replaces only what the command
writes; labels and predictions that would give silently wrong numbers are refused.
Every test compares the inputs' bytes before and after."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from bags.errors import BagError
from bags.replay import replay_bag
from bags.synthetic import write_translation_bag
from semarflow_core.errors import InputError
from semarflow_core.fileutil import check_outputs, exclusive_output
from semarflow_core.flow_io import write_flow
from semarflow_core.labels import validate_label_map
from semarflow_ros.cli import main

SIZE = (32, 48)


def snapshot(path: Path) -> dict[str, bytes]:
    """Every file under `path` (or `path` itself) -> its bytes."""
    if path.is_file():
        return {path.name: path.read_bytes()}
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*"))
            if p.is_file()}


def cli(args: list[str]) -> int:
    """`semarflow ARGS` in this process; argparse's refusals (SystemExit) as exit codes."""
    try:
        return main(args)
    except SystemExit as exc:
        return int(exc.code)


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@dataclass
class _Res:
    forward: np.ndarray
    backward: np.ndarray | None = None


class ShiftEstimator:
    """Returns a constant flow (the bag tools' plumbing is what is tested here)."""

    uses_semantics = True
    device, precision = "cpu", "fp32"

    def estimate(self, image1, image2, labels1=None, labels2=None, backward=False):
        return _Res(np.ones((*image1.shape[:2], 2), np.float32))


# -------------------------------------------------------------- 1. --force and inputs
def test_bag2dataset_never_deletes_its_input_or_foreign_folders(tmp_path, capsys):
    bag = write_translation_bag(tmp_path / "data" / "mybag", n=4, size=SIZE)
    before = snapshot(tmp_path / "data")
    # the output folder holds the input bag: refused even with --force (it used to delete it)
    assert main(["bag2dataset", str(bag), str(tmp_path / "data"), "--force",
                 "--no-progress"]) == 2
    assert "contains the input" in one_line(capsys)
    assert main(["bag2dataset", str(bag), str(bag / "ds"), "--no-progress"]) == 2
    assert "lies inside the input" in one_line(capsys)
    assert snapshot(tmp_path / "data") == before
    # --force into a non-empty folder this tool did not write: nothing is touched
    other = tmp_path / "other"
    (other / "mybag").mkdir(parents=True)
    (other / "mybag" / "thesis.tex").write_text("a year of work")
    assert main(["bag2dataset", str(bag), str(other), "--force", "--no-progress"]) == 2
    assert "not a dataset written by semarflow" in one_line(capsys)
    assert (other / "mybag" / "thesis.tex").read_text() == "a year of work"
    # our own dataset, but the sequence folder now holds a file of the user's: refused
    ds = tmp_path / "ds"
    assert main(["bag2dataset", str(bag), str(ds), "--no-progress"]) == 0
    capsys.readouterr()
    (ds / "mybag" / "notes.txt").write_text("mine")
    assert main(["bag2dataset", str(bag), str(ds), "--force", "--no-progress"]) == 2
    assert "not a sequence written by this tool" in one_line(capsys)
    assert (ds / "mybag" / "notes.txt").read_text() == "mine"
    (ds / "mybag" / "notes.txt").unlink()
    assert main(["bag2dataset", str(bag), str(ds), "--force", "--no-progress"]) == 0
    assert snapshot(tmp_path / "data") == before


def test_replay_force_replaces_only_its_own_bags(tmp_path, capsys):
    src = write_translation_bag(tmp_path / "pp" / "bag", n=4, size=SIZE)
    before = snapshot(tmp_path / "pp")
    for out, why in ((tmp_path / "pp", "contains the input"), (src, "is the input"),
                     (src / "inner", "lies inside the input")):
        with pytest.raises(BagError, match=why):
            replay_bag(src, out, estimator=ShiftEstimator(), overwrite=True, progress=False)
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "f.txt").write_text("keep")
    (tmp_path / "file").write_text("keep")
    assert main(["replay", str(src), str(plain), "--force", "--no-progress"]) == 2
    assert "not a bag written by semarflow" in one_line(capsys)
    assert main(["replay", str(src), str(tmp_path / "file"), "--force", "--no-progress"]) == 2
    assert "not a directory" in one_line(capsys)
    assert (plain / "f.txt").read_text() == "keep" and (tmp_path / "file").read_text() == "keep"
    # a foreign rosbag2 bag (not written by semarflow) is not replaced either
    foreign = write_translation_bag(tmp_path / "foreign", n=3, size=SIZE)
    foreign_bytes = snapshot(foreign)
    with pytest.raises(BagError, match="not a bag written by semarflow"):
        replay_bag(src, foreign, estimator=ShiftEstimator(), overwrite=True, progress=False)
    assert snapshot(foreign) == foreign_bytes
    # its own earlier output is replaced
    out = tmp_path / "out"
    replay_bag(src, out, estimator=ShiftEstimator(), progress=False)
    replay_bag(src, out, estimator=ShiftEstimator(), overwrite=True, progress=False)
    assert snapshot(tmp_path / "pp") == before


def test_synth_bag_force_keeps_foreign_folders(tmp_path, capsys):
    target = tmp_path / "drive"
    target.mkdir()
    (target / "f.txt").write_text("keep")
    assert main(["synth", "--bag", str(target), "--length", "2", "--size", "64x128",
                 "--force", "--no-progress"]) == 2
    assert "not a bag written by semarflow" in one_line(capsys)
    assert (target / "f.txt").read_text() == "keep"
    assert main(["synth", str(tmp_path / "b"), "--bag", str(tmp_path / "b" / "x.bag"),
                 "--no-progress"]) == 2
    assert "one output lies inside the other" in one_line(capsys)
    assert not (tmp_path / "b").exists()


# ---------------------------------------------------------- 3. outputs vs inputs, files
@pytest.fixture()
def pair(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (40, 64, 3), dtype=np.uint8)
    Image.fromarray(img).save(tmp_path / "a.png")
    Image.fromarray(np.roll(img, 2, axis=1)).save(tmp_path / "b.png")
    lab = np.zeros((40, 64), np.uint8)
    Image.fromarray(lab, mode="L").save(tmp_path / "s1.png")
    Image.fromarray(lab, mode="L").save(tmp_path / "s2.png")
    return tmp_path


def _infer(root: Path, *extra: str) -> list[str]:
    return ["infer", *(str(root / n) for n in ("a.png", "b.png", "s1.png", "s2.png")),
            "--device", "cpu", *extra]


def test_infer_outputs_never_overwrite_inputs_or_each_other(pair, capsys):
    (pair / "d.flo").mkdir()
    before = snapshot(pair)
    cases = [
        (["--out", str(pair / "a.png")], "is the input"),
        (["--out", str(pair / "s2.png")], "is the input"),
        (["--out", str(pair / "x.png"), "--color", str(pair / "x.png")], "two outputs"),
        (["--out", str(pair / "f.flo"), "--backward", str(pair / "f.flo")], "two outputs"),
        (["--out", str(pair / "f.flo"), "--color", str(pair / "b.png")], "is the input"),
        (["--out", str(pair / "d.flo")], "is a directory"),
    ]
    for extra, why in cases:
        assert main(_infer(pair, *extra)) == 2, extra
        assert why in one_line(capsys), extra
    assert snapshot(pair) == before  # nothing overwritten, nothing new


def test_import_official_refuses_its_input_and_a_directory(tmp_path, capsys):
    ckpt = tmp_path / "model_ckpt.pth.tar"
    ckpt.write_bytes(b"weights of a week of training")
    assert main(["import-official", str(ckpt), str(ckpt)]) == 2
    assert "is the input" in one_line(capsys)
    (tmp_path / "outdir").mkdir()
    assert main(["import-official", str(ckpt), str(tmp_path / "outdir")]) == 2
    assert "is a directory" in one_line(capsys)
    assert ckpt.read_bytes() == b"weights of a week of training"


def test_check_outputs_rules(tmp_path):
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "a.png").write_bytes(b"x")
    (tmp_path / "link.png").symlink_to(tmp_path / "in" / "a.png")
    (tmp_path / "hard.png").hardlink_to(tmp_path / "in" / "a.png")
    ins = [tmp_path / "in" / "a.png"]
    for out in ("link.png", "hard.png", "in/../in/a.png"):
        with pytest.raises(InputError, match="is the input"):
            check_outputs(ins, [tmp_path / out])
    with pytest.raises(InputError, match="contains the input"):
        check_outputs(ins, [tmp_path], kind="dir")
    check_outputs(ins, [tmp_path / "out.png", None, tmp_path / "b.png"])


# ------------------------------------------------------------------------ 4. labels
def test_one_label_validator_names_the_file_and_the_labelid_hint(pair, capsys):
    label_ids = np.full((4, 6), 7, np.uint8)  # labelId 7 = road; as a trainId: traffic light
    label_ids[0, :3] = 26
    with pytest.raises(InputError, match=r"m.png: .*labelId map: use --x labelid"):
        validate_label_map(label_ids, "trainid", source="m.png", hint="--x labelid")
    assert validate_label_map(label_ids, "labelid")[0, 0] == 13  # car
    with pytest.raises(InputError, match="single-channel"):
        validate_label_map(np.zeros((4, 6, 3), np.uint8))
    with pytest.raises(InputError, match="outside the trainid range") as exc:
        validate_label_map(np.full((2, 2), 200, np.uint8))
    assert "labelId" not in str(exc.value)  # 200 is no labelId either: no misleading hint
    # infer reads a labelId map given as trainIds: refused before the model runs
    Image.fromarray(np.kron(label_ids, np.ones((10, 11), np.uint8))[:40, :64],
                    mode="L").save(pair / "s1.png")
    assert main(_infer(pair, "--out", str(pair / "f.flo"))) == 2
    err = one_line(capsys)
    assert "s1.png" in err and "--label-format labelid" in err
    assert not (pair / "f.flo").exists()


# ------------------------------------------------------------- 5. and 6. evaluation
@pytest.fixture()
def flows(tmp_path):
    gt = np.zeros((20, 30, 2), np.float32)
    gt[..., 0] = 2.0
    write_flow(tmp_path / "gt.png", gt)
    write_flow(tmp_path / "pred.png", gt + 0.5)
    return tmp_path


def test_eval_semantic_must_be_single_channel_trainids(flows, capsys):
    base = ["eval", str(flows / "pred.png"), str(flows / "gt.png"), "--json"]
    rgb = np.random.default_rng(0).integers(0, 256, (20, 30, 3), dtype=np.uint8)
    cv2.imwrite(str(flows / "photo.png"), rgb)
    assert main([*base, "--semantic", str(flows / "photo.png")]) == 2
    assert "single-channel" in one_line(capsys)
    label_ids = np.full((20, 30), 7, np.uint8)  # labelIds: road below, sky (23) above
    label_ids[:8] = 23
    cv2.imwrite(str(flows / "lid.png"), label_ids)
    assert main([*base, "--semantic", str(flows / "lid.png")]) == 2
    assert "--semantic-format labelid" in one_line(capsys)
    assert main([*base, "--semantic", str(flows / "lid.png"), "--semantic-format",
                 "labelid"]) == 0
    out = capsys.readouterr().out
    assert '"road"' in out and '"sky"' in out and "traffic sign" not in out


def test_eval_refuses_non_finite_predictions(flows, capsys):
    for name, value in (("nan.npy", np.nan), ("inf.flo", np.inf)):
        write_flow(flows / name, np.full((20, 30, 2), value, np.float32))
        assert main(["eval", str(flows / name), str(flows / "gt.png")]) == 2
        err = one_line(capsys)
        assert "NaN, Inf or marked invalid at 600 of 600 evaluated pixels" in err, err
        assert name in err
    # NaN only where the ground truth is invalid does not change the score: accepted
    gt = np.zeros((20, 30, 2), np.float32)
    valid = np.ones((20, 30), bool)
    valid[:5] = False
    write_flow(flows / "gt2.png", gt, valid)
    pred = gt.copy()
    pred[:5] = np.nan
    write_flow(flows / "p2.npy", pred)
    assert main(["eval", str(flows / "p2.npy"), str(flows / "gt2.png"), "--json"]) == 0
    assert '"EPE_all": 0.0' in capsys.readouterr().out


def test_eval_error_images_never_land_in_an_input(flows, capsys):
    (flows / "pred").mkdir()
    (flows / "gt").mkdir()
    (flows / "pred.png").rename(flows / "pred" / "000000_10.png")
    (flows / "gt.png").rename(flows / "gt" / "000000_10.png")
    before = snapshot(flows)
    for where in ("pred", "gt", "pred/err"):
        assert main(["eval", str(flows / "pred"), str(flows / "gt"), "--error-image",
                     str(flows / where)]) == 2
        assert "input" in one_line(capsys)
    assert snapshot(flows) == before
    assert main(["eval", str(flows / "pred"), str(flows / "gt"), "--error-image",
                 str(flows / "err")]) == 0
    assert (flows / "err" / "000000_10.png").is_file()


# ------------------------------------------------------- leftovers of killed runs
def test_stale_partials_of_the_same_output_are_removed(tmp_path):
    src = write_translation_bag(tmp_path / "in", n=4, size=SIZE)
    stale = tmp_path / ".out.partial-k1ll3d"
    (stale / "out").mkdir(parents=True)
    (stale / "out" / "out_0.mcap").write_bytes(b"\0" * 100_000)
    other = tmp_path / ".other.partial-abc"  # another output's: not ours to remove
    other.mkdir()
    replay_bag(src, tmp_path / "out", estimator=ShiftEstimator(), progress=False)
    assert not stale.exists() and other.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.partial-abc", "in", "out"]
    assert not list(tmp_path.glob(".*.lock"))
    # the same for synth's staged folders
    (tmp_path / ".bench.partial-k1ll3d").mkdir()
    assert main(["synth", str(tmp_path / "bench"), "--pairs", "1", "--size", "64x128",
                 "--no-progress"]) == 0
    assert not (tmp_path / ".bench.partial-k1ll3d").exists()
    # while another command writes the same output, a second one is refused
    with exclusive_output(tmp_path / "out2"), pytest.raises(InputError, match="another"):
        replay_bag(src, tmp_path / "out2", estimator=ShiftEstimator(), progress=False)
    assert not (tmp_path / "out2").exists()


def test_bag2dataset_that_fails_on_arguments_leaves_nothing(tmp_path, capsys):
    bag = write_translation_bag(tmp_path / "bag", n=4, size=SIZE)
    ds = tmp_path / "ds"
    for bad in (["--image-topic", "/nope"], ["--semantic-topic", "/seg"],
                ["--sync-tolerance", "nan"], ["--min-flow-px", "inf"]):
        assert cli(["bag2dataset", str(bag), str(ds), "--no-progress", *bad]) == 2, bad
        one_line(capsys)
        assert not ds.exists(), bad
    # a run that created the folder but finished no sequence does not block a corrected one
    bad_sem = tmp_path / "badsem"
    from bags.writer import BagWriter

    with BagWriter(bad_sem) as w:
        for t in range(3):
            w.write_image("/camera/image_raw", 10**9 + t * 10**8, "c",
                          np.zeros((*SIZE, 3), np.uint8))
            w.write_image("/camera/semantic", 10**9 + t * 10**8, "c",
                          np.full(SIZE, 40, np.uint8))
    assert main(["bag2dataset", str(bad_sem), str(ds), "--no-progress"]) == 2
    one_line(capsys)
    assert main(["bag2dataset", str(bag), str(ds), "--no-progress"]) == 0
    assert (ds / "meta.json").exists() and not (ds / "badsem").exists()
