"""The semantic augmentation's random release switches against the release's own numbers
(docs/method.md, "Semantic augmentation and the occluder cache", "Release:" (a), (b), (c),
(e)): `background: jittered`, `vehicles_cached: one_random`, `entry_draw: distinct` and
`sky_only_pass: false`.

tests/data/release_fixtures/sem_aug_draws.npz (experiments/release_fixtures/make_fixtures.py)
holds seeded inputs, every random choice the release's code made on them (recorded where
it drew them) and its outputs: its loader's torchvision / PIL appearance transform on 8
pairs, and three iterations of its semantic augmentation with fixed, pre-filled caches
(the loader's object masks and jitter, the training loop's pops, pastes, sky rule and
pushes). This code is fed the same choices through its real code path
(`training.semantic_aug_draws.ReplayDraws`, `training.augment.release_jitter`) and must give
the same frames, labels, targets, masks and caches.

Tolerances: the jittered frames are 8-bit (PIL) and must be equal, pixel for pixel; frame
1, its labels and the loss mask are selections of those values and equal to 1e-6; frame 2,
its soft labels and the target are float32 blends and bilinear samples, compared to 1e-5
(float32 round-off of a few products); cached mean flows to rtol 1e-5 (a float32 mean
over up to a few hundred pixels, summed in another order than the release's).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from training.augment import (
    ARConfig,
    ARParams,
    jitter,
    loader_jitter,
    pil_gaussian_blur,
    release_jitter,
    sample_params,
)
from training.semantic_aug import (
    Cutout,
    OccluderCache,
    SemAugConfig,
    find_vehicles,
    make_entry,
    semantic_augment,
)
from training.semantic_aug_draws import ReplayDraws, TorchDraws

FIXTURE = Path(__file__).resolve().parent / "data" / "release_fixtures" / "sem_aug_draws.npz"
CLASS = {"car": "vehicle", "pole": "pole"}  # the release's cache names -> this code's
LOOP_CLASSES = [0, 5, 6, 7, 10, 13]  # make_fixtures.LOOP_CLASSES
BATCHES = (0, 1, 1)  # the batch of each step (make_fixtures.sem_aug_loop)


@pytest.fixture(scope="module")
def fx() -> dict[str, np.ndarray]:
    with np.load(FIXTURE) as f:
        return {k: f[k] for k in f.files}


def release_cfg() -> SemAugConfig:
    """Every semantic-augmentation switch at the release's value, the fixture's cache size,
    object bounds at 256 x 832 scaled to its 20 x 40 frames as this code scales them."""
    return SemAugConfig(cache_size=4, background="jittered", vehicles_cached="one_random",
                        entry_draw="distinct", frame2_blend="soft", sky_only_pass=False,
                        box_size="extent", new_occ_mask="soft")


def _u8(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(x.astype(np.float32) / 255.0)


def _jitter(fx: dict[str, np.ndarray], prefix: str, frames: torch.Tensor) -> torch.Tensor:
    """release_jitter with the release's recorded factors and radii (brightness only, so
    the old ColorJitter's op order is that one op)."""
    assert set(fx[f"{prefix}order"].tolist()) == {"brightness"}
    return release_jitter(frames, torch.from_numpy(fx[f"{prefix}brightness"]),
                          torch.from_numpy(fx[f"{prefix}blur"]),
                          torch.from_numpy(np.nan_to_num(fx[f"{prefix}radius"])))


# ------------------------------------------------------------------ background: jittered
def test_loader_jitter_matches_the_releases_torchvision_and_pil(fx) -> None:
    frames = _u8(fx["jit/frames"]).permute(0, 3, 1, 2)  # 16 frames = 8 pairs
    out = _jitter(fx, "jit/", frames[0::2]), _jitter(fx, "jit/", frames[1::2])
    ours = torch.stack(out, 1)  # pair, frame, C, H, W
    expected = torch.from_numpy(fx["jit/out"].astype(np.float32) / 255.0)
    assert torch.equal(ours, expected)  # every 8-bit pixel
    assert fx["jit/blur"].any() and not fx["jit/blur"].all()  # both branches
    # this code's float jitter (3 x 3 Gaussian) with the same factors is another image
    n = len(fx["jit/blur"])
    prm = ARParams(torch.eye(3).repeat(n, 1, 1), torch.eye(3).repeat(n, 1, 1),
                   torch.from_numpy(fx["jit/brightness"]).float(), torch.ones(n),
                   torch.ones(n), torch.from_numpy(fx["jit/blur"]),
                   torch.from_numpy(np.nan_to_num(fx["jit/radius"], nan=1.0)).float(),
                   torch.zeros(n))
    assert float((jitter(frames[0::2], prm) - out[0]).abs().max()) > 2 / 255


def test_pil_gaussian_blur_is_pils_for_many_radii_and_sizes() -> None:
    """The blur the release calls, PIL's own, on more radii and sizes than the fixture."""
    image = pytest.importorskip("PIL.Image")
    image_filter = pytest.importorskip("PIL.ImageFilter")
    rng = np.random.default_rng(0)
    for i in range(60):
        h, w = (int(v) for v in rng.integers(1, 30, 2))
        a = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        r = float(rng.uniform(0, 3)) if i % 6 else float(rng.uniform(0, 0.1))
        ref = np.asarray(image.fromarray(a).filter(image_filter.GaussianBlur(r)))
        ours = pil_gaussian_blur(torch.from_numpy(a).permute(2, 0, 1).contiguous(), r)
        np.testing.assert_array_equal(ours.permute(1, 2, 0).numpy(), ref, err_msg=str(r))


def test_loader_jitter_draws_one_brightness_blur_and_radius_per_pair() -> None:
    """loader_jitter: both frames of a pair alike; the blur radius U(0, 3) as released."""
    img = torch.rand(6, 3, 12, 20)
    cfg = ARConfig()
    gen = torch.Generator().manual_seed(2)
    prm = sample_params(6, 12, 20, cfg, gen, "cpu")
    j1, j2 = loader_jitter(img, img, prm, cfg, gen)
    assert torch.equal(j1, j2)
    with pytest.raises(ValueError, match="contrast"):
        loader_jitter(img, img, prm, ARConfig(contrast=0.2), gen)


# -------------------------------------------------------- the release's loop, replayed
def _entry(img: torch.Tensor, sem: np.ndarray, mask: np.ndarray, motion: np.ndarray,
           cls: str) -> dict[str, torch.Tensor]:
    """A pre-filled cache entry: the object of a full frame, with the release's motion."""
    ys, xs = np.nonzero(mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    cut = Cutout(cls, int(y0), int(x0), mask[y0:y1, x0:x1].astype(bool))
    sem_t = torch.from_numpy(sem).long()
    entry = make_entry(img, sem_t, torch.zeros(2, *sem.shape), cut, torch.device("cpu"),
                       soft=True)
    entry["flow"] = torch.from_numpy(motion).float()
    return entry


def _prefilled(fx: dict[str, np.ndarray], n_car: int, n_pole: int) -> OccluderCache:
    cache = OccluderCache(("vehicle", "pole"), 4)
    imgs = _u8(fx["loop/pre_frames"]).permute(0, 3, 1, 2)
    for cls, n, first in (("vehicle", n_car, 0), ("pole", n_pole, 4)):
        for j in range(first, first + n):
            cache.entries[cls].append(_entry(imgs[j], fx["loop/pre_sem"][j],
                                             fx["loop/pre_mask"][j], fx["loop/pre_motion"][j],
                                             cls))
    return cache


def _check_cache(fx: dict[str, np.ndarray], cache: OccluderCache, step: int) -> None:
    """This code's cache after the push against the release's (masks, 8-bit images and
    the frame around each box, labels, mean flows), slot by slot."""
    for obj, cls in CLASS.items():
        p = f"s{step}/cache_{obj}/"
        assert cache.size(cls) == int(fx[f"{p}count"]), (step, obj)
        for j, e in enumerate(cache.entries[cls]):
            y0, x0 = (int(v) for v in e["pos"])
            h, w = e["mask"].shape
            mask = np.zeros_like(fx[f"{p}mask"][j])
            mask[y0:y0 + h, x0:x0 + w] = e["mask"].numpy()
            np.testing.assert_array_equal(mask, fx[f"{p}mask"][j], err_msg=f"{step} {obj} {j}")
            np.testing.assert_array_equal(e["img"].numpy(),
                                          fx[f"{p}img"][j][:, y0:y0 + h, x0:x0 + w])
            my, mx = (int(v) for v in e["pos_margin"])
            mh, mw = e["sem_margin"].shape
            np.testing.assert_allclose(e["img_margin"].numpy() * 255,
                                       fx[f"{p}img"][j][:, my:my + mh, mx:mx + mw], atol=1e-4)
            np.testing.assert_array_equal(e["sem"].numpy(), fx[f"{p}sem"][j][y0:y0 + h, x0:x0 + w])
            np.testing.assert_allclose(e["flow"].numpy(), fx[f"{p}motion"][j], rtol=1e-5,
                                       atol=1e-6, err_msg=f"{step} {obj} {j}")


def _replay_pass(fx: dict[str, np.ndarray], step: int) -> ReplayDraws:
    """The release's class order (unready classes are left out by ReplayDraws), its
    entries and motion draws of each class it popped."""
    if int(fx[f"s{step}/changes"]) == 0:
        return ReplayDraws({})  # no pass: nothing is drawn
    return ReplayDraws({
        "class_orders": [[[CLASS[c] for c in fx[f"s{step}/class_order"].tolist()]]],
        "distinct_entries": fx[f"s{step}/popped_idx"].tolist(),
        "motion": list(zip(fx[f"s{step}/motion_scale"], fx[f"s{step}/motion_sign"])),
    })


def _replay_push(fx: dict[str, np.ndarray], step: int) -> ReplayDraws:
    """The loader's picks among an image's vehicles (this code draws only when there are
    two or more; the release's random.choice draws for one too) and the push's slots."""
    picks = [p for p, n in zip(fx[f"s{step}/vehicle_picks"].tolist(),
                               fx[f"s{step}/n_vehicles"].tolist()) if n > 1]
    slots = [fx[f"s{step}/{o}_overwrite"].tolist() for o in CLASS]
    return ReplayDraws({"vehicle": picks, "overwrite_slots": [s for s in slots if s]})


def test_three_iterations_of_the_releases_semantic_augmentation(fx) -> None:
    """Step 0: the car cache 3/4, the pole cache full; step 1: both full; step 2: new
    caches 1/4 and 0/4 (no pass although the frames have sky). Each step's frames are
    jittered with the release's draws, the pass and the push replay its choices, and the
    next step starts from this code's own cache."""
    cfg = release_cfg()
    cache = _prefilled(fx, 3, 4)
    for step, bt in enumerate(BATCHES):
        if step == 2:
            cache = _prefilled(fx, 1, 0)
        frames = _u8(fx["loop/frames"][bt]).permute(0, 1, 4, 2, 3)  # frame, image, C, H, W
        bg1 = _jitter(fx, f"s{step}/jitter/", frames[0])
        bg2 = _jitter(fx, f"s{step}/jitter/", frames[1])
        ph = torch.from_numpy(fx[f"s{step}/img_ph"].astype(np.float32) / 255.0)
        assert torch.equal(bg1, ph[0]) and torch.equal(bg2, ph[1])
        sem = torch.from_numpy(fx["loop/labels"][bt]).long()
        flow = torch.from_numpy(fx["loop/flow"][bt]).float()
        noc = torch.from_numpy(fx["loop/noc"][bt])
        draws = _replay_pass(fx, step)
        out = semantic_augment(bg1, bg2, sem, sem.clone(), flow, noc, cache, cfg, draws)
        assert draws.left() == {}, step
        if int(fx[f"s{step}/changes"]) == 0:
            assert out is None  # sky_only_pass false: no class ready, no third pass
        else:
            p = f"s{step}/out_"
            np.testing.assert_allclose(out["img1"].numpy(),
                                       fx[f"{p}img1"].astype(np.float32) / 255, atol=1e-6)
            np.testing.assert_allclose(out["img2"].numpy(), fx[f"{p}img2"], atol=1e-5)
            np.testing.assert_array_equal(out["sem1"].numpy(), fx[f"{p}sem1"])
            np.testing.assert_allclose(out["sem2"][:, LOOP_CLASSES].numpy(), fx[f"{p}sem2"],
                                       atol=1e-5)
            others = [c for c in range(19) if c not in LOOP_CLASSES]
            assert float(fx[f"{p}sem2_others"]) == 0
            assert float(out["sem2"][:, others].abs().max()) == 0
            np.testing.assert_allclose(out["flow"].numpy(), fx[f"{p}flow"], atol=1e-5)
            np.testing.assert_allclose(out["valid"].numpy(), fx[f"{p}valid"], atol=1e-6)
        draws = _replay_push(fx, step)
        cache.add_batch(bg1, sem, flow, cfg, draws)
        assert draws.left() == {}, step
        _check_cache(fx, cache, step)
    # the fixture exercises what it is for
    assert [int(fx[f"s{s}/changes"]) for s in range(3)] == [1, 2, 0]
    assert fx["s0/car_overwrite"].size == 1 and fx["s1/car_overwrite"].size == 2
    assert 1 in fx["s2/vehicle_picks"].tolist()


def test_this_codes_values_give_other_numbers(fx) -> None:
    """The switches matter on the fixture: with this code's values the cache after step 0
    keeps both vehicles of an image, and the no-class step still runs a (sky) pass."""
    cfg = release_cfg()
    cfg.vehicles_cached = "all"
    cache = _prefilled(fx, 1, 0)
    sem = torch.from_numpy(fx["loop/labels"][1]).long()
    img = _u8(fx["loop/frames"][1, 0]).permute(0, 3, 1, 2)
    flow = torch.from_numpy(fx["loop/flow"][1]).float()
    cache.add_batch(img, sem, flow, cfg, torch.Generator())
    assert cache.size("vehicle") == 1 + 3 != int(fx["s2/cache_car/count"])
    cfg.sky_only_pass = True
    noc = torch.from_numpy(fx["loop/noc"][1])
    assert semantic_augment(img, img, sem, sem, flow, noc, _prefilled(fx, 1, 0), cfg,
                            torch.Generator()) is not None


# ------------------------------------------------------------------ distribution checks
def test_one_random_caches_one_vehicle_per_image_each_about_equally_often(fx) -> None:
    sem = fx["loop/labels"][0, 1]  # an image with two accepted vehicles
    cfg = release_cfg()
    found = find_vehicles(sem, cfg)
    assert len(found) == 2
    counts = [0, 0]
    for seed in range(400):
        cuts = OccluderCache._cutouts(sem, cfg, torch.Generator().manual_seed(seed))
        vehicles = [c for c in cuts if c.cls == "vehicle"]
        assert len(vehicles) == 1
        counts[[c.x0 for c in found].index(vehicles[0].x0)] += 1
    assert abs(counts[0] - 200) < 40  # binomial(400, 1/2): sd 10


class _Counting(TorchDraws):
    """TorchDraws that records how many class orders each pass asks for."""

    def __init__(self, gen: torch.Generator) -> None:
        super().__init__(gen)
        self.orders: list[int] = []

    def class_orders(self, ready: list[str], n: int) -> list[list[str]]:
        self.orders.append(n)
        return super().class_orders(ready, n)


def test_distinct_never_repeats_and_draws_every_entry_alike() -> None:
    cache = OccluderCache(("vehicle", "pole"), 6)
    for cls in cache.classes:
        for i in range(6):
            cache.entries[cls].append({"i": torch.tensor(i)})
    seen = np.zeros(6)
    for seed in range(300):
        got = [int(e["i"]) for e in cache.sample_batch("vehicle", 4, "distinct",
                                                       torch.Generator().manual_seed(seed))]
        assert len(set(got)) == 4
        seen[got] += 1
    assert np.abs(seen / 300 - 4 / 6).max() < 0.1  # each entry in 2/3 of the batches
    # one class order for the whole batch, as released (this code: one per image)
    h, w = 16, 24
    for mode, n in (("distinct", 1), ("independent", 3)):
        full = OccluderCache(("vehicle", "pole"), 4)
        for cls in full.classes:
            for _ in range(4):
                full.entries[cls].append(_entry(torch.rand(3, h, w), np.zeros((h, w), np.uint8),
                                                np.pad(np.ones((4, 4)), ((2, 10), (3, 17))),
                                                np.zeros(2, np.float32), cls))
        draws = _Counting(torch.Generator().manual_seed(1))
        cfg = SemAugConfig(cache_size=4, entry_draw=mode)
        args = (torch.rand(3, 3, h, w), torch.rand(3, 3, h, w), torch.zeros(3, h, w).long(),
                torch.zeros(3, h, w).long(), torch.zeros(3, 2, h, w), torch.ones(3, 1, h, w))
        assert semantic_augment(*args, full, cfg, draws) is not None
        assert draws.orders == [n]


def test_distinct_push_overwrites_distinct_slots() -> None:
    """A full cache's push of a batch never lets one of its entries replace another; a
    partial push fills the free slots first and overwrites only older ones."""
    for seed in range(50):
        cache = OccluderCache(("vehicle",), 4)
        cache.entries["vehicle"] = [{"i": torch.tensor(i)} for i in range(3)]
        cache.push_batch("vehicle", [{"i": torch.tensor(10 + i)} for i in range(3)],
                         torch.Generator().manual_seed(seed))
        ids = sorted(int(e["i"]) for e in cache.entries["vehicle"])
        assert len(ids) == 4 and {10, 11, 12} <= set(ids)
        assert int(cache.entries["vehicle"][3]["i"]) == 10  # the free slot took the first
