"""ONNX export: ONNX Runtime reproduces PyTorch's flow within 0.01 px (CLI and API)."""

from __future__ import annotations

import numpy as np
import onnx
import onnxruntime as ort
import torch

from semarflow_core.checkpoint import save_checkpoint
from semarflow_core.model import ModelConfig, build_model, one_hot_labels
from semarflow_ros.cli import main


def test_export_onnx_cli_matches_pytorch(tmp_path, capsys):
    torch.manual_seed(0)
    cfg = ModelConfig.final()
    model = build_model(cfg).eval()
    save_checkpoint(tmp_path / "m.pt", cfg, model.state_dict(), {})
    out = tmp_path / "m.onnx"
    assert main(["export-onnx", str(out), "--checkpoint", str(tmp_path / "m.pt"),
                 "--size", "64x128"]) == 0
    assert "max diff" in capsys.readouterr().out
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
