"""Tests of training.losses: warping, occlusion, photometric distances, smoothness."""

import pytest
import torch

from training import losses as L


def _texture(b=1, h=48, w=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(b, 3, h // 4, w // 4, generator=g)
    return torch.nn.functional.interpolate(img, size=(h, w), mode="bilinear", align_corners=False)


def test_warp_integer_shift_and_zero_photometric_loss():
    img2 = _texture(2, 48, 64)
    # frame 1 is frame 2 shifted: img1(x) = img2(x + 3, y - 2)
    img1 = torch.roll(img2, shifts=(2, -3), dims=(2, 3))
    flow = torch.zeros(2, 2, 48, 64)
    flow[:, 0], flow[:, 1] = 3.0, -2.0
    warped = L.warp(img2, flow)
    inner = (slice(None), slice(None), slice(4, -4), slice(4, -4))
    assert torch.allclose(warped[inner], img1[inner], atol=1e-5)
    visible = torch.zeros(2, 1, 48, 64)
    visible[inner[0], :, 4:-4, 4:-4] = 1
    for w in (L.PhotometricWeights(1, 0, 0), L.PhotometricWeights(0, 1, 0),
              L.PhotometricWeights(0, 0, 1)):
        loss = L.masked_photometric(img1, warped, visible, w)
        assert loss.item() < 1e-4
    wrong = L.masked_photometric(img1, img2, visible, L.PhotometricWeights(0.15, 0.85, 1))
    assert wrong.item() > 0.05


def test_census_invariant_to_brightness_shift():
    a = _texture(1, 32, 48, seed=1) * 0.6
    b = _texture(1, 32, 48, seed=2) * 0.6
    d1 = L.census_distance(a, b)
    d2 = L.census_distance(a + 0.3, b)
    d0 = L.census_distance(a, a + 0.3)
    assert torch.allclose(d1, d2, atol=1e-4)
    assert d0.abs().max().item() < 1e-4
    assert d1.mean().item() > 0.05
    assert (d1[..., 0, :] == 0).all() and (d1[..., :, -1] == 0).all()


def test_ssim_identical_zero_and_range():
    a, b = _texture(1, 32, 48, 3), _texture(1, 32, 48, 4)
    assert L.ssim_distance(a, a).max().item() < 1e-5
    d = L.ssim_distance(a, b)
    assert d.shape == a.shape and d.min() >= 0 and d.max() <= 1 and d.mean() > 0.01


def test_occlusion_fb_marks_square_covered_pixels():
    h, w = 40, 60
    # background static; a 10x10 square at x=20..29, y=15..24 moves right by 8 px.
    f12 = torch.zeros(1, 2, h, w)
    f12[:, 0, 15:25, 20:30] = 8.0
    # backward flow: square now at x=28..37 moves back by -8; the uncovered region
    # 20..27 in frame 2 is background (0); frame-1 background at x 30..37 is covered.
    f21 = torch.zeros(1, 2, h, w)
    f21[:, 0, 15:25, 28:38] = -8.0
    occ = L.occlusion_fb(f12, f21)[0, 0].bool()
    expected = torch.zeros(h, w, dtype=torch.bool)
    expected[15:25, 30:38] = True
    assert torch.equal(occ, expected)
    # range map: frame-1 pixels with no frame-2 pixel landing on them are occluded
    occ_r = L.occlusion_range(f21)[0, 0].bool()
    assert torch.equal(occ_r, expected)


def test_range_map_counts_identity():
    f = torch.zeros(1, 2, 8, 10)
    assert torch.allclose(L.range_map(f), torch.ones(1, 1, 8, 10))
    f[:, 0] = 0.5
    r = L.range_map(f)
    assert torch.allclose(r[..., 1:], torch.ones_like(r[..., 1:]))
    assert torch.allclose(r[..., 0], torch.full_like(r[..., 0], 0.5))


def test_photometric_loss_levels_backward_and_smoothness():
    img1 = _texture(1, 64, 128, 5)
    img2 = _texture(1, 64, 128, 6)
    fw = [torch.zeros(1, 2, 64 // 2**k, 128 // 2**k, requires_grad=True) for k in range(5)]
    bw = [torch.zeros(1, 2, 64 // 2**k, 128 // 2**k, requires_grad=True) for k in range(5)]
    cfg = L.PhotometricConfig(weights=L.PhotometricWeights(0.15, 0.85, 0.0))
    loss, parts = L.photometric_loss(img1, img2, fw, bw, cfg, occlusion="fb")
    loss.backward()
    assert loss.item() > 0 and parts["visible1"].shape == (1, 1, 64, 128)
    assert fw[0].grad.abs().sum() > 0 and bw[0].grad.abs().sum() > 0
    assert fw[4].grad is None or fw[4].grad.abs().sum() == 0  # level weight 0
    # level weights scale linearly
    cfg2 = L.PhotometricConfig(level_weights=(2, 2, 2, 2, 0),
                               weights=L.PhotometricWeights(0.15, 0.85, 0.0))
    loss2, _ = L.photometric_loss(img1, img2, fw, bw, cfg2, occlusion="range")
    assert torch.allclose(loss2, 2 * loss, rtol=1e-5)
    # smoothness: zero for a linear (affine) flow, positive for a noisy one
    ys, xs = torch.meshgrid(torch.arange(64.0), torch.arange(128.0), indexing="ij")
    lin = torch.stack((0.1 * xs, 0.05 * ys))[None]
    assert L.smoothness_2nd(lin, img1).abs().item() < 1e-6
    assert L.smoothness_2nd(torch.randn(1, 2, 64, 128), img1).item() > 0.1
    cfg3 = L.PhotometricConfig(smooth_weight=75.0)
    noisy = [torch.randn(1, 2, 64 // 2**k, 128 // 2**k) for k in range(5)]
    _l_sm, p_sm = L.photometric_loss(img1, img2, noisy, noisy, cfg3)
    assert p_sm["smooth"].item() > 0


def test_masked_flow_l1():
    a = torch.zeros(1, 2, 4, 4)
    b = torch.ones(1, 2, 4, 4)
    m = torch.zeros(1, 1, 4, 4)
    m[..., :2, :] = 1
    b[..., 2:, :] = 100
    assert abs(L.masked_flow_l1(a, b, m).item() - 2.0) < 1e-5


def _cfg(**over):
    cfg = {"loss": {"stage1": 10, "occlusion_before": "range", "occlusion_after": "fb",
                    "photometric": {"weight": 1.0, "start": 0, "stop": None},
                    "supervised": {"weight": 0.0, "start": 0, "stop": None},
                    "distill": {"weight": 0.0, "start": 0, "stop": None}},
           "ar": {"enabled": True, "start": 10, "weight": 0.02},
           "sem_aug": {"enabled": True, "start": 30, "weight": 0.02}}
    for key, value in over.items():
        section, name = key.split("__")
        cfg[section][name] = value
    return cfg


def test_total_loss_is_the_papers_weighted_sum():
    """l = l_ph + 0.02 (l_ar + l_aug) with the paper's weights; a missing term adds 0."""
    w = L.LossWeights.from_config(_cfg())
    assert w == L.LossWeights(photometric=1.0, supervised=0.0, ar=0.02, aug=0.02)
    terms = {"photometric": torch.tensor(0.5), "ar": torch.tensor(2.0),
             "aug": torch.tensor(3.0)}
    zero = torch.zeros(())
    assert L.total_loss(terms, w, zero).item() == pytest.approx(0.5 + 0.02 * (2.0 + 3.0))
    assert L.total_loss({"photometric": torch.tensor(0.5)}, w, zero).item() == 0.5
    assert L.total_loss({}, w, zero).item() == 0.0
    sup = L.LossWeights(photometric=0.0, supervised=2.0)
    assert L.total_loss({"supervised": torch.tensor(1.5)}, sup, zero).item() == 3.0
    dist = L.LossWeights(photometric=0.0, distill=0.5)
    assert L.total_loss({"distill": torch.tensor(3.0)}, dist, zero).item() == 1.5
    with pytest.raises(ValueError, match="unknown loss terms"):
        L.total_loss({"smoothness": torch.tensor(1.0)}, w, zero)


def test_terms_at_follows_the_schedule():
    cfg = _cfg()
    first = L.terms_at(cfg, 0)
    assert (first.photometric, first.ar, first.aug, first.supervised) == (True, False, False,
                                                                          False)
    assert first.occlusion == "range" and first.stage == 0 and first.needs_backward
    mid = L.terms_at(cfg, 10)
    assert mid.stage1 and mid.ar and not mid.aug and mid.occlusion == "fb" and mid.stage == 1
    late = L.terms_at(cfg, 30)
    assert late.aug and late.stage == 2
    sup_then_unsup = _cfg(loss__supervised={"weight": 1.0, "start": 0, "stop": 5},
                          loss__photometric={"weight": 1.0, "start": 5, "stop": None},
                          ar__enabled=False, sem_aug__enabled=False)
    early, after = L.terms_at(sup_then_unsup, 4), L.terms_at(sup_then_unsup, 5)
    assert early.supervised and not early.photometric and not early.needs_backward
    assert after.photometric and not after.supervised


def test_occlusion_fb_is_the_boundaries_test():
    """The training mask and the node's torch mask are one computation (bit-identical)."""
    from semarflow_core.boundaries import occlusion_from_fb

    g = torch.Generator().manual_seed(4)
    f12 = torch.tensor([2.5, -1.0]).view(1, 2, 1, 1) + torch.randn(2, 2, 24, 40, generator=g)
    f21 = torch.tensor([-2.5, 1.0]).view(1, 2, 1, 1) + torch.randn(2, 2, 24, 40, generator=g)
    occ = L.occlusion_fb(f12, f21)
    assert occ.shape == (2, 1, 24, 40) and occ.dtype == torch.float32
    assert 0.05 < occ.mean() < 0.95
    assert torch.equal(occ[:, 0].bool(), occlusion_from_fb(f12, f21))
