"""The SemARFlow network: layout of the released checkpoints, exact parameter counts, and
the computation checked operation by operation against an independent functional
re-statement of the released forward pass (reference correlation loop, mesh-grid warp)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from semarflow_core.errors import InputError
from semarflow_core.model import ModelConfig, build_model, correlation, flow_warp, one_hot_labels
from semarflow_core.model.upsampler import ConvexUpsampler

# names and shapes of every tensor of the released checkpoints (copied from the release)
LAYOUT = Path(__file__).parent / "data" / "official_checkpoint_layout.json"
EXPECTED_PARAMS = {"final": 2_646_164, "baseline": 2_513_412, "arflow": 2_236_660}
H, W = 64, 128

torch.set_num_threads(2)


def _layout() -> dict:
    return json.loads(LAYOUT.read_text())["variants"]


# ------------------------------------------------------------------ reference (release style)
def ref_correlation(x1: torch.Tensor, x2: torch.Tensor, r: int = 4) -> torch.Tensor:
    """The release's pure-PyTorch correlation: 81 shifted products, mean over channels."""
    _, _, h, w = x1.shape
    x2 = F.pad(x2, [r] * 4)
    out = []
    for i in range(2 * r + 1):
        for j in range(2 * r + 1):
            out.append((x1 * x2[:, :, i:i + h, j:j + w]).mean(1, keepdim=True))
    return torch.cat(out, 1)


def ref_warp(x: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    b, _, h, w = x.shape
    xs = torch.arange(w).repeat(b, h, 1).float()
    ys = torch.arange(h).repeat(b, w, 1).transpose(1, 2).float()
    gx = 2.0 * (xs + flow[:, 0]) / (w - 1) - 1.0
    gy = 2.0 * (ys + flow[:, 1]) / (h - 1) - 1.0
    return F.grid_sample(x, torch.stack((gx, gy), -1), mode="bilinear", padding_mode="border",
                         align_corners=True)


def _c(x, sd, name, stride=1, dil=1, relu=True):
    w = sd[name + ".weight"]
    k = w.shape[-1]
    y = F.conv2d(x, w, sd[name + ".bias"], stride, ((k - 1) * dil) // 2, dil)
    return F.leaky_relu(y, 0.1) if relu else y


def ref_forward(sd: dict, img1, img2, sem1=None, sem2=None, learned=True):
    """Forward flow, outputs finest first, computed straight from a state dict."""
    k = 0
    while f"feature_pyramid_extractor.sem_convs.{k}.0.0.weight" in sd:
        k += 1

    def enc(x, s):
        pyr = []
        for g in range(6):
            pre = f"feature_pyramid_extractor.convs.{g}"
            if k and g == k:
                x = torch.cat((x, s), 1)
            x = _c(_c(x, sd, pre + ".0.0", stride=2), sd, pre + ".1.0")
            if g < k:
                sp = f"feature_pyramid_extractor.sem_convs.{g}"
                s = _c(_c(s, sd, sp + ".0.0", stride=2), sd, sp + ".1.0")
                pyr.append(torch.cat((x, s), 1))
            else:
                pyr.append(x)
        return pyr[::-1]

    p1, p2 = enc(img1, sem1), enc(img2, sem2)
    b, _, h, w = p1[0].shape
    flow = torch.zeros(b, 2, h, w)
    flows = []
    for lvl in range(5):
        x1, x2 = p1[lvl], p2[lvl]
        if lvl > 0:
            flow = F.interpolate(flow * 2, scale_factor=2, mode="bilinear", align_corners=True)
            x2 = ref_warp(x2, flow)
        corr = F.leaky_relu(ref_correlation(x1, x2), 0.1)
        x = torch.cat((corr, _c(x1, sd, f"conv_1x1.{lvl}.0"), flow), 1)
        fe = "flow_estimators."
        a1 = _c(x, sd, fe + "conv1.0")
        a2 = _c(a1, sd, fe + "conv2.0")
        a3 = _c(torch.cat((a1, a2), 1), sd, fe + "conv3.0")
        a4 = _c(torch.cat((a2, a3), 1), sd, fe + "conv4.0")
        a5 = _c(torch.cat((a3, a4), 1), sd, fe + "conv5.0")
        flow = flow + _c(torch.cat((a4, a5), 1), sd, fe + "predict_flow.0", relu=False)
        c = torch.cat((a5, flow), 1)
        for i, d in enumerate((1, 2, 4, 8)):
            c = _c(c, sd, f"context_networks.convs.{i}.0", dil=d)
        feat = c
        for i, d in enumerate((16, 1)):
            c = _c(c, sd, f"context_networks.flow_head.{i}.0", dil=d)
        flow = flow + _c(c, sd, "context_networks.flow_head.2.0", relu=False)
        if learned:
            m = 0.25 * _c(_c(feat, sd, "output_flow_upsampler.convs.0.0"), sd,
                          "output_flow_upsampler.convs.1.0")
            n, _, hh, ww = flow.shape
            m = torch.softmax(m.view(n, 1, 9, 4, 4, hh, ww), dim=2)
            up = F.unfold(4 * flow, [3, 3], padding=1).view(n, 2, 9, 1, 1, hh, ww)
            up = (m * up).sum(2).permute(0, 1, 4, 2, 5, 3).reshape(n, 2, 4 * hh, 4 * ww)
        else:
            up = F.interpolate(flow * 4, scale_factor=4, mode="bilinear", align_corners=True)
        flows.append(up)
    return flows[::-1]


def _inputs(seed=0, b=1):
    g = torch.Generator().manual_seed(seed)
    img1 = torch.rand(b, 3, H, W, generator=g)
    img2 = torch.roll(img1, shifts=(1, 2), dims=(2, 3)) * 0.9 + 0.05
    lab = torch.randint(0, 19, (b, H, W), generator=g)
    lab[:, :4] = 255
    return img1, img2, one_hot_labels(lab), one_hot_labels(torch.roll(lab, 2, dims=2))


# ------------------------------------------------------------------ layout and counts
@pytest.mark.parametrize("name", ["final", "baseline", "arflow"])
def test_state_dict_matches_release_layout_exactly(name):
    layout = _layout()[name]
    model = build_model(ModelConfig.from_name(name))
    sd = model.state_dict()
    assert {k: list(v.shape) for k, v in sd.items()} == layout["tensors"]
    assert model.num_parameters() == layout["parameters"] == EXPECTED_PARAMS[name]
    # tensors generated from the layout load strictly, without renaming
    fake = {k: torch.randn(s) for k, s in layout["tensors"].items()}
    model.load_state_dict(fake, strict=True)
    assert torch.equal(model.state_dict()["conv_1x1.4.0.weight"], fake["conv_1x1.4.0.weight"])


def test_config_presets_and_round_trip():
    assert ModelConfig.final().uses_semantics and not ModelConfig.baseline().uses_semantics
    assert not ModelConfig.arflow().learned_upsampler
    for cfg in (ModelConfig.final(), ModelConfig(sem_enc_layers=2, learned_upsampler=False)):
        assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(InputError):
        ModelConfig(sem_enc_layers=5)
    with pytest.raises(InputError):
        ModelConfig.from_dict({"sem_enc_layers": 3, "bogus": 1})


@pytest.mark.parametrize("k", [1, 2, 4])
def test_other_encoder_depths_build_and_match_reference(k):
    cfg = ModelConfig(sem_enc_layers=k, learned_upsampler=True)
    model = build_model(cfg).eval()
    img1, img2, s1, s2 = _inputs(k)
    with torch.no_grad():
        out = model(img1, img2, s1, s2)["flows_fw"]
        ref = ref_forward(model.state_dict(), img1, img2, s1, s2)
    assert torch.allclose(out[0], ref[0], atol=1e-4)


# ------------------------------------------------------------------ building blocks
@pytest.mark.parametrize("shape", [(2, 7, 5, 9), (1, 32, 8, 40), (1, 3, 2, 3)])
def test_correlation_matches_direct_computation(shape):
    torch.manual_seed(0)
    x1 = torch.randn(shape, requires_grad=True)
    x2 = torch.randn(shape, requires_grad=True)
    out = correlation(x1, x2)
    ref = ref_correlation(x1, x2)
    assert out.shape == (shape[0], 81, shape[2], shape[3])
    assert torch.allclose(out, ref, atol=1e-5)
    # order: dy outer, dx inner; displacement (dy, dx) = (1, -2) is channel (1+4)*9 + (-2+4)
    _, _, h, w = shape
    y, x = min(1, h - 1), min(3, w - 1)
    if y + 1 < h and x - 2 >= 0:
        direct = (x1[:, :, y, x] * x2[:, :, y + 1, x - 2]).mean(1)
        assert torch.allclose(out[:, 5 * 9 + 2, y, x], direct, atol=1e-6)
    g = torch.randn_like(out)
    ga = torch.autograd.grad((out * g).sum(), (x1, x2))
    gr = torch.autograd.grad((ref * g).sum(), (x1, x2))
    for a, r in zip(ga, gr):
        assert torch.allclose(a, r, atol=1e-5)


def test_warp_by_integer_flow_shifts_image():
    torch.manual_seed(0)
    x = torch.randn(1, 3, 10, 12)
    flow = torch.zeros(1, 2, 10, 12)
    flow[:, 0], flow[:, 1] = 2.0, -1.0  # sample at (x + 2, y - 1)
    out = flow_warp(x, flow)
    assert torch.allclose(out[:, :, 1:, :-2], x[:, :, :-1, 2:], atol=1e-5)
    # border padding: samples beyond the right edge repeat the last column
    assert torch.allclose(out[:, :, 1:, -1], x[:, :, :-1, -1], atol=1e-5)
    assert torch.allclose(out, ref_warp(x, flow), atol=1e-5)


def test_convex_upsampler_reproduces_constant_flow():
    torch.manual_seed(0)
    up = ConvexUpsampler(96)
    flow = torch.empty(2, 2, 4, 6)
    flow[:, 0], flow[:, 1] = 1.25, -0.5
    out = up(flow, torch.randn(2, 96, 4, 6))
    assert out.shape == (2, 2, 16, 24)
    # interior pixels mix only constant values: exactly 4 x the coarse flow
    inner = out[:, :, 4:-4, 4:-4]
    assert torch.allclose(inner[:, 0], torch.full_like(inner[:, 0], 5.0), atol=1e-5)
    assert torch.allclose(inner[:, 1], torch.full_like(inner[:, 1], -2.0), atol=1e-5)


def test_one_hot_labels_ignore_is_all_zero():
    lab = torch.tensor([[[0, 18, 255], [3, 255, 7]]], dtype=torch.uint8)
    oh = one_hot_labels(lab)
    assert oh.shape == (1, 19, 2, 3) and oh.dtype == torch.float32
    assert oh[0, :, 0, 2].sum() == 0 and oh[0, :, 1, 1].sum() == 0
    assert oh[0, 18, 0, 1] == 1 and oh[0, 7, 1, 2] == 1 and oh.sum() == 4


# ------------------------------------------------------------------ whole network
@pytest.mark.parametrize("name", ["final", "arflow"])
def test_forward_matches_release_computation(name):
    cfg = ModelConfig.from_name(name)
    model = build_model(cfg).eval()
    img1, img2, s1, s2 = _inputs(1, b=2)
    with torch.no_grad():
        out = model(img1, img2, s1, s2, with_backward=True)
        ref = ref_forward(model.state_dict(), img1, img2, s1, s2, learned=cfg.learned_upsampler)
        ref_bw = ref_forward(model.state_dict(), img2, img1, s2, s1,
                             learned=cfg.learned_upsampler)
        fin = model(img1, img2, s1, s2, finest_only=True)["flows_fw"]
    assert [tuple(f.shape) for f in out["flows_fw"]] == [
        (2, 2, H // 2**i, W // 2**i) for i in range(5)]
    for a, r in zip(out["flows_fw"], ref):
        assert torch.allclose(a, r, atol=1e-4), (a - r).abs().max()
    for a, r in zip(out["flows_bw"], ref_bw):
        assert torch.allclose(a, r, atol=1e-4)
    assert len(fin) == 1 and torch.allclose(fin[0], out["flows_fw"][0], atol=1e-6)
    assert out["flows_fw"][0].abs().max() > 0  # not trivially zero


def test_training_backprop_through_all_levels_both_directions():
    model = build_model(ModelConfig.final()).train()
    img1, img2, s1, s2 = _inputs(2)
    out = model(img1, img2, s1, s2, with_backward=True)
    loss = sum(f.abs().mean() for f in out["flows_fw"] + out["flows_bw"])
    loss.backward()
    grads = {n: p.grad for n, p in model.named_parameters()}
    assert all(g is not None and torch.isfinite(g).all() for g in grads.values())
    assert grads["feature_pyramid_extractor.sem_convs.0.0.0.weight"].abs().sum() > 0
    assert grads["output_flow_upsampler.convs.1.0.weight"].abs().sum() > 0


def test_bad_inputs_raise_input_error():
    model = build_model(ModelConfig.final())
    img = torch.rand(1, 3, H, W)
    with pytest.raises(InputError, match="semantic"):
        model(img, img)
    with pytest.raises(InputError, match="multiple of 64"):
        model(torch.rand(1, 3, 60, 128), torch.rand(1, 3, 60, 128))
    baseline = build_model(ModelConfig.baseline()).eval()
    with torch.no_grad():
        assert baseline(img, img)["flows_fw"][0].shape == (1, 2, H, W)


def test_inference_fusion_keeps_keys_and_outputs():
    from semarflow_core.model.fusion import fuse_conv_leaky_relu, fused_op_available

    model = build_model(ModelConfig.final()).eval()
    fused = build_model(ModelConfig.final()).eval()
    fused.load_state_dict(model.state_dict())
    assert fused_op_available()  # oneDNN is part of the pinned CPU wheel
    n_convs = sum(isinstance(m, torch.nn.Conv2d) for m in model.modules())
    assert fuse_conv_leaky_relu(fused) == n_convs == 38  # every conv of the final variant
    assert list(fused.state_dict()) == list(model.state_dict())
    img1, img2, s1, s2 = _inputs(3)
    fused = fused.to(memory_format=torch.channels_last)
    cl = [t.contiguous(memory_format=torch.channels_last) for t in (img1, img2, s1, s2)]
    with torch.inference_mode():
        a = model(img1, img2, s1, s2)["flows_fw"]
        b = fused(*cl)["flows_fw"]
    for x, y in zip(a, b):
        assert torch.allclose(x, y, atol=1e-4)
    # with gradients the fused blocks fall back to the differentiable path
    out = fused(img1, img2, s1, s2)["flows_fw"][0]
    out.abs().mean().backward()
    assert getattr(fused.flow_estimators.conv1, "0").weight.grad is not None
