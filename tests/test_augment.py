"""Tests of training.augment: the AR pass transforms."""

import torch

from semarflow_core.model.warp import pixel_grid
from training import augment as A
from training.losses import ar_loss


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_affine_flow_transform_matches_analytic():
    b, h, w = 3, 64, 96
    cfg = A.ARConfig(rotate=0.05, rotate_between=0.02, translate=0.05, translate_between=0.01)
    prm = A.sample_params(b, h, w, cfg, _gen(1), "cpu")
    grid = pixel_grid(b, h, w, torch.device("cpu"), torch.float32)
    # linear flow F(p) = M p + c (exactly reproducible by bilinear interpolation)
    M = torch.tensor([[0.02, -0.01], [0.015, 0.03]])
    c = torch.tensor([3.0, -1.5])
    flow = torch.einsum("ij,bjhw->bihw", M, grid) + c.view(1, 2, 1, 1)
    valid = torch.ones(b, 1, h, w)
    new_flow, new_valid = A.transform_flow(flow, valid, prm.t1, prm.t2)
    p = A.apply_affine(prm.t1, grid)
    target = p + torch.einsum("ij,bjhw->bihw", M, p) + c.view(1, 2, 1, 1)
    expected = A.apply_affine(torch.linalg.inv(prm.t2), target) - grid
    m = new_valid.bool().expand_as(new_flow)
    assert m.float().mean() > 0.5
    assert torch.allclose(new_flow[m], expected[m], atol=1e-3)


def test_pure_zoom_scales_constant_flow_and_flip_negates_u():
    b, h, w = 2, 32, 64
    zoom = torch.tensor([1.25, 1.25])
    zero = torch.zeros(2)
    flip = torch.tensor([False, True])
    t = A._affine(zoom, zero, zero, zero, flip, h, w)
    flow = torch.zeros(b, 2, h, w)
    flow[:, 0], flow[:, 1] = 2.0, -1.0
    f, v = A.transform_flow(flow, torch.ones(b, 1, h, w), t, t)
    inner = v[:, 0].bool()
    assert torch.allclose(f[0, 0][inner[0]], torch.tensor(2.5))
    assert torch.allclose(f[0, 1][inner[0]], torch.tensor(-1.25))
    assert torch.allclose(f[1, 0][inner[1]], torch.tensor(-2.5))
    # points whose target leaves the frame are invalid
    assert not inner[0, :, -1].any()


def test_images_and_labels_follow_the_same_transform():
    b, h, w = 1, 32, 48
    labels = torch.zeros(b, h, w, dtype=torch.uint8)
    labels[:, 10:20, 10:30] = 13
    img = (labels.float() / 13.0).unsqueeze(1).repeat(1, 3, 1, 1)
    t = A._affine(torch.tensor([1.0]), torch.zeros(1), torch.tensor([5.0]), torch.tensor([2.0]),
                  torch.tensor([False]), h, w)
    li = A.transform_labels(labels, t)
    ii = A.transform_image(img, t)
    assert li.dtype == torch.uint8
    assert torch.equal(li[0, 8:18, 5:25], torch.full((10, 20), 13, dtype=torch.uint8))
    assert (li[0, :, -5:] == 255).all()  # came from outside the frame
    assert torch.allclose(ii[0, 0, 8:18, 5:25], torch.ones(10, 20))


def test_ar_transform_shapes_appearance_and_determinism():
    b, h, w = 2, 64, 128
    g = _gen(3)
    img1, img2 = torch.rand(b, 3, h, w, generator=g), torch.rand(b, 3, h, w, generator=g)
    sem = torch.randint(0, 19, (b, h, w), generator=g, dtype=torch.uint8)
    flow = torch.randn(b, 2, h, w, generator=g)
    valid = torch.ones(b, 1, h, w)
    out1 = A.ar_transform(img1, img2, sem, sem, flow, valid, A.ARConfig(), _gen(7))
    out2 = A.ar_transform(img1, img2, sem, sem, flow, valid, A.ARConfig(), _gen(7))
    for k in ("img1", "img2", "sem1", "flow", "valid"):
        assert torch.equal(out1[k], out2[k])
    assert out1["img1"].shape == img1.shape and out1["img1"].min() >= 0
    assert out1["img1"].max() <= 1
    assert out1["valid"].shape == (b, 1, h, w)
    assert 0.3 < out1["valid"].mean() < 1.0
    pred = out1["flow"].clone().requires_grad_(True)
    loss = ar_loss(pred, out1["flow"], out1["valid"])
    assert loss.item() == 0.0


def test_blur_and_brightness():
    img = torch.zeros(2, 3, 9, 9)
    img[:, :, 4, 4] = 1.0
    out = A._gaussian_blur(img, torch.tensor([1.0, 1.0]), torch.tensor([True, False]))
    assert out[0, 0, 4, 4] < 1.0 and abs(out[0, 0].sum().item() - 1.0) < 1e-5
    assert torch.equal(out[1], img[1])
