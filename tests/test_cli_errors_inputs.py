"""Hostile inputs end in one line and exit 2, and never in a silent wrong result
(docs/data_safety.md, second pass): decompression bombs and truncated PNGs, unbounded
sizes, config values out of range, non-finite weights, 16-bit and RGBA frames, and
messages that state their facts."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import torch
import yaml
from _training_data import make_sequences, tiny_config
from PIL import Image

from bags.synthetic import write_translation_bag
from bags.topics import skip_reason
from semarflow_core import image_msg
from semarflow_core.checkpoint import FORMAT, load_checkpoint, save_checkpoint
from semarflow_core.errors import CheckpointError, InputError
from semarflow_core.flow_io import write_flow
from semarflow_core.image_io import MAX_IMAGE_PIXELS, read_rgb
from semarflow_core.labels import validate_label_map
from semarflow_core.model import ModelConfig, build_model
from semarflow_ros.cli import main

REPO = Path(__file__).resolve().parents[1]
LAYOUT = json.loads((REPO / "tests" / "data" / "official_checkpoint_layout.json")
                    .read_text())["variants"]


def cli(args: list[str]) -> int:
    try:
        return main(args)
    except SystemExit as exc:
        return int(exc.code)


def refused(capfd, args: list[str], *words: str) -> str:
    """Exit 2 and exactly one line on the process's stderr (fd 2: libpng's too)."""
    assert cli(args) == 2, args
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    return err


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))


def bomb_png(path: Path, side: int = 100_000) -> Path:
    """A few hundred bytes whose header claims side x side pixels."""
    ihdr = struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr)
                     + _chunk(b"IDAT", zlib.compress(b"\0" * 1000)) + _chunk(b"IEND", b""))
    return path


@pytest.fixture(scope="module")
def r(tmp_path_factory):
    root = tmp_path_factory.mktemp("hostile")
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (40, 64, 3), dtype=np.uint8)
    Image.fromarray(img).save(root / "a.png")
    Image.fromarray(np.roll(img, 2, axis=1)).save(root / "b.png")
    Image.fromarray(np.zeros((40, 64), np.uint8), mode="L").save(root / "s.png")
    write_flow(root / "gt.png", np.ones((20, 30, 2), np.float32))
    bomb_png(root / "bomb.png")
    bomb_png(root / "big.png", side=8000)  # 64 MP: under Pillow's own limit, over ours
    data = (root / "gt.png").read_bytes()
    (root / "trunc.png").write_bytes(data[: len(data) // 2])
    cfg = ModelConfig.final()
    torch.manual_seed(0)
    sd = build_model(cfg).state_dict()
    save_checkpoint(root / "m.pt", cfg, sd, {})
    bad = {k: v.clone() for k, v in sd.items()}
    next(iter(bad.values())).view(-1)[0] = float("nan")
    torch.save({"format": FORMAT, "version": 1, "config": cfg.to_dict(), "state_dict": bad,
                "metadata": {}}, root / "nan.pt")
    official = {k: torch.zeros(s) for k, s in LAYOUT["final"]["tensors"].items()}
    next(iter(official.values())).view(-1)[0] = float("inf")
    torch.save({"state_dict": official}, root / "nan_official.pth.tar")
    (root / "text.pt").write_text("elephant\n")
    (root / "empty.pt").write_bytes(b"")
    write_translation_bag(root / "bag", n=3, size=(32, 48))
    (root / "cfg.yaml").write_text(yaml.safe_dump(tiny_config(make_sequences(root / "seq"))))
    return root


def _infer(r: Path, img1: str = "a.png", sem: str = "s.png", *extra: str) -> list[str]:
    return ["infer", str(r / img1), str(r / "b.png"), str(r / sem), str(r / "s.png"),
            "--checkpoint", str(r / "m.pt"), "--device", "cpu", "--engine", "torch",
            "--size", "64x64", *extra]


# ------------------------------------------------------------ bombs and truncated PNGs
@pytest.mark.parametrize("name", ["bomb.png", "big.png"])
def test_image_bombs_are_refused_from_the_header(r, tmp_path, capfd, name):
    out = ["--out", str(tmp_path / "f.flo")]
    for args in (_infer(r, name, "s.png", *out), _infer(r, "a.png", name, *out),
                 ["eval", str(r / name), str(r / "gt.png")],
                 ["eval", str(r / "gt.png"), str(r / name)],
                 ["eval", str(r / "gt.png"), str(r / "gt.png"), "--obj-map", str(r / name)]):
        refused(capfd, args, name, "megapixels")
    assert not (tmp_path / "f.flo").exists()


def test_truncated_png_is_one_line_without_libpng_noise(r, tmp_path, capfd):
    out = ["--out", str(tmp_path / "f.flo")]
    for args in (_infer(r, "trunc.png", "s.png", *out), _infer(r, "a.png", "trunc.png", *out),
                 ["eval", str(r / "trunc.png"), str(r / "gt.png")]):
        err = refused(capfd, args, "trunc.png", "truncated")
        assert "libpng" not in err


def test_npy_whose_header_claims_75_gb_is_refused(r, tmp_path, capfd):
    from numpy.lib import format as npy_format

    path = tmp_path / "huge.npy"
    with open(path, "wb") as fh:
        npy_format.write_array_header_1_0(
            fh, {"descr": "<f4", "fortran_order": False, "shape": (100_000, 100_000, 2)})
        fh.write(b"\0" * 64)
    refused(capfd, ["eval", str(path), str(r / "gt.png")], "huge.npy")


# --------------------------------------------------------------------- bounded sizes
@pytest.mark.parametrize("args", [
    ["export-onnx", "x.onnx", "--size", "64000x64000"],
    ["bench", "--size", "64000x64000"],
    ["bench", "--input-size", "64000x64000"],
    ["infer", "a", "b", "--out", "x.flo", "--size", "6400x6400"],
    ["replay", "in", "out", "--input-size", "4096x4096"],
    ["demo", "--input-size", "4096x8192"],
    ["synth", "out", "--size", "64000x64000"],
])
def test_sizes_are_bounded(capfd, args):
    refused(capfd, args, "larger than")


# --------------------------------------------------------------------- config values
BAD_SETS = [("optim.lr.0.lr=.nan", "optim.lr.0.lr"), ("optim.lr.0.lr=-1", "optim.lr.0.lr"),
            ("optim.lr=[]", "optim.lr"), ("optim.lr.1.max_lr=nan", "optim.lr.1.max_lr"),
            ("optim.lr.1.pct_start=1.5", "optim.lr.1.pct_start"),
            ("optim.lr.0.max_lr=1", "optim.lr.0.max_lr"), ("ar.weight=-1", "ar.weight"),
            ("optim.betas=[0.9,1.5]", "optim.betas"),
            ("data.stages.0.dataset.stride=.inf", "data.stages.0.dataset.stride"),
            ("ar.zoom=[1.4,1.0]", "ar.zoom"), ("ar.blur_prob=1.5", "ar.blur_prob"),
            ("sem_aug.scale_range=[0.8]", "sem_aug.scale_range"),
            ("ar.rotate=-1", "ar.rotate"), ("sem_aug.cache_size=0", "sem_aug.cache_size")]


@pytest.mark.parametrize("bad,key", BAD_SETS)
def test_train_refuses_bad_config_values_with_their_key(r, tmp_path, capfd, bad, key):
    refused(capfd, ["train", str(r / "cfg.yaml"), "--out", str(tmp_path / "run"),
                    "--set", bad], key)
    assert not (tmp_path / "run").exists()


def test_jittered_background_refuses_contrast_jitter_at_load(r, tmp_path, capfd):
    """The release's loader jitters brightness only (docs/method.md): said before training."""
    refused(capfd, ["train", str(r / "cfg.yaml"), "--out", str(tmp_path / "run"),
                    "--set", "sem_aug.background=jittered", "--set", "ar.contrast=0.2"],
            "ar.contrast")
    assert not (tmp_path / "run").exists()


def test_adapt_refuses_a_nan_learning_rate_before_training(r, tmp_path, capfd):
    refused(capfd, ["adapt", str(r / "bag"), "--out", str(tmp_path / "run"), "--checkpoint",
                    str(r / "m.pt"), "--set", "optim.lr.0.lr=.nan", "--no-progress"],
            "optim.lr.0.lr", "finite")
    assert not (tmp_path / "run").exists()


def test_config_files_that_are_not_yaml_text(tmp_path, capfd):
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00\x01 binary")
    refused(capfd, ["train", str(tmp_path / "bin.yaml")], "bin.yaml", "UTF-8")
    (tmp_path / "bad.yaml").write_text("name: x\ndata:\n  size: [1\n  a: {\n")
    refused(capfd, ["train", str(tmp_path / "bad.yaml")], "bad.yaml", "invalid YAML")


# ------------------------------------------------------------------ non-finite weights
def test_non_finite_weights_are_refused_at_import_and_load(r, tmp_path, capfd):
    refused(capfd, ["import-official", str(r / "nan_official.pth.tar"), str(tmp_path / "m.pt")],
            "non-finite weights")
    assert not (tmp_path / "m.pt").exists()
    for args in (_infer(r, "a.png", "s.png", "--out", str(tmp_path / "f.flo"),
                        "--checkpoint", str(r / "nan.pt")),
                 ["export-onnx", str(tmp_path / "m.onnx"), "--checkpoint", str(r / "nan.pt")],
                 ["bench", "--checkpoint", str(r / "nan.pt"), "--iters", "1"]):
        refused(capfd, args, "nan.pt", "non-finite weights")
    assert not list(tmp_path.iterdir())
    with pytest.raises(CheckpointError, match="non-finite"):
        load_checkpoint(r / "nan.pt")


def test_a_nan_onnx_comparison_never_passes(r, tmp_path, capfd, monkeypatch):
    import semarflow_ros.commands.export_onnx as export_onnx

    monkeypatch.setattr(export_onnx, "compare_with_torch", lambda *a, **k: float("nan"))
    refused(capfd, ["export-onnx", str(tmp_path / "m.onnx"), "--checkpoint", str(r / "m.pt"),
                    "--size", "64x64"], "not finite")
    assert not list(tmp_path.iterdir())


def test_infer_never_writes_a_nan_flow(r, tmp_path, capfd, monkeypatch):
    from semarflow_core.estimator import FlowEstimator

    real = FlowEstimator.estimate

    def nan_flow(self, *a, **k):
        res = real(self, *a, **k)
        res.forward[...] = np.nan
        return res

    monkeypatch.setattr(FlowEstimator, "estimate", nan_flow)
    refused(capfd, _infer(r, "a.png", "s.png", "--out", str(tmp_path / "f.flo")), "NaN")
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------ frames read as they are
def test_16bit_grey_rgba_and_palette_frames_read_as_the_images_they_are(tmp_path):
    rng = np.random.default_rng(1)
    grey16 = rng.integers(0, 65536, (24, 32), dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "g16.png"), grey16)
    got = read_rgb(tmp_path / "g16.png")
    assert got.dtype == np.uint8 and got.shape == (24, 32, 3)
    np.testing.assert_allclose(got[..., 0], grey16 / 257.0, atol=0.51)  # scaled, not white
    assert got.std() > 20
    grey8 = rng.integers(0, 256, (24, 32), dtype=np.uint8)
    Image.fromarray(grey8, mode="L").save(tmp_path / "g8.png")
    np.testing.assert_array_equal(read_rgb(tmp_path / "g8.png"), np.dstack([grey8] * 3))
    rgb = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    Image.fromarray(np.dstack([rgb, np.full((24, 32), 7, np.uint8)]), "RGBA").save(
        tmp_path / "rgba.png")
    np.testing.assert_array_equal(read_rgb(tmp_path / "rgba.png"), rgb)
    Image.fromarray(rgb).convert("P").save(tmp_path / "p.png")
    assert read_rgb(tmp_path / "p.png").shape == (24, 32, 3)
    Image.fromarray(rng.random((4, 4)).astype(np.float32), mode="F").save(tmp_path / "f.tif")
    with pytest.raises(InputError, match="floating-point"):
        read_rgb(tmp_path / "f.tif")
    assert MAX_IMAGE_PIXELS == 50_000_000  # the documented limit (docs/data_safety.md)


# -------------------------------------------------------------- messages with the facts
def test_skip_reasons_keep_their_numbers():
    try:
        validate_label_map(np.full((4, 4), 40, np.uint8), "trainid", source="semantic map")
    except InputError as exc:
        assert skip_reason("semantic map", exc) == (
            "bad semantic map: values outside the trainid range 0..18")
    try:
        image_msg.image_to_rgb(SimpleNamespace(height=4, width=4, step=4, encoding="mono8",
                                               is_bigendian=0, data=bytes(10)))
    except InputError as exc:
        reason = skip_reason("image", exc)
    assert "data has 10 bytes, expected step x height = 16" in reason, reason
    seen = {f"bad image: data has {n} bytes": 1 for n in (1, 2, 3)}  # many sizes: one key
    assert skip_reason("image", InputError("data has 4 bytes"), seen) == (
        "bad image: data has N bytes")


@pytest.mark.parametrize("name,words", [("text.pt", ("neither a zip archive nor a pickle",)),
                                        ("empty.pt", ("empty file",))])
def test_unreadable_checkpoints_say_why(r, tmp_path, capfd, name, words):
    err = refused(capfd, _infer(r, "a.png", "s.png", "--out", str(tmp_path / "f.flo"),
                                "--checkpoint", str(r / name)), name, *words)
    assert "(101)" not in err and "()" not in err


def test_an_empty_trainer_state_says_so(r, tmp_path, capfd):
    run = tmp_path / "run"
    assert cli(["train", str(r / "cfg.yaml"), "--out", str(run), "--max-iters", "3"]) == 0
    capfd.readouterr()
    (run / "checkpoints" / "state_rank0.pt").write_bytes(b"")
    err = refused(capfd, ["train", "--resume", str(run)], "state_rank0.pt", "empty file")
    assert "()" not in err


def test_multi_line_errors_are_joined_into_one(capfd, monkeypatch):
    import semarflow_ros.commands.eval_cmd as eval_cmd

    def fail(args):
        raise InputError("first line\nsecond line\n")

    monkeypatch.setattr(eval_cmd, "run", fail)
    refused(capfd, ["eval", "a", "b"], "first line; second line")


def test_compressed_image_bombs_in_bags_are_dropped_not_decoded(r):
    from semarflow_core.compressed_image import to_labels, to_rgb

    for side in (100_000, 8000):
        path = bomb_png(r / f"bomb{side}.png", side=side)
        msg = SimpleNamespace(format="png", data=np.frombuffer(path.read_bytes(), np.uint8))
        for fn in (to_rgb, to_labels):
            with pytest.raises(InputError, match="megapixels"):
                fn(msg)
