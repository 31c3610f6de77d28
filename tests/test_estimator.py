"""FlowEstimator: resizing and rescaling, exactness at network size, label handling,
precision/device options and input validation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from semarflow_core import estimator as est_mod
from semarflow_core.checkpoint import save_checkpoint
from semarflow_core.errors import CheckpointError, InputError
from semarflow_core.estimator import FlowEstimator
from semarflow_core.model import ModelConfig, build_model, one_hot_labels

NET = (64, 128)


@pytest.fixture(scope="module")
def ckpt_path(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "m.pt"
    cfg = ModelConfig.final()
    save_checkpoint(path, cfg, build_model(cfg).state_dict(), {})
    return path


def _frames(h, w, seed=0):
    rng = np.random.default_rng(seed)
    img1 = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    img2 = np.roll(img1, 2, axis=1)
    lab1 = rng.integers(0, 19, (h, w)).astype(np.uint8)
    lab1[:3] = 255
    return img1, img2, lab1, np.roll(lab1, 2, axis=1)


class _StubModel(torch.nn.Module):
    """Returns a fixed flow at network size and records its inputs."""

    def __init__(self, flow: torch.Tensor) -> None:
        super().__init__()
        self.flow = flow
        self.seen = None

    def forward(self, img1, img2, sem1=None, sem2=None, with_backward=False, finest_only=False):
        self.seen = (img1, img2, sem1, sem2)
        out = {"flows_fw": [self.flow.clone()]}
        if with_backward:
            out["flows_bw"] = [-self.flow.clone()]
        return out


def test_missing_default_checkpoint_says_so(monkeypatch, tmp_path):
    monkeypatch.setattr(est_mod, "DEFAULT_CHECKPOINT", tmp_path / "semarflow_synth.pt")
    with pytest.raises(CheckpointError, match=r"default checkpoint .* is not installed"):
        FlowEstimator(input_size=NET)


def test_at_network_size_output_is_network_output_0(ckpt_path):
    est = FlowEstimator(ckpt_path, device="cpu", input_size=NET, engine="torch",
                        precision="fp32")
    assert est.uses_semantics and est.device == "cpu" and est.precision == "fp32"
    img1, img2, lab1, lab2 = _frames(*NET)
    res = est.estimate(img1, img2, lab1, lab2, backward=True)
    model = build_model(ModelConfig.final()).eval()
    model.load_state_dict(est.model.state_dict())
    t = [torch.from_numpy(i).permute(2, 0, 1)[None].float() / 255 for i in (img1, img2)]
    s = [one_hot_labels(torch.from_numpy(lab)[None]) for lab in (lab1, lab2)]
    with torch.no_grad():
        out = model(t[0], t[1], s[0], s[1], with_backward=True)
    fw = out["flows_fw"][0][0].permute(1, 2, 0).numpy()
    bw = out["flows_bw"][0][0].permute(1, 2, 0).numpy()
    assert res.forward.shape == (*NET, 2) and res.forward.dtype == np.float32
    np.testing.assert_allclose(res.forward, fw, atol=1e-4)
    np.testing.assert_allclose(res.backward, bw, atol=1e-4)
    assert est.estimate(img1, img2, lab1, lab2).backward is None


def test_flow_is_resized_and_rescaled_to_input_pixels(ckpt_path):
    est = FlowEstimator(ckpt_path, device="cpu", input_size=NET, engine="torch",
                        precision="fp32")
    h, w = NET
    ramp = torch.zeros(1, 2, h, w)
    ramp[0, 0] = torch.arange(w, dtype=torch.float32).view(1, w) * 0.1  # u grows with x
    ramp[0, 1] = 1.5                                                     # constant v
    est.model = _StubModel(ramp)
    H, W = 96, 320
    img1, img2, lab1, lab2 = _frames(H, W)
    res = est.estimate(img1, img2, lab1, lab2, backward=True)
    assert res.forward.shape == (H, W, 2)
    # v: constant 1.5 network px = 1.5 * H / h input px
    np.testing.assert_allclose(res.forward[..., 1], 1.5 * H / h, rtol=1e-5)
    # u at input column X samples network column X (w-1)/(W-1) (align_corners) and scales W/w
    xs = np.arange(W) * (w - 1) / (W - 1)
    np.testing.assert_allclose(res.forward[5, :, 0], 0.1 * xs * W / w, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(res.backward, -res.forward, atol=1e-6)
    # images bilinear (OpenCV), labels nearest, one-hot after resizing
    img_t, _, sem1, _ = est.model.seen
    want = cv2.resize(img1, (w, h), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_allclose(img_t[0].permute(1, 2, 0).numpy() * 255, want, atol=1e-3)
    lab_small = cv2.resize(lab1, (w, h), interpolation=cv2.INTER_NEAREST)
    assert torch.equal(sem1, one_hot_labels(torch.from_numpy(lab_small)[None]))
    assert set(torch.unique(sem1).tolist()) <= {0.0, 1.0}


def test_labelid_format_maps_to_trainids(ckpt_path):
    est = FlowEstimator(ckpt_path, device="cpu", input_size=NET, label_format="labelid",
                        engine="torch")
    est.model = _StubModel(torch.zeros(1, 2, *NET))
    img1, img2, _, _ = _frames(*NET)
    lab = np.full(NET, 26, np.uint8)  # labelId 26 = car = trainId 13
    lab[0, 0] = 0                     # labelId 0 (unlabeled) -> ignore
    est.estimate(img1, img2, lab, lab)
    sem1 = est.model.seen[2]
    assert sem1[0, 13, 1, 1] == 1 and sem1[0, :, 0, 0].sum() == 0


def test_bf16_runs_and_stays_close(ckpt_path):
    img1, img2, lab1, lab2 = _frames(*NET)
    ref = FlowEstimator(ckpt_path, device="cpu", input_size=NET, engine="torch",
                        precision="fp32").estimate(img1, img2, lab1, lab2)
    est = FlowEstimator(ckpt_path, device="cpu", precision="bf16", input_size=NET,
                        engine="torch")
    res = est.estimate(img1, img2, lab1, lab2)
    assert res.forward.dtype == np.float32 and np.isfinite(res.forward).all()
    epe = np.linalg.norm(res.forward - ref.forward, axis=-1).mean()
    scale = np.linalg.norm(ref.forward, axis=-1).mean()
    assert epe < 0.1 * scale + 0.05


@pytest.mark.parametrize("kwargs, match", [
    ({"precision": "fp16", "device": "cpu"}, "fp16 needs a CUDA"),
    ({"precision": "int8"}, "precision"),
    ({"engine": "tensorrt"}, "engine"),
    ({"engine": "onnxruntime", "precision": "bf16"}, "fp32 only"),
    ({"engine": "openvino", "precision": "fp16"}, "fp16 needs a CUDA"),
    ({"threads": 0}, "threads"),
    ({"device": "tpu"}, "device"),
    ({"input_size": (100, 128)}, "multiples of 64"),
    ({"label_format": "rgb"}, "label_format"),
])
def test_bad_options(ckpt_path, kwargs, match):
    with pytest.raises(InputError, match=match):
        FlowEstimator(ckpt_path, **{"input_size": NET, **kwargs})


def test_cuda_unavailable_is_a_clear_error(ckpt_path):
    if torch.cuda.is_available():
        assert FlowEstimator(ckpt_path, device="cuda", input_size=NET).device == "cuda"
    else:
        with pytest.raises(InputError, match="CUDA is not available"):
            FlowEstimator(ckpt_path, device="cuda", input_size=NET)


def test_bad_inputs(ckpt_path):
    est = FlowEstimator(ckpt_path, device="cpu", input_size=NET, engine="torch")
    img1, img2, lab1, lab2 = _frames(70, 140)
    bad = [
        ((img1.astype(np.float32), img2, lab1, lab2), "uint8"),
        ((img1[..., :2], img2, lab1, lab2), "H x W x 3"),
        ((img1, img2[:-1], lab1, lab2[:-1]), "differ in size"),
        ((img1, img2, None, None), "needs labels1"),
        ((img1, img2, lab1[:-1], lab2), "label map of the image size"),
        ((img1, img2, lab1.astype(np.float32), lab2), "uint8 or uint16"),
        ((img1, img2, np.full_like(lab1, 40), lab2), "outside"),
        (("x", img2, lab1, lab2), "numpy array"),
    ]
    for args, match in bad:
        with pytest.raises(InputError, match=match):
            est.estimate(*args)
    assert issubclass(InputError, ValueError)
    # uint16 and H x W x 1 label maps are accepted
    est.estimate(img1, img2, lab1.astype(np.uint16), lab2[..., None])


def test_model_without_semantics_ignores_labels(tmp_path):
    cfg = ModelConfig.arflow()
    save_checkpoint(tmp_path / "a.pt", cfg, build_model(cfg).state_dict(), {})
    est = FlowEstimator(tmp_path / "a.pt", device="cpu", input_size=NET, engine="torch")
    img1, img2, _, _ = _frames(80, 100)
    assert not est.uses_semantics
    assert est.estimate(img1, img2).forward.shape == (80, 100, 2)


def test_input_size_defaults_to_the_checkpoints_recommendation(ckpt_path, tmp_path):
    from semarflow_core.checkpoint import load_checkpoint

    def est(path, **kw):  # the choice of size is the estimator's, whatever the engine
        return FlowEstimator(path, device="cpu", engine="torch", **kw)

    assert est(ckpt_path).input_size == (256, 832)  # no metadata
    ck = load_checkpoint(ckpt_path)
    for meta, want in (({"input_size": [128, 384]}, (128, 384)),
                       ({"input_size": [100, 384]}, (256, 832)),  # invalid: ignored
                       ({"input_size": "big"}, (256, 832))):
        path = tmp_path / "m.pt"
        save_checkpoint(path, ck.config, ck.state_dict, meta)
        assert est(path).input_size == want
        assert est(path, input_size=(64, 128)).input_size == (64, 128)
