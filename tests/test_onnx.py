"""ONNX export: ONNX Runtime reproduces PyTorch's flow within 0.01 px (CLI and API)."""

from __future__ import annotations

import shutil

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from semarflow_core.checkpoint import save_checkpoint
from semarflow_core.errors import CheckpointError
from semarflow_core.model import ModelConfig, build_model, one_hot_labels
from semarflow_ros.cli import main


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """One export through the CLI (exporting costs ~10 s of CPU): (model, ckpt path, onnx)."""
    tmp = tmp_path_factory.mktemp("onnx")
    torch.manual_seed(0)
    cfg = ModelConfig.final()
    model = build_model(cfg).eval()
    save_checkpoint(tmp / "m.pt", cfg, model.state_dict(), {})
    out = tmp / "m.onnx"
    assert main(["export-onnx", str(out), "--checkpoint", str(tmp / "m.pt"),
                 "--size", "64x128"]) == 0
    return model, tmp / "m.pt", out


def test_export_onnx_cli_matches_pytorch(exported):
    model, _, out = exported
    # one self-contained file (no external-data side file, no temp left behind)
    assert sorted(p.name for p in out.parent.iterdir()) == ["m.onnx", "m.pt"]
    onnx.checker.check_model(str(out))
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["image1", "image2", "labels1", "labels2"]
    # an image pair with real structure: a smooth pattern shifted by (2, 3) px
    yy, xx = torch.meshgrid(torch.arange(64.0), torch.arange(128.0), indexing="ij")
    pattern = lambda dx, dy: torch.stack([  # noqa: E731
        0.5 + 0.5 * torch.sin((xx - dx) / 5 + c) * torch.cos((yy - dy) / 7) for c in range(3)])
    img1, img2 = pattern(0, 0)[None], pattern(3, 2)[None]
    lab = ((xx // 16 + yy // 16) % 19).long()[None]
    lab[:, :8] = 255
    got = sess.run(["flow"], {"image1": img1.numpy(), "image2": img2.numpy(),
                              "labels1": lab.numpy(), "labels2": lab.numpy()})[0]
    with torch.no_grad():
        want = model(img1, img2, one_hot_labels(lab), one_hot_labels(lab))["flows_fw"][0]
    assert got.shape == (1, 2, 64, 128)
    assert np.abs(got - want.numpy()).max() < 0.01
    assert np.abs(want.numpy()).max() > 0.1  # a non-trivial flow was compared


def test_export_onnx_bad_args(tmp_path, capsys):
    assert main(["export-onnx", str(tmp_path / "m.txt"), "--checkpoint",
                 str(tmp_path / "none.pt")]) == 2
    assert main(["export-onnx", str(tmp_path / "m.onnx"), "--checkpoint",
                 str(tmp_path / "none.pt")]) == 2
    assert "not found" in capsys.readouterr().err


def test_estimator_onnxruntime_engine_matches_torch(exported, tmp_path, monkeypatch):
    from semarflow_core.checkpoint import load_checkpoint
    from semarflow_core.engines.cache import onnx_path
    from semarflow_core.errors import InputError
    from semarflow_core.estimator import FlowEstimator

    monkeypatch.setenv("SEMARFLOW_CACHE", str(tmp_path / "cache"))
    ckpt = load_checkpoint(exported[1])
    # seed the cache with the CLI's export of the same weights (saves a second export)
    cache_file = onnx_path(ckpt, (64, 128))
    cache_file.parent.mkdir(parents=True)
    shutil.copy(exported[2], cache_file)
    rng = np.random.default_rng(0)
    img1 = rng.integers(0, 256, (70, 150, 3), dtype=np.uint8)
    img2 = np.roll(img1, 3, axis=1)
    lab = rng.integers(0, 19, (70, 150)).astype(np.uint8)
    ref = FlowEstimator(ckpt, device="cpu", input_size=(64, 128), engine="torch",
                        precision="fp32").estimate(
        img1, img2, lab, lab, backward=True)
    est = FlowEstimator(ckpt, device="cpu", input_size=(64, 128), engine="onnxruntime")
    res = est.estimate(img1, img2, lab, lab, backward=True)
    assert np.abs(res.forward - ref.forward).max() < 0.01
    assert np.abs(res.backward - ref.backward).max() < 0.01
    assert list((tmp_path / "cache").rglob("*.*")) == [cache_file]  # used, not re-exported
    # a corrupt cache entry is removed with a clear error (the next run re-exports)
    cache_file.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="unreadable"):
        FlowEstimator(ckpt, device="cpu", input_size=(64, 128), engine="onnxruntime")
    assert not cache_file.exists()
    with pytest.raises(InputError, match="fp32 only"):
        FlowEstimator(ckpt, device="cpu", precision="bf16", engine="onnxruntime")


@pytest.mark.parametrize("shape", [(1, 32, 8, 48), (2, 20, 5, 37)])  # 37: padded tiles
def test_export_graph_parts_equal_the_models(shape):
    from semarflow_core.model import correlation
    from semarflow_core.model.export import export_correlation, export_one_hot

    g = torch.Generator().manual_seed(0)
    f1, f2 = torch.randn(*shape, generator=g), torch.randn(*shape, generator=g)
    torch.testing.assert_close(export_correlation(f1, f2), correlation(f1, f2),
                               atol=1e-5, rtol=1e-5)
    lab = torch.randint(0, 19, (shape[0], shape[2], shape[3]), generator=g)
    lab[:, 0] = 255
    assert torch.equal(export_one_hot(lab), one_hot_labels(lab))
