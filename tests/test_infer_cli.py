"""`semarflow infer`, `import-official` and `bench` end to end (in-process and one real
subprocess): outputs by extension, colour image, backward flow, and exit code 2 with one
clear line on bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from semarflow_core.checkpoint import load_checkpoint, save_checkpoint
from semarflow_core.estimator import FlowEstimator
from semarflow_core.flow_io import read_flow
from semarflow_core.model import ModelConfig, build_model
from semarflow_ros.cli import main

LAYOUT = json.loads((Path(__file__).parent / "data" / "official_checkpoint_layout.json")
                    .read_text())["variants"]
SIZE = ["--size", "64x128", "--device", "cpu"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("scene")
    torch.manual_seed(0)
    cfg = ModelConfig.final()
    save_checkpoint(root / "m.pt", cfg, build_model(cfg).state_dict(), {})
    rng = np.random.default_rng(0)
    img1 = rng.integers(0, 256, (50, 90, 3), dtype=np.uint8)
    img2 = np.roll(img1, 2, axis=1)
    lab1 = rng.integers(0, 19, (50, 90)).astype(np.uint8)
    lab1[:2] = 255
    Image.fromarray(img1).save(root / "a.png")
    Image.fromarray(img2).save(root / "b.png")
    Image.fromarray(lab1, mode="L").save(root / "sa.png")
    Image.fromarray(np.roll(lab1, 2, axis=1), mode="L").save(root / "sb.png")
    return root


def _args(root: Path, *extra: str) -> list[str]:
    return ["infer", str(root / "a.png"), str(root / "b.png"), str(root / "sa.png"),
            str(root / "sb.png"), "--checkpoint", str(root / "m.pt"), *SIZE, *extra]


def test_infer_writes_every_format(scene, tmp_path, capsys):
    out = tmp_path / "f.npy"
    assert main(_args(scene, "--out", str(out), "--color", str(tmp_path / "c.png"),
                      "--backward", str(tmp_path / "bw.flo"))) == 0
    assert "wrote" in capsys.readouterr().out
    flow = np.load(out)
    assert flow.shape == (50, 90, 2) and flow.dtype == np.float32
    est = FlowEstimator(scene / "m.pt", device="cpu", input_size=(64, 128))
    imgs = [np.asarray(Image.open(scene / n)) for n in ("a.png", "b.png", "sa.png", "sb.png")]
    ref = est.estimate(*imgs, backward=True)
    np.testing.assert_allclose(flow, ref.forward, atol=1e-5)
    bw, valid = read_flow(tmp_path / "bw.flo")
    np.testing.assert_allclose(bw, ref.backward, atol=1e-5)
    assert valid.all()
    color = np.asarray(Image.open(tmp_path / "c.png"))
    assert color.shape == (50, 90, 3) and color.dtype == np.uint8
    assert main(_args(scene, "--out", str(tmp_path / "f.png"))) == 0
    got, valid = read_flow(tmp_path / "f.png")
    np.testing.assert_allclose(got, ref.forward, atol=1 / 64)  # KITTI PNG: 1/64 px steps
    assert valid.all()


@pytest.mark.parametrize("refine", ["variational", "dis"])
def test_infer_refine_is_the_refined_estimate(scene, tmp_path, refine):
    out = tmp_path / "f.npy"
    assert main(_args(scene, "--out", str(out), "--refine", refine)) == 0
    est = FlowEstimator(scene / "m.pt", device="cpu", input_size=(64, 128), refine=refine)
    imgs = [np.asarray(Image.open(scene / n)) for n in ("a.png", "b.png", "sa.png", "sb.png")]
    np.testing.assert_allclose(np.load(out), est.estimate(*imgs).forward, atol=1e-4)
    plain = FlowEstimator(scene / "m.pt", device="cpu", input_size=(64, 128))
    assert not np.allclose(np.load(out), plain.estimate(*imgs).forward, atol=1e-3)


@pytest.mark.parametrize("edit, match", [
    (lambda a, r: a.__setitem__(1, str(r / "missing.png")), "image not found"),
    (lambda a, r: a.__setitem__(a.index("--out") + 1, str(r / "x.txt")), "unknown flow file"),
    (lambda a, r: a.__setitem__(a.index("--checkpoint") + 1, str(r / "a.png")),
     "not a PyTorch checkpoint"),
    (lambda a, r: a.__setitem__(3, str(r / "a.png")), "single-channel"),
    (lambda a, r: (a.pop(4), a.pop(3)), "needs semantic maps"),
    (lambda a, r: a.pop(4), "give both SEM1 and SEM2"),
])
def test_infer_bad_input_exits_2_with_one_line(scene, tmp_path, capsys, edit, match):
    args = _args(scene, "--out", str(tmp_path / "f.npy"))
    edit(args, scene)
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err, err
    assert not (tmp_path / "f.npy").exists()


def test_infer_bad_size_is_usage_error(scene, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main([*_args(scene, "--out", str(tmp_path / "f.npy")), "--size", "100x128"])
    assert exc.value.code == 2


def test_infer_subprocess_no_traceback(scene, tmp_path):
    args = _args(scene, "--out", str(tmp_path / "f.npy"))
    args[1] = str(scene / "nope.png")
    proc = subprocess.run([sys.executable, "-m", "semarflow_ros.cli", *args],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "image not found" in proc.stderr


def test_import_official_cli(tmp_path, capsys):
    sd = {k: torch.randn(s) for k, s in LAYOUT["baseline"]["tensors"].items()}
    torch.save({"state_dict": sd, "iter": 7}, tmp_path / "model_ckpt.pth.tar")
    assert main(["import-official", str(tmp_path / "model_ckpt.pth.tar"),
                 str(tmp_path / "ours.pt")]) == 0
    assert "baseline" in capsys.readouterr().out
    ckpt = load_checkpoint(tmp_path / "ours.pt")
    assert ckpt.config == ModelConfig.baseline() and ckpt.metadata["iter"] == 7
    sd["conv_1x1.2.0.weight"] = torch.randn(32, 90, 1, 1)
    torch.save({"state_dict": sd}, tmp_path / "bad.pth.tar")
    assert main(["import-official", str(tmp_path / "bad.pth.tar"), str(tmp_path / "o.pt")]) == 2
    err = capsys.readouterr().err
    assert "conv_1x1.2.0.weight" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.pt").exists()


def test_bench_json(capsys, tmp_path, monkeypatch):
    from semarflow_core.engines import cpu_has_native_bf16

    monkeypatch.setenv("SEMARFLOW_CACHE", str(tmp_path / "cache"))
    assert main(["bench", "--size", "64x128", "--iters", "2", "--warmup", "1", "--json",
                 "--threads", "2"]) == 0
    res = json.loads(capsys.readouterr().out)
    for key in ("median_ms", "p90_ms", "fps", "size", "device", "precision", "peak_rss_mb",
                "load_s", "first_call_s"):
        assert key in res
    assert res["size"] == "64x128" and res["device"] == "cpu" and res["median_ms"] > 0
    # what `auto` chose is reported, next to what was asked for
    assert res["engine"] == "openvino" and res["threads"] == 2
    assert res["precision"] == ("bf16" if cpu_has_native_bf16() else "fp32")
    assert res["requested"] == {"engine": "auto", "precision": "auto"}
    assert main(["bench", "--size", "64x128", "--precision", "fp16", "--device", "cpu"]) == 2
