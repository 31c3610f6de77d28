"""What the user owns is never deleted or replaced (docs/data_safety.md, second pass):
`--force` replaces only what the command wrote and keeps the user's files inside its
output; every file output refuses an existing file without `--force`; a run directory is
locked while a process trains in it; the same bag is never converted twice; a refused
`adapt` leaves nothing; a resumed `bag2dataset` leaves no temporaries."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from _training_data import make_sequences, tiny_config
from PIL import Image

from bags.synthetic import write_translation_bag
from semarflow_core.checkpoint import save_checkpoint
from semarflow_core.flow_io import write_flow
from semarflow_core.model import ModelConfig, build_model
from semarflow_ros.cli import main
from training.run_dir import lock_run_dir

SIZE = (32, 48)


def cli(args: list[str]) -> int:
    try:
        return main(args)
    except SystemExit as exc:  # argparse's refusals
        return int(exc.code)


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def snapshot(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Tiny inputs: two frames and label maps, a ground-truth flow, a bag, a random-weight
    checkpoint and an official-layout checkpoint."""
    r = tmp_path_factory.mktemp("h32")
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (40, 64, 3), dtype=np.uint8)
    Image.fromarray(img).save(r / "a.png")
    Image.fromarray(np.roll(img, 2, axis=1)).save(r / "b.png")
    for name in ("s1.png", "s2.png"):
        Image.fromarray(np.zeros((40, 64), np.uint8), mode="L").save(r / name)
    write_flow(r / "gt.png", np.ones((20, 30, 2), np.float32))
    write_translation_bag(r / "bag", n=3, size=SIZE)
    cfg = ModelConfig.final()
    torch.manual_seed(0)
    save_checkpoint(r / "m.pt", cfg, build_model(cfg).state_dict(), {})
    torch.save({"state_dict": {k.removeprefix(""): v for k, v in
                               build_model(cfg).state_dict().items()}}, r / "official.pth.tar")
    return r


def _model(r: Path) -> list[str]:
    return ["--checkpoint", str(r / "m.pt"), "--device", "cpu", "--engine", "torch"]


# ------------------------------------------------- --force keeps the user's files inside
@pytest.mark.parametrize("command", ["replay", "synth", "synth --bag"])
def test_force_keeps_files_the_command_did_not_write(root, tmp_path, capsys, command):
    out = tmp_path / "out"
    if command == "replay":
        args = ["replay", str(root / "bag"), str(out), "--input-size", "64x64",
                *_model(root), "--no-progress"]
    elif command == "synth":
        args = ["synth", str(out), "--pairs", "1", "--size", "64x128", "--no-progress"]
    else:
        args = ["synth", "--bag", str(out), "--length", "2", "--size", "64x128",
                "--no-progress"]
    assert cli(args) == 0
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask  # a normal folder, not mkdtemp's 0700
    (out / "my_notes.txt").write_text("a year of work")
    (out / "mine").mkdir()
    (out / "mine" / "data.csv").write_text("1,2")
    written = {n for n in snapshot(out) if not n.startswith(("my_notes", "mine"))}
    capsys.readouterr()
    assert cli(args) == 2  # without --force: refused
    assert "--force" in one_line(capsys)
    assert cli([*args, "--force"]) == 0
    err = capsys.readouterr().err
    assert "kept 2 entries it did not write: mine, my_notes.txt" in err, err
    assert (out / "my_notes.txt").read_text() == "a year of work"
    assert (out / "mine" / "data.csv").read_text() == "1,2"
    assert {n for n in snapshot(out) if not n.startswith(("my_notes", "mine"))} == written
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no leftovers


# --------------------------------------------- every file output refuses an existing file
def _file_output_cases(r: Path, t: Path) -> list[tuple[str, list[str], Path]]:
    infer = ["infer", *(str(r / n) for n in ("a.png", "b.png", "s1.png", "s2.png")),
             *_model(r), "--size", "64x64"]
    (t / "err").mkdir(exist_ok=True)
    return [
        ("infer --out", [*infer, "--out", str(t / "f.png")], t / "f.png"),
        ("infer --color", [*infer, "--out", str(t / "g.flo"), "--color", str(t / "c.png")],
         t / "c.png"),
        ("infer --backward", [*infer, "--out", str(t / "h.flo"), "--backward",
                              str(t / "bw.npy")], t / "bw.npy"),
        ("import-official", ["import-official", str(r / "official.pth.tar"),
                             str(t / "best.pt")], t / "best.pt"),
        ("export-onnx", ["export-onnx", str(t / "m.onnx"), "--checkpoint", str(r / "m.pt"),
                         "--size", "64x64", "--no-check"], t / "m.onnx"),
        ("eval --error-image", ["eval", str(r / "gt.png"), str(r / "gt.png"), "--error-image",
                                str(t / "err")], t / "err" / "gt.png"),
    ]


@pytest.mark.parametrize("case", range(6))
def test_file_outputs_refuse_existing_files_without_force(root, tmp_path, capsys, case):
    name, args, target = _file_output_cases(root, tmp_path)[case]
    target.write_bytes(b"the user's file")
    assert cli(args) == 2, name
    err = one_line(capsys)
    assert str(target) in err and "--force" in err, err
    assert target.read_bytes() == b"the user's file"
    assert cli([*args, "--force"]) == 0, capsys.readouterr().err
    assert target.read_bytes() != b"the user's file"  # --force: that file, replaced


def test_eval_force_replaces_only_its_own_error_images(root, tmp_path, capsys):
    err_dir = tmp_path / "err"
    err_dir.mkdir()
    (err_dir / "other.png").write_bytes(b"keep")
    args = ["eval", str(root / "gt.png"), str(root / "gt.png"), "--error-image", str(err_dir)]
    assert cli(args) == 0 and cli([*args, "--force"]) == 0
    assert (err_dir / "other.png").read_bytes() == b"keep"


def test_demo_refuses_its_earlier_outputs_without_force(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "demo_preview.png").write_bytes(b"an earlier preview")
    assert cli(["demo", "--out", str(out), "--no-progress"]) == 2
    err = one_line(capsys)
    assert "demo_preview.png" in err and "--force" in err
    (out / "demo").mkdir()
    (out / "demo" / "thesis.tex").write_text("mine")
    assert cli(["demo", "--out", str(out), "--force", "--no-progress"]) == 2
    assert "not a bag written by semarflow" in one_line(capsys)
    assert sorted(p.name for p in out.iterdir()) == ["demo", "demo_preview.png"]
    assert (out / "demo_preview.png").read_bytes() == b"an earlier preview"


# ----------------------------------------------------------- one trainer per run directory
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    r = tmp_path_factory.mktemp("run")
    cfg = tiny_config(make_sequences(r / "seq"))
    (r / "cfg.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["train", str(r / "cfg.yaml"), "--out", str(r / "run"), "--max-iters", "3"]) == 0
    return r


def test_a_run_being_trained_is_locked(trained, capsys):
    run = trained / "run"
    before = snapshot(run)
    with lock_run_dir(run):  # another process trains in it (an flock of its own)
        for args in (["train", "--resume", str(run)],
                     ["train", str(trained / "cfg.yaml"), "--out", str(run), "--force"]):
            assert cli(args) == 2
            assert "another process" in one_line(capsys)
    assert snapshot(run) == before  # not one line logged twice


def test_an_unlocked_run_resumes_and_a_dead_process_lock_never_blocks(trained, tmp_path):
    run = trained / "run"
    # a lock file left by a killed process (no flock held): does not block
    (run.parent / f".{run.name}.lock").write_text("999999\n")
    assert main(["train", "--resume", str(run), "--max-iters", "4"]) == 0
    lines = (run / "metrics.jsonl").read_text().splitlines()
    iters = [yaml.safe_load(line).get("iteration") for line in lines]
    assert iters == sorted(iters) and len(set(iters)) == len(iters)  # no iteration twice
    assert not (run.parent / f".{run.name}.lock").exists()  # released on exit


# ------------------------------------------------------------ the same bag is used once
def test_duplicate_bags_are_refused(root, tmp_path, capsys):
    bag = root / "bag"
    (tmp_path / "alias").symlink_to(bag)
    for other in (bag, tmp_path / "alias", Path(f"{bag}/../bag")):
        out = tmp_path / "ds"
        assert cli(["bag2dataset", str(bag), str(other), str(out), "--no-progress"]) == 2
        assert "given twice" in one_line(capsys)
        assert not out.exists()
        assert cli(["adapt", str(bag), "--val-bag", str(other), "--out",
                    str(tmp_path / "run"), "--no-progress"]) == 2
        assert "given twice" in one_line(capsys)
        assert not (tmp_path / "run").exists()


def test_same_file_under_two_names_is_refused(tmp_path):
    from semarflow_core.errors import InputError
    from semarflow_core.fileutil import check_distinct

    (tmp_path / "a.mcap").write_bytes(b"x")
    os.link(tmp_path / "a.mcap", tmp_path / "b.mcap")
    with pytest.raises(InputError, match="given twice"):
        check_distinct([tmp_path / "a.mcap", tmp_path / "b.mcap"], "bag")
    (tmp_path / "c.mcap").write_bytes(b"x")
    check_distinct([tmp_path / "a.mcap", tmp_path / "c.mcap"], "bag")  # equal bytes: fine


# --------------------------------------------------------------- a refusal leaves nothing
def test_refused_adapt_leaves_nothing(root, tmp_path, capsys):
    run = tmp_path / "run"
    base = ["adapt", str(root / "bag"), "--out", str(run), "--checkpoint", str(root / "m.pt"),
            "--no-progress"]
    for bad in ("optim.lr.0.lr=.nan", "optim.lr=[]", "optim.lr.0.lr=-1"):
        assert cli([*base, "--set", bad]) == 2
        assert "optim.lr" in one_line(capsys)
        assert not run.exists()
    short = write_translation_bag(tmp_path / "short", n=1, size=SIZE)  # refused in conversion
    assert cli(["adapt", str(short), *base[2:]]) == 2
    assert "short" in one_line(capsys)
    assert not run.exists()  # so the corrected command is not "an adapt run of other bags"


# ------------------------------------------------------------------ bag2dataset resume
def test_bag2dataset_resume_removes_stale_temporaries(tmp_path, monkeypatch):
    import bags.to_dataset as to_dataset
    from bags.to_dataset import MARKER, convert_bags

    a = write_translation_bag(tmp_path / "a", n=4, size=SIZE)
    b = write_translation_bag(tmp_path / "b", n=4, size=SIZE, seed=5)
    convert = to_dataset._convert_job

    def killed(args):  # a SIGKILL while b's PNGs were written leaves temporaries
        if args[2] == "b":
            (tmp_path / "ds" / "b" / "image").mkdir(parents=True)
            (tmp_path / "ds" / "b" / "image" / ".000001.x1y2.tmp.png").write_bytes(b"")
            (tmp_path / "ds" / "a" / "semantic" / ".000003.abcd.tmp.png").write_bytes(b"\x89P")
            raise KeyboardInterrupt
        return convert(args)

    monkeypatch.setattr(to_dataset, "_convert_job", killed)
    with pytest.raises(KeyboardInterrupt):
        convert_bags([a, b], tmp_path / "ds", progress=False)
    assert (tmp_path / "ds" / MARKER).exists()
    monkeypatch.setattr(to_dataset, "_convert_job", convert)
    convert_bags([a, b], tmp_path / "ds", progress=False)
    assert not [p for p in (tmp_path / "ds").rglob("*") if ".tmp" in p.name]
