"""Tests of training.semantic_aug: object finding, occluder cache, pasting, sky."""

import numpy as np
import torch

from semarflow_core.labels import CAR, POLE, ROAD, SKY
from training import semantic_aug as S


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_find_vehicles_box_and_fill_rules():
    cfg = S.SemAugConfig()
    sem = np.full((256, 832), ROAD, np.uint8)
    sem[100:160, 100:200] = CAR           # 100 x 60 box, full -> kept
    sem[10:30, 400:420] = CAR             # too small
    sem[100:200, 500:700] = CAR           # L shape: 200 x 100 box, ~ 40 % filled -> dropped
    sem[100:200, 520:700] = ROAD
    sem[180:200, 520:700] = CAR
    found = S.find_vehicles(sem, cfg)
    assert len(found) == 1
    c = found[0]
    assert (c.y0, c.x0, c.mask.shape) == (100, 100, (60, 100)) and c.mask.all()
    # thresholds scale with the network size: the same scene at half size is still found
    small = sem[::2, ::2]
    assert len(S.find_vehicles(small, cfg)) == 1


def test_find_pole_window_fraction():
    cfg = S.SemAugConfig()
    sem = np.full((256, 832), ROAD, np.uint8)
    sem[:, 300:310] = POLE                 # 10 px wide: 5 % of a 200-px window
    assert S.find_pole(sem, cfg) == []
    sem[:, 320:335] = POLE                 # 25 px in the window: 12.5 %
    found = S.find_pole(sem, cfg)
    assert len(found) == 1
    c = found[0]
    assert c.x0 == 300 and c.mask.shape == (256, 35) and c.mask.sum() == 256 * 25


def _entry(flow=(4.0, 0.0), pos=(8, 10), size=(6, 12), value=200):
    h, w = size
    return {
        "img": torch.full((3, h, w), value, dtype=torch.uint8),
        "sem": torch.full((h, w), CAR, dtype=torch.uint8),
        "mask": torch.ones(h, w, dtype=torch.bool),
        "pos": torch.tensor(pos),
        "flow": torch.tensor(flow),
    }


def test_cache_capacity_replacement_and_state():
    cache = S.OccluderCache(("vehicle", "pole"), capacity=3)
    g = _gen(1)
    for i in range(3):
        assert not cache.ready("vehicle")
        cache.push("vehicle", _entry(value=i), g)
    assert cache.ready("vehicle") and not cache.ready("pole")
    for i in range(3, 20):
        cache.push("vehicle", _entry(value=i), g)
    assert cache.size("vehicle") == 3
    values = sorted(int(e["img"][0, 0, 0]) for e in cache.entries["vehicle"])
    assert values != [0, 1, 2] and max(values) >= 3
    clone = S.OccluderCache(("vehicle", "pole"), capacity=99)
    clone.load_state_dict(cache.state_dict())
    assert clone.capacity == 3
    got = [int(e["img"][0, 0, 0]) for e in clone.entries["vehicle"]]
    assert got == [int(e["img"][0, 0, 0]) for e in cache.entries["vehicle"]]


def test_add_batch_finds_and_stores_mean_flow():
    cfg = S.SemAugConfig(poles=False)  # thresholds scaled to 64 x 128
    sem = torch.full((1, 64, 128), ROAD, dtype=torch.uint8)
    sem[0, 20:40, 30:60] = CAR
    img = torch.rand(1, 3, 64, 128)
    flow = torch.zeros(1, 2, 64, 128)
    flow[:, 0, 20:40, 30:60] = 3.0
    cache = S.OccluderCache(cfg.classes, capacity=2)
    assert cache.add_batch(img, sem, flow, cfg, _gen()) == 1
    e = cache.entries["vehicle"][0]
    assert torch.allclose(e["flow"], torch.tensor([3.0, 0.0]))
    assert tuple(e["pos"].tolist()) == (20, 30) and e["img"].dtype == torch.uint8


def _scene(b=2, h=32, w=48):
    img1 = torch.full((b, 3, h, w), 0.2)
    img2 = torch.full((b, 3, h, w), 0.2)
    sem1 = torch.full((b, h, w), ROAD, dtype=torch.uint8)
    sem1[:, :6] = SKY
    sem2 = sem1.clone()
    flow = torch.full((b, 2, h, w), 2.0)
    noc = torch.ones(b, 1, h, w)
    noc[..., 20:, 40:] = 0
    return img1, img2, sem1, sem2, flow, noc


def test_paste_object_motion_translation_and_sky():
    cfg = S.SemAugConfig(poles=False, scale_range=(1.0, 1.0), reverse_prob=0.0)
    cache = S.OccluderCache(cfg.classes, capacity=1)
    cache.push("vehicle", _entry(flow=(4.0, 0.0), pos=(8, 10), size=(6, 12), value=255), _gen())
    img1, img2, sem1, sem2, flow, noc = _scene()
    out = S.semantic_augment(img1, img2, sem1, sem2, flow, noc, cache, cfg, _gen(2))
    assert out is not None
    m = torch.zeros(32, 48, dtype=torch.bool)
    m[8:14, 10:22] = True
    for b in range(2):
        assert torch.equal(out["objects"][b, 0].bool(), m)
        assert torch.allclose(out["flow"][b, 0][m], torch.tensor(4.0))
        assert torch.allclose(out["flow"][b, 1][m], torch.tensor(0.0))
        assert torch.allclose(out["img1"][b, :, 8:14, 10:22], torch.tensor(1.0))
        assert torch.allclose(out["img2"][b, :, 8:14, 14:26], torch.tensor(1.0))  # moved +4
        assert torch.allclose(out["img2"][b, :, 8:14, 10:14], torch.tensor(0.2))
        assert (out["sem1"][b][m] == CAR).all() and (out["sem2"][b, 8:14, 14:26] == CAR).all()
        # sky halved and supervised; elsewhere first-pass flow; loss mask = max(noc, M)
        assert torch.allclose(out["flow"][b, :, :6], torch.tensor(1.0))
        assert torch.allclose(out["flow"][b, :, 20:, :], torch.tensor(2.0))
        assert out["valid"][b, 0, :6].min() == 1
        assert out["valid"][b, 0, 25, 45] == 0 and out["valid"][b, 0, 25, 5] == 1
    # reversed motion
    cfg_r = S.SemAugConfig(poles=False, scale_range=(1.0, 1.0), reverse_prob=1.0, sky=False)
    out_r = S.semantic_augment(img1, img2, sem1, sem2, flow, noc, cache, cfg_r, _gen(2))
    assert torch.allclose(out_r["flow"][0, 0][m], torch.tensor(-4.0))
    assert torch.allclose(out_r["flow"][0, :, :6], torch.tensor(2.0))
    assert torch.allclose(out_r["img2"][0, :, 8:14, 6:18], torch.tensor(1.0))


def test_cache_not_used_until_full_and_new_occ_option():
    img1, img2, sem1, sem2, flow, noc = _scene()
    cfg = S.SemAugConfig(poles=False, sky=False)
    cache = S.OccluderCache(cfg.classes, capacity=2)
    cache.push("vehicle", _entry(), _gen())
    assert S.semantic_augment(img1, img2, sem1, sem2, flow, noc, cache, cfg, _gen()) is None
    cache.push("vehicle", _entry(), _gen())
    cfg_n = S.SemAugConfig(poles=False, sky=False, loss_on_new_occ_only=True,
                           scale_range=(1.0, 1.0), reverse_prob=0.0)
    flow0 = torch.zeros_like(flow)  # static background, object moves +4 in x
    out = S.semantic_augment(img1, img2, sem1, sem2, flow0, noc, cache, cfg_n, _gen())
    v = out["valid"][0, 0].bool()
    expected = torch.zeros(32, 48, dtype=torch.bool)
    expected[8:14, 10:26] = True  # object itself + the background it covers in frame 2
    assert torch.equal(v, expected)
