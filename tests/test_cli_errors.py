"""Every refusal is one line and exit code 2, never a traceback (issue 14): outputs that
cannot be written (under /proc, onto a full disk), values that are not numbers, settings
that would divide by zero, a directory given as a config file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from _training_data import make_sequences, tiny_config
from PIL import Image

from bags.synthetic import write_translation_bag
from semarflow_core.flow_io import write_flow
from semarflow_ros.cli import main

REPO = Path(__file__).resolve().parents[1]
LAYOUT = json.loads((REPO / "tests" / "data" / "official_checkpoint_layout.json")
                    .read_text())["variants"]
UNWRITABLE = Path("/proc/semarflow-test")  # nothing can be created under /proc, not even as root


def cli(args: list[str]) -> int:
    try:
        return main(args)
    except SystemExit as exc:  # argparse's refusals
        return int(exc.code)


def refused(capsys, args: list[str], *words: str) -> str:
    assert cli(args) == 2, args
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    return err


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (40, 64, 3), dtype=np.uint8)
    Image.fromarray(img).save(root / "a.png")
    Image.fromarray(np.roll(img, 2, axis=1)).save(root / "b.png")
    for name in ("s1.png", "s2.png"):
        Image.fromarray(np.zeros((40, 64), np.uint8), mode="L").save(root / name)
    write_flow(root / "gt.png", np.ones((20, 30, 2), np.float32))
    write_translation_bag(root / "bag", n=3, size=(32, 48))
    sd = {k: torch.randn(s) for k, s in LAYOUT["final"]["tensors"].items()}
    torch.save({"state_dict": sd}, root / "official.pth.tar")
    data = make_sequences(root / "seq")
    cfg = tiny_config(data)
    (root / "cfg.yaml").write_text(yaml.safe_dump(cfg))
    return root


def _infer(root: Path, *extra: str) -> list[str]:
    return ["infer", *(str(root / n) for n in ("a.png", "b.png", "s1.png", "s2.png")),
            "--device", "cpu", *extra]


def test_unwritable_outputs(inputs, capsys):
    r, bad = inputs, UNWRITABLE
    cases = [
        (_infer(r, "--out", str(bad / "f.flo")), str(bad / "f.flo")),
        (_infer(r, "--out", str(r / "f.flo"), "--color", str(bad / "c.png")),
         str(bad / "c.png")),
        (["synth", str(bad / "bench"), "--pairs", "1", "--size", "64x128", "--no-progress"],
         str(bad)),
        (["synth", "--bag", str(bad / "drive"), "--length", "2", "--size", "64x128",
          "--no-progress"], str(bad)),
        (["train", str(r / "cfg.yaml"), "--out", str(bad / "run")], str(bad)),
        (["bag2dataset", str(r / "bag"), str(bad / "ds"), "--no-progress"], str(bad)),
        (["replay", str(r / "bag"), str(bad / "out"), "--no-progress"], str(bad / "out")),
        (["import-official", str(r / "official.pth.tar"), str(bad / "m.pt")], str(bad / "m.pt")),
        (["export-onnx", str(bad / "m.onnx"), "--no-check"], str(bad / "m.onnx")),
        (["eval", str(r / "gt.png"), str(r / "gt.png"), "--error-image", str(bad / "err")],
         str(bad / "err")),
    ]
    for args, path in cases:
        err = refused(capsys, args, path)
        assert ".partial-" not in err and ".tmp" not in err, err  # the path the user gave
    assert not (r / "f.flo").exists()  # --color failed: no output half written


def test_full_disk(inputs, tmp_path):
    """Outputs larger than the space left (RLIMIT_FSIZE: writes fail with EFBIG as on a
    full disk): one line per command, and no file, not even a temporary one, left."""
    runs = {"flo": ["--out", "f.flo"], "npy": ["--out", "f.npy"],
            "color": ["--out", "kept.npy", "--color", "c.png"]}
    code = textwrap.dedent(f"""
        import resource, signal, sys
        import semarflow_core.flow_io as flow_io
        from semarflow_ros.cli import main
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (1500, resource.RLIM_INFINITY))
        base = {_infer(inputs, "--engine", "torch")!r}  # no engine cache written meanwhile
        for name, extra in {runs!r}.items():
            if name == "color":  # the flow (larger than the colour image) is kept in memory
                flow_io.write_flow = lambda *a, **k: None
            print(name, main(base + extra), file=sys.stderr, flush=True)
        print("ckpt", main(["import-official", {str(inputs / "official.pth.tar")!r}, "m.pt"]),
              file=sys.stderr, flush=True)  # torch.save's failed write
    """)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, text=True,
                          capture_output=True, timeout=300)
    err = proc.stderr
    assert proc.returncode == 0 and "Traceback" not in err, err
    lines = err.splitlines()
    for name in [*runs, "ckpt"]:
        assert f"{name} 2" in lines, err
    for name in ("f.flo", "f.npy", "c.png"):
        assert f"semarflow infer: error: {name}: cannot write (" in err, err
    assert "semarflow import-official: error: m.pt: cannot write (" in err, err
    assert list(tmp_path.iterdir()) == [], err


def test_bad_values(inputs, capsys, tmp_path):
    r = inputs
    train = ["train", str(r / "cfg.yaml"), "--out", str(tmp_path / "run")]
    refused(capsys, ["train", "/tmp"], "/tmp", "directory")
    refused(capsys, [*train, "--set", "optim.iters=abc"], "optim.iters", "integer")
    refused(capsys, [*train, "--set", "run.val_every=0"], "run.val_every", ">= 1")
    refused(capsys, [*train, "--set", "optim.grad_clip=.nan"], "optim.grad_clip", "finite")
    refused(capsys, [*train, "--set", "data.hflip=2"], "data.hflip", "true or false")
    assert not (tmp_path / "run").exists()  # refused before anything is created
    replay = ["replay", str(r / "bag"), str(tmp_path / "out"), "--no-progress"]
    refused(capsys, [*replay, "--start", "nan"], "--start", "finite")
    refused(capsys, [*replay, "--end", "-1"], "--end", ">= 0")
    refused(capsys, [*replay, "--sync-tolerance", "inf"], "--sync-tolerance", "finite")
    refused(capsys, [*replay, "--max-frame-gap", "0"], "--max-frame-gap", "> 0")
    to_ds = ["bag2dataset", str(r / "bag"), str(tmp_path / "ds"), "--no-progress"]
    refused(capsys, [*to_ds, "--sync-tolerance", "nan"], "--sync-tolerance")
    refused(capsys, [*to_ds, "--min-flow-px", "nan"], "--min-flow-px")
    refused(capsys, [*to_ds, "--val-fraction", "nan"], "--val-fraction")
    assert not (tmp_path / "out").exists() and not (tmp_path / "ds").exists()
    play = ["play", str(r / "bag"), "--quiet"]
    refused(capsys, [*play, "--start", "nan"], "--start", "finite")
    refused(capsys, [*play, "--rate", "inf"], "--rate", "finite")
    refused(capsys, [*play, "--delay", "inf"], "--delay", "finite")  # used to wait forever


def test_unknown_commands_and_options_are_one_line(capsys):
    refused(capsys, ["frobnicate"], "unknown command 'frobnicate'")
    refused(capsys, ["--bogus"], "unknown option '--bogus'")
    refused(capsys, ["eval", "a", "b", "--bogus"], "unrecognized arguments",
            "semarflow eval --help")
    refused(capsys, ["eval"], "required: pred, gt")
