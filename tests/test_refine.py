"""Refinement of a flow at the image resolution (semarflow_core.refine: variational, and DIS
seeded with the flow and bounded) and the `refine` option of FlowEstimator, the commands
and the node parameter table."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from semarflow_core.checkpoint import save_checkpoint
from semarflow_core.errors import InputError
from semarflow_core.estimator import FlowEstimator
from semarflow_core.model import ModelConfig, build_model
from semarflow_core.refine import (
    DIS_BOUND_NETWORK_PX,
    REFINERS,
    bound_correction,
    dis_refine,
    refine_flows,
    variational_refine,
)


def _grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def _textured_pair(shift: tuple[float, float], h: int = 96, w: int = 160):
    """Smooth random texture and the same texture moved by `shift` (x, y) px."""
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.uniform(0, 255, (h + 40, w + 40, 3)).astype(np.float32),
                            (0, 0), 2.0)
    base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX)
    img1 = base[20:20 + h, 20:20 + w]
    dx, dy = shift
    # frame 2 at x + flow shows what frame 1 shows at x: frame2(x) = frame1(x - shift)
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    img2 = cv2.warpAffine(base, m, (w + 40, h + 40), flags=cv2.INTER_CUBIC)[20:20 + h, 20:20 + w]
    return img1.astype(np.uint8), img2.astype(np.uint8)


def test_variational_refinement_moves_a_coarse_flow_towards_the_true_one():
    shift = (1.6, -0.7)
    img1, img2 = _textured_pair(shift)
    coarse = np.zeros((*img1.shape[:2], 2), np.float32)
    coarse[..., 0], coarse[..., 1] = 1.3, -0.7  # 0.3 px off
    before = coarse.copy()
    refined = variational_refine(img1, img2, coarse)
    assert np.array_equal(coarse, before)  # the input flow is not refined in place
    inner = (slice(10, -10), slice(10, -10))
    err_before = np.linalg.norm(coarse[inner] - shift, axis=-1).mean()
    err_after = np.linalg.norm(refined[inner] - shift, axis=-1).mean()
    assert refined.shape == coarse.shape and refined.dtype == np.float32
    # OpenCV's default weights move a uniform offset slowly (about 12 % here): a no-op
    # or a step the wrong way fails
    assert err_after < 0.95 * err_before, (err_before, err_after)
    same, no_backward = refine_flows("none", img1, img2, coarse)
    assert same is coarse and no_backward is None


def test_unknown_refiner_is_an_input_error():
    assert REFINERS == ("none", "variational", "dis")
    img = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(InputError, match="refine must be one of none, variational, dis"):
        refine_flows("bilateral", img, img, np.zeros((8, 8, 2), np.float32))


def _plain_and_refined(tmp_path, refine: str):
    """(img1, img2, unrefined result, refined result) of a random network at 64 x 128 on a
    70 x 140 textured pair moved by 2 px; forward and backward flow."""
    torch.manual_seed(0)
    path = tmp_path / "m.pt"
    cfg = ModelConfig.final()
    save_checkpoint(path, cfg, build_model(cfg).state_dict(), {})
    img1, img2 = _textured_pair((2.0, 0.0), h=70, w=140)
    labels = np.zeros(img1.shape[:2], np.uint8)
    plain = FlowEstimator(path, device="cpu", input_size=(64, 128), engine="torch")
    refined = FlowEstimator(path, device="cpu", input_size=(64, 128), engine="torch",
                            refine=refine)
    assert refined.refine == refine and f"{refine} refinement" in refined.describe()
    return (img1, img2, plain.estimate(img1, img2, labels, labels, backward=True),
            refined.estimate(img1, img2, labels, labels, backward=True))


def test_estimator_refines_forward_and_backward_flow(tmp_path):
    img1, img2, a, b = _plain_and_refined(tmp_path, "variational")
    np.testing.assert_allclose(b.forward, variational_refine(img1, img2, a.forward), atol=1e-5)
    np.testing.assert_allclose(b.backward, variational_refine(img2, img1, a.backward), atol=1e-5)
    # an untrained network is far off; the refinement pulls it towards the true 2 px
    inner = (slice(10, -10), slice(10, -10))
    assert (np.abs(b.forward[inner][..., 0] - 2.0).mean()
            < np.abs(a.forward[inner][..., 0] - 2.0).mean())
    with pytest.raises(InputError, match="refine must be one of"):
        FlowEstimator(None, device="cpu", input_size=(64, 128), refine="median")


def test_bound_correction_shortens_only_the_changes_beyond_the_bound():
    start = np.zeros((1, 3, 2), np.float32)
    corrected = np.float32([[[3.0, 4.0], [0.6, -0.8], [0.0, 0.0]]])  # lengths 5, 1, 0
    out = bound_correction(start + 1.0, corrected + 1.0, 2.0)
    np.testing.assert_allclose(out - 1.0, [[[1.2, 1.6], [0.6, -0.8], [0.0, 0.0]]], atol=1e-6)


def test_dis_refinement_fixes_small_errors_and_keeps_its_bound():
    shift = (6.0, -2.0)
    img1, img2 = _textured_pair(shift, h=120, w=200)
    inner = (slice(16, -16), slice(16, -16))
    near = np.zeros((*img1.shape[:2], 2), np.float32)
    near[..., 0], near[..., 1] = 5.0, -1.2  # 1.3 px off: within a 2 px bound
    before = near.copy()
    fixed = dis_refine(img1, img2, near, bound_px=2.0)
    assert np.array_equal(near, before) and fixed.dtype == np.float32
    err = np.linalg.norm(fixed[inner] - shift, axis=-1).mean()
    assert err < 0.25, err  # DIS finds the sub-pixel shift; the variational pass alone
    assert np.linalg.norm(variational_refine(img1, img2, near)[inner] - shift,
                          axis=-1).mean() > 4 * err  # moves it by a fraction
    # from 6.3 px off, DIS alone would get there; bounded to 1 px it may not go further
    # than 1 px (plus the slow variational step)
    zero = np.zeros_like(near)
    free = dis_refine(img1, img2, zero, bound_px=100.0)
    assert np.linalg.norm(free[inner] - shift, axis=-1).mean() < 0.5
    held = dis_refine(img1, img2, zero, bound_px=1.0)
    moved = np.linalg.norm(held[inner], axis=-1)
    assert moved.max() < 1.5 and moved.mean() > 0.9, (moved.max(), moved.mean())


def test_estimator_dis_refinement_bounds_in_network_pixels(tmp_path):
    img1, img2, a, b = _plain_and_refined(tmp_path, "dis")
    bound = DIS_BOUND_NETWORK_PX * max(70 / 64, 140 / 128)  # image px per network px
    np.testing.assert_allclose(b.forward, dis_refine(img1, img2, a.forward, bound), atol=1e-4)
    np.testing.assert_allclose(b.backward, dis_refine(img2, img1, a.backward, bound),
                               atol=1e-4)
    assert not np.allclose(b.forward, dis_refine(img1, img2, a.forward, DIS_BOUND_NETWORK_PX),
                           atol=1e-3)  # the bound is scaled, not the network's 2 px as such


def test_dis_refinement_starts_from_the_given_flow():
    # a 30 px motion of a fine texture is beyond DIS's own coarse-to-fine search here (it
    # finds about 2 px from zero flow); from a start 1 px off it finds it, so a refiner
    # that dropped the network's flow would fail this
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.random((160, 320)).astype(np.float32), (0, 0), 2.0)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    img1 = np.repeat(tex[..., None], 3, axis=2)
    img2 = np.roll(img1, 30, axis=1)  # frame2(x + 30) = frame1(x)
    inner = (slice(20, -20), slice(60, -60))
    start = np.zeros((160, 320, 2), np.float32)
    start[..., 0] = 29.0
    out = dis_refine(img1, img2, start, bound_px=2.0)
    assert np.abs(out[inner][..., 0] - 30.0).mean() < 0.25
    assert np.abs(out[inner][..., 1]).mean() < 0.25
    own = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(
        _grey(img1), _grey(img2), None)
    assert np.abs(own[inner][..., 0] - 30.0).mean() > 5  # the start is what finds it


def test_dis_refinement_of_frames_too_small_for_dis_is_the_variational_pass():
    rng = np.random.default_rng(0)
    img1 = rng.integers(0, 256, (8, 10, 3), dtype=np.uint8)
    img2 = np.roll(img1, 1, axis=1)
    flow = rng.normal(size=(8, 10, 2)).astype(np.float32)
    np.testing.assert_allclose(dis_refine(img1, img2, flow), variational_refine(img1, img2, flow))
