"""This code with each release switch at the release's value against numbers computed by the
release's own code (tests/data/release_fixtures/, made by
experiments/release_fixtures/make_fixtures.py from a checkout of
duke-vision/semantic-unsup-flow-release): loss terms on fixed pyramids, occlusion masks,
the affine draws' distribution and warps, the semantic-augmentation pass with a fixed cache,
object finding, the optimiser across the stage switch, the learning-rate schedules and the
evaluation, and a held-out set. Tolerances are float32 round-off. The configs, docs and
`--dry-run` are checked in test_release_switches.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from semarflow_core.flow_resize import resize_flow
from semarflow_core.metrics import aggregate, evaluate_pair, resize_flow_half_pixel
from training.affine_release import _to_pixels, sample_normalised
from training.augment import (
    ARConfig,
    _rotation_between,
    ar_transform,
    loader_jitter,
    sample_params,
    transform_flow,
    transform_labels_onehot,
)
from training.config import load_config
from training.losses import (
    PhotometricConfig,
    PhotometricWeights,
    ar_loss,
    level_visibility,
    photometric_loss,
)
from training.optimizer import build_adam, resets_at
from training.schedule import lr_at
from training.semantic_aug import (
    Cutout,
    OccluderCache,
    PassSample,
    SemAugConfig,
    find_pole,
    find_vehicles,
    finish_sample,
    make_entry,
    paste_slot,
    semantic_augment,
    sky_prior,
)

REPO = Path(__file__).resolve().parent.parent
FIXTURES = REPO / "tests" / "data" / "release_fixtures"
RTOL, ATOL = 2e-5, 1e-6  # float32 round-off of sums over a few thousand elements


def fixture(name: str) -> dict[str, np.ndarray]:
    with np.load(FIXTURES / f"{name}.npz") as f:
        return {k: f[k] for k in f.files}


def release_ar_config() -> ARConfig:
    cfg = load_config(REPO / "training" / "configs" / "kitti_final.yaml")
    return ARConfig.from_dict({k: v for k, v in cfg["ar"].items()
                               if k not in ("enabled", "start", "weight")})


# ------------------------------------------------------------------ photometric, occlusion
PHOTO = {  # the release's three configs of the fixture (make_fixtures.PHOTO_CONFIGS)
    "before": (PhotometricWeights(0.15, 0.85, 0.0), "range", 0.0),
    "after": (PhotometricWeights(0.0, 0.0, 1.0), "fb", 0.0),
    "smooth": (PhotometricWeights(0.15, 0.85, 0.0), "range", 75.0),
}


def _pyramid(fx: dict[str, np.ndarray]):
    img1 = torch.from_numpy(fx["img1"]).float() / 255.0
    img2 = torch.from_numpy(fx["img2"]).float() / 255.0
    fw = [torch.from_numpy(fx[f"fw{i}"]).float() for i in range(5)]
    bw = [torch.from_numpy(fx[f"bw{i}"]).float() for i in range(5)]
    return img1, img2, fw, bw


def _release_photo_config(name: str) -> PhotometricConfig:
    weights, _, smooth = PHOTO[name]
    return PhotometricConfig(level_weights=(1.0, 1.0, 1.0, 1.0, 0.0), smooth_weight=smooth,
                             weights=weights, occlusion_levels="finest_downsampled",
                             masking="images")


def _check_photometric(fx: dict[str, np.ndarray], name: str) -> None:
    img1, img2, fw, bw = _pyramid(fx)
    loss, parts = photometric_loss(img1, img2, fw, bw, _release_photo_config(name),
                                   occlusion=PHOTO[name][1])
    assert float(parts["photo"]) == pytest.approx(float(fx[f"{name}_ph"]), rel=RTOL, abs=ATOL)
    assert float(parts["smooth"]) == pytest.approx(float(fx[f"{name}_sm"]), rel=RTOL, abs=ATOL)
    assert float(loss) == pytest.approx(float(fx[f"{name}_total"]), rel=RTOL, abs=ATOL)


@pytest.mark.parametrize("name", sorted(PHOTO))
def test_photometric_and_smoothness_match_the_release(name: str) -> None:
    fx = fixture("photometric")
    _check_photometric(fx, name)
    # this code's masking is a different number on the same pyramid (the switch matters)
    img1, img2, fw, bw = _pyramid(fx)
    ours = PhotometricConfig(level_weights=(1.0, 1.0, 1.0, 1.0, 0.0),
                             smooth_weight=PHOTO[name][2], weights=PHOTO[name][0])
    loss, _ = photometric_loss(img1, img2, fw, bw, ours, occlusion=PHOTO[name][1])
    assert abs(float(loss) - float(fx[f"{name}_total"])) > 1e-4 * float(fx[f"{name}_total"])


@pytest.mark.parametrize("name", ["before", "after"])
def test_occlusion_masks_match_the_release_at_every_level(name: str) -> None:
    fx = fixture("photometric")
    _, _, fw, bw = _pyramid(fx)
    cfg = _release_photo_config(name)
    finest = None
    for lvl in range(4):
        v1, v2 = level_visibility(fw[lvl], bw[lvl], PHOTO[name][1], lvl, cfg, finest)
        finest = finest or (v1, v2)
        np.testing.assert_array_equal(v1.numpy().astype(np.uint8), fx[f"{name}_vis1_{lvl}"])
        np.testing.assert_array_equal(v2.numpy().astype(np.uint8), fx[f"{name}_vis2_{lvl}"])
    assert 0 < fx[f"{name}_vis1_0"].mean() < 1  # both visible and occluded pixels


def test_ar_loss_matches_the_release_and_this_codes_form_is_twice_it() -> None:
    fx = fixture("photometric")
    pred, target, noc = (torch.from_numpy(fx[k]) for k in ("ar_pred", "ar_target", "ar_noc"))
    assert float(ar_loss(pred, target, noc, "mean")) == pytest.approx(
        float(fx["ar_loss"]), rel=RTOL)
    assert float(ar_loss(pred, target, noc, "sum")) == pytest.approx(
        2 * float(fx["ar_loss"]), rel=1e-4)


# ---------------------------------------------------------------------------- AR pass
def _thetas(t: torch.Tensor, h: int, w: int) -> np.ndarray:
    """Output->source pixel matrices back to the release's normalised 2 x 3 parameters."""
    n = torch.tensor([[2.0 / (w - 1), 0.0, -1.0], [0.0, 2.0 / (h - 1), -1.0], [0, 0, 1.0]],
                     dtype=torch.float64)
    theta = n @ torch.linalg.inv(t.double()) @ torch.linalg.inv(n)
    return theta[:, :2, :].reshape(-1, 6).numpy()


def _cdf_gap(samples: np.ndarray, release_q: np.ndarray, q: np.ndarray) -> float:
    """Largest |our empirical CDF at the release's quantiles - the quantile level|."""
    return max(float(np.abs((samples[:, j][:, None] <= release_q[:, j][None]).mean(0) - q).max())
               for j in range(samples.shape[1]))


def test_affine_draws_follow_the_release_distribution() -> None:
    fx = fixture("ar_transform")
    h, w = (int(v) for v in fx["draw_size"])
    cfg = release_ar_config()
    gen = torch.Generator().manual_seed(7)
    t1, t2 = sample_normalised(20000, h, w, cfg, gen, "cpu", _rotation_between)
    # two samples of 20000: a KS distance above 0.025 has p < 1e-4 for equal distributions
    assert _cdf_gap(_thetas(t1, h, w), fx["theta1_q"], fx["quantiles"]) < 0.025
    assert _cdf_gap(_thetas(t2, h, w), fx["theta2_q"], fx["quantiles"]) < 0.025
    # the test can tell: this code's pixel-space draws, or a uniform between-frame
    # rotation, are other distributions
    px = sample_params(20000, h, w, ARConfig(), torch.Generator().manual_seed(7), "cpu")
    assert _cdf_gap(_thetas(px.t1, h, w), fx["theta1_q"], fx["quantiles"]) > 0.1
    cfg.rotate_between_draw = "uniform"
    _, u2 = sample_normalised(20000, h, w, cfg, torch.Generator().manual_seed(7), "cpu",
                              _rotation_between)
    assert _cdf_gap(_thetas(u2, h, w), fx["theta2_q"], fx["quantiles"]) > 0.1


def test_ar_noise_follows_the_release_distribution() -> None:
    """ar.noise_std 0.04: the per-image noise std on a flat frame, U(0, 0.04) as released;
    ar.noise_draw per_batch: one std for the batch, as released (this code: one per pair)."""
    fx = fixture("ar_transform")
    n, h, w = 2000, 16, 32  # the release's 24 x 48 frames give its std to within 3 %
    grey = torch.full((n, 3, h, w), 0.5)
    zeros = torch.zeros(n, 2, h, w)
    cfg = release_ar_config()
    cfg.noise_draw = "per_image"  # the same law per image; 2000 batches in one
    tr = ar_transform(grey, grey, None, None, zeros, torch.ones(n, 1, h, w), cfg,
                      torch.Generator().manual_seed(3))
    stds = (tr["img1"] - tr["img1"].mean((1, 2, 3), keepdim=True)).flatten(1).std(1)
    gap = np.abs((stds.numpy()[:, None] <= fx["noise_std_q"][None]).mean(0) - fx["quantiles"])
    assert gap.max() < 0.12  # KS distance, 400 release draws against 2000: p < 0.001
    tr = ar_transform(grey, grey, None, None, zeros, torch.ones(n, 1, h, w), ARConfig(),
                      torch.Generator().manual_seed(3))
    stds = (tr["img1"] - tr["img1"].mean((1, 2, 3), keepdim=True)).flatten(1).std(1)
    gap = np.abs((stds.numpy()[:, None] <= fx["noise_std_q"][None]).mean(0) - fx["quantiles"])
    assert gap.max() > 0.3  # this code's 0.02
    prm = sample_params(8, h, w, release_ar_config(), torch.Generator().manual_seed(1), "cpu")
    assert torch.all(prm.noise == prm.noise[0]) and float(prm.noise[0]) > 0  # one per batch
    prm = sample_params(8, h, w, ARConfig(), torch.Generator().manual_seed(1), "cpu")
    assert len(set(prm.noise.tolist())) == 8


def test_jitter_before_the_warp_gives_the_semantic_augmentation_its_background() -> None:
    """sem_aug.background jittered: as the release's loader, the frames are jittered and
    blurred before the AR pass's spatial warp, and those unwarped frames are returned for
    the third pass and the cache."""
    cfg = release_ar_config()
    img1, img2 = torch.rand(3, 3, 32, 64), torch.rand(3, 3, 32, 64)
    zeros, ones = torch.zeros(3, 2, 32, 64), torch.ones(3, 1, 32, 64)
    tr = ar_transform(img1, img2, None, None, zeros, ones, cfg,
                      torch.Generator().manual_seed(5), jitter_first=True)
    gen = torch.Generator().manual_seed(5)
    prm = sample_params(3, 32, 64, cfg, gen, "cpu")
    # the release loader's 8-bit PIL jitter (checked against its numbers in
    # test_release_sem_aug_fixtures.py), drawn after the AR parameters
    j1, j2 = loader_jitter(img1, img2, prm, cfg, gen)
    torch.testing.assert_close(tr["jittered1"], j1)
    torch.testing.assert_close(tr["jittered2"], j2)
    assert not torch.allclose(tr["jittered1"], img1)
    assert torch.equal((tr["jittered1"] * 255).round() / 255, tr["jittered1"])  # 8-bit
    plain = ar_transform(img1, img2, None, None, zeros, ones, cfg,
                         torch.Generator().manual_seed(5))
    assert "jittered1" not in plain


def test_flow_mask_and_label_warps_match_the_release() -> None:
    fx = fixture("ar_transform")
    flow, mask = torch.from_numpy(fx["tr_flow"]), torch.from_numpy(fx["tr_mask"])
    h, w = flow.shape[-2:]

    def pixels(theta: np.ndarray) -> torch.Tensor:
        m = torch.eye(3, dtype=torch.float64).repeat(len(theta), 1, 1)
        m[:, :2, :] = torch.from_numpy(theta).double().view(-1, 2, 3)
        return _to_pixels(m, h, w).float()

    t1, t2 = pixels(fx["tr_theta1"]), pixels(fx["tr_theta2"])
    new_flow, new_mask = transform_flow(flow, mask, t1, t2, "bilinear", clip_to_frames=False)
    np.testing.assert_allclose(new_flow.numpy(), fx["tr_flow_out"], atol=2e-4)
    np.testing.assert_allclose(new_mask.numpy(), fx["tr_mask_out"], atol=1e-4)
    onehot = transform_labels_onehot(torch.from_numpy(fx["tr_labels"]), t1, "border")
    np.testing.assert_allclose(onehot.numpy(), fx["tr_onehot_out"].astype(np.float32),
                               atol=1e-3)  # the fixture stores float16


# --------------------------------------------------------------- semantic augmentation
def _cutout(cls: str, mask: np.ndarray) -> Cutout:
    ys, xs = np.nonzero(mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    return Cutout(cls, int(y0), int(x0), mask[y0:y1, x0:x1].astype(bool))


def _release_pass(fx: dict[str, np.ndarray], cfg: SemAugConfig) -> dict[str, torch.Tensor]:
    """semantic_augment's steps without its random draws: the fixture's two pastes (a car,
    then a pole group, with the fixture's motions), the sky rule, the loss mask."""
    img1, img2, src = (torch.from_numpy(fx[k]) for k in ("img1", "img2", "img_src"))
    sem_t = torch.from_numpy(fx["sem_tgt"]).long()
    sem_s = torch.from_numpy(fx["sem_src"]).long()
    flow, noc = torch.from_numpy(fx["flow"]), torch.from_numpy(fx["noc"])
    b, _, h, w = img1.shape
    st = PassSample(img1.clone(), img2.clone(), sem_t.clone(), sem_t.clone(), flow.clone(),
                    torch.zeros(b, 1, h, w), torch.zeros(b, 1, h, w))
    for obj, cls in (("car", "vehicle"), ("pole", "pole")):
        masks = fx[f"{obj}_mask"][:, 0]
        entries = [make_entry(src[i], sem_s[i], flow[i], _cutout(cls, masks[i]),
                              torch.device("cpu"), soft=True) for i in range(b)]
        np.testing.assert_allclose(torch.stack([e["flow"] for e in entries]).numpy(),
                                   fx[f"{obj}_mean_flow"], rtol=1e-5, atol=1e-6)
        paste_slot(st, entries, torch.from_numpy(fx[f"{obj}_motion"]), cfg)
    st.target, extra = sky_prior(st.sem1, st.target, cfg)
    return finish_sample(st, noc, extra, cfg)


def test_semantic_augmentation_pass_matches_the_release() -> None:
    fx = fixture("sem_aug")
    out = _release_pass(fx, SemAugConfig(frame2_blend="soft", sky_only_pass=False))
    np.testing.assert_allclose(out["img1"].numpy(), fx["out_img1"], atol=1e-6)
    np.testing.assert_allclose(out["img2"].numpy(), fx["out_img2"], atol=1e-5)
    np.testing.assert_array_equal(out["sem1"].numpy(), fx["out_sem1"])
    np.testing.assert_allclose(out["sem2"][:, [0, 5, 10, 13]].numpy(), fx["out_sem2"],
                               atol=1e-5)
    assert float(fx["out_sem2_others"]) == 0 and float(out["sem2"][:, [1, 2, 3]].abs().max()) == 0
    np.testing.assert_allclose(out["flow"].numpy(), fx["out_flow"], atol=1e-5)
    np.testing.assert_allclose(out["valid"].numpy(), fx["out_valid"], atol=1e-6)
    # this code's thresholded blend is another frame 2
    ours = _release_pass(fx, SemAugConfig(sky_only_pass=False))
    assert float((ours["img2"] - out["img2"]).abs().max()) > 0.05


def test_loss_on_new_occlusions_only_matches_the_release() -> None:
    """Table 4's row: sem_aug.new_occ_mask soft, the release's mask of that option."""
    fx = fixture("sem_aug")
    cfg = SemAugConfig(frame2_blend="soft", loss_on_new_occ_only=True, new_occ_mask="soft")
    out = _release_pass(fx, cfg)
    np.testing.assert_allclose(out["valid"].numpy(), fx["out_valid_new_occ"], atol=1e-5)
    assert 0 < float(fx["out_valid_new_occ"].mean()) < 1
    cfg.new_occ_mask = "thresholded"
    ours = _release_pass(fx, cfg)["valid"].numpy()
    assert np.abs(ours - fx["out_valid_new_occ"]).max() > 0.1


@pytest.mark.parametrize("i", [0, 1])
def test_object_finding_matches_the_release(i: int) -> None:
    fx = fixture("sem_aug")
    sem = fx["find/maps"][i]
    cfg = SemAugConfig(box_size="extent")
    ours = sorted((c.y0, c.x0, c.y0 + c.mask.shape[0], c.x0 + c.mask.shape[1],
                   int(c.mask.sum())) for c in find_vehicles(sem, cfg))
    assert ours == sorted(map(tuple, fx[f"find/vehicles{i}"].tolist()))
    pole = np.zeros_like(sem)
    for c in find_pole(sem, cfg):
        pole[c.y0:c.y0 + c.mask.shape[0], c.x0:c.x0 + c.mask.shape[1]] = c.mask
    np.testing.assert_array_equal(pole, fx[f"find/pole{i}"])
    if i == 0:  # boxes on the bounds: this code's inclusive pixel counts keep more of them
        assert len(find_vehicles(sem, SemAugConfig())) > len(ours)


def _scene(h: int = 256, w: int = 832) -> np.ndarray:
    sem = np.zeros((h, w), np.uint8)
    sem[100:170, 100:200] = 13
    sem[100:170, 400:520] = 13
    return sem


def test_one_random_vehicle_per_image_is_cached() -> None:
    """sem_aug.vehicles_cached: the release caches one random vehicle per image."""
    sem = torch.from_numpy(np.stack([_scene(), _scene()]))
    img, flow = torch.rand(2, 3, 256, 832), torch.zeros(2, 2, 256, 832)
    picked = set()
    for seed in range(6):
        cache = OccluderCache(("vehicle",), 10)
        cfg = SemAugConfig(poles=False, vehicles_cached="one_random")
        assert cache.add_batch(img, sem, flow, cfg, torch.Generator().manual_seed(seed)) == 2
        picked |= {int(e["pos"][1]) for e in cache.entries["vehicle"]}
    assert picked == {100, 400}  # either vehicle can be the one
    cache = OccluderCache(("vehicle",), 10)
    assert cache.add_batch(img, sem, flow, SemAugConfig(poles=False), torch.Generator()) == 4


def test_distinct_draws_and_no_sky_only_pass() -> None:
    """sem_aug.entry_draw distinct: B different entries per class (as the release's
    np.random.choice(replace=False)); sky_only_pass false: no pass before a cache is full."""
    cache = OccluderCache(("vehicle",), 4)
    for i in range(4):
        cache.entries["vehicle"].append({"i": torch.tensor(i)})
    for seed in range(20):
        got = cache.sample_batch("vehicle", 4, "distinct", torch.Generator().manual_seed(seed))
        assert sorted(int(e["i"]) for e in got) == [0, 1, 2, 3]
    empty = OccluderCache(("vehicle",), 4)
    args = (torch.rand(1, 3, 64, 128), torch.rand(1, 3, 64, 128),
            torch.full((1, 64, 128), 10), torch.full((1, 64, 128), 10),
            torch.zeros(1, 2, 64, 128), torch.ones(1, 1, 64, 128), empty)
    off = SemAugConfig(poles=False, sky_only_pass=False)
    assert semantic_augment(*args, off, torch.Generator()) is None
    assert semantic_augment(*args, SemAugConfig(poles=False), torch.Generator()) is not None


def test_learning_rate_schedules_match_the_release() -> None:
    """Stage B's OneCycle (KITTI) and the single OneCycle over 200k iterations (Cityscapes)."""
    fx = fixture("schedule")
    for name, config in (("kitti", "kitti_final"), ("cityscapes", "cityscapes_final")):
        cfg = load_config(REPO / "training" / "configs" / f"{config}.yaml")
        ours = [lr_at(int(i), cfg["optim"]["lr"], int(cfg["optim"]["iters"]))
                for i in fx[f"{name}_iters"]]
        np.testing.assert_allclose(ours, fx[f"{name}_lr"], rtol=1e-9, err_msg=name)


# --------------------------------------------------------------------------- optimiser
class TinyNet(torch.nn.Module):
    """The fixture's module: weights, biases and a parameter named neither."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = torch.nn.Conv2d(2, 3, 3)
        self.fc = torch.nn.Linear(4, 2)
        self.gain = torch.nn.Parameter(torch.ones(3))


def test_optimiser_groups_and_state_across_the_stage_switch_match_the_release() -> None:
    fx = fixture("optimiser")
    cfg = load_config(REPO / "training" / "configs" / "kitti_final.yaml")["optim"]
    net = TinyNet()
    with torch.no_grad():
        for n, p in net.named_parameters():
            p.copy_(torch.from_numpy(fx[f"init/{n}"]))
    opt = build_adam(net, cfg, 2e-4)
    names = {id(p): n for n, p in net.named_parameters()}
    assert [",".join(names[id(p)] for p in g["params"]) for g in opt.param_groups] == list(
        fx["groups"])
    assert [g["weight_decay"] for g in opt.param_groups] == pytest.approx(list(fx["group_decay"]))
    assert [g["eps"] for g in opt.param_groups] == pytest.approx(list(fx["group_eps"]))
    for step in range(6):
        if resets_at(cfg, [0, 3], step):  # the stage switch at iteration 3
            opt = build_adam(net, cfg, 2e-4)
        opt.zero_grad()
        for n, p in net.named_parameters():
            p.grad = torch.from_numpy(fx[f"grad{step}/{n}"])
        opt.step()
        for n, p in net.named_parameters():
            np.testing.assert_allclose(p.detach().numpy(), fx[f"param{step}/{n}"], atol=1e-7,
                                       err_msg=f"step {step} {n}")
    for n, p in net.named_parameters():
        np.testing.assert_allclose(opt.state[p]["exp_avg"].numpy(), fx[f"exp_avg/{n}"],
                                   atol=1e-9)
        np.testing.assert_allclose(opt.state[p]["exp_avg_sq"].numpy(), fx[f"exp_avg_sq/{n}"],
                                   atol=1e-12)
    assert resets_at(cfg, [0, 3], 3) and not resets_at(cfg, [0, 3], 0)
    assert not resets_at({"reset_at_stage_switch": False}, [0, 3], 3)


# -------------------------------------------------------------------------- evaluation
def _check_evaluation(fx: dict[str, np.ndarray], prefix: str = "") -> None:
    gt = fx[f"{prefix}gt"].astype(np.float32)
    masks = fx[f"{prefix}gt_masks"]
    pred = fx[f"{prefix}pred"].astype(np.float32)
    results = [evaluate_pair(resize_flow_half_pixel(pred[i], gt.shape[1:3]), gt[i],
                             masks[i, ..., 0], masks[i, ..., 1]) for i in range(len(gt))]
    summary = aggregate(results, empty_occ="zero")
    for key in ("EPE_all", "EPE_noc", "EPE_occ", "Fl_all", "Fl_noc"):
        assert summary[key] == pytest.approx(float(fx[f"{prefix}{key}"]), rel=1e-5), key
    # this code's mean leaves the image without occluded pixels out: another EPE_occ
    assert aggregate(results)["EPE_occ"] > summary["EPE_occ"] * 1.2
    # and this code's resize (align_corners) scores the same predictions differently
    aligned = [evaluate_pair(resize_flow(torch.from_numpy(pred[i]).permute(2, 0, 1)[None],
                                         gt.shape[1:3])[0].permute(1, 2, 0).numpy(),
                             gt[i], masks[i, ..., 0], masks[i, ..., 1]) for i in range(len(gt))]
    assert abs(aggregate(aligned, empty_occ="zero")["EPE_all"] - summary["EPE_all"]) > 0.05


def test_evaluation_matches_the_release() -> None:
    _check_evaluation(fixture("evaluation"))


# ------------------------------------------------------------------ held-out check
def test_held_out_release_numbers() -> None:
    """Another seed and size, not looked at while the code was matched to the fixtures
    above: every loss term, the AR term and the evaluation at once."""
    fx = fixture("heldout")
    for name in PHOTO:
        _check_photometric(fx, name)
    pred, target, noc = (torch.from_numpy(fx[k]) for k in ("ar_pred", "ar_target", "ar_noc"))
    assert float(ar_loss(pred, target, noc, "mean")) == pytest.approx(float(fx["ar_loss"]),
                                                                      rel=RTOL)
    _check_evaluation(fx, "eval/")
