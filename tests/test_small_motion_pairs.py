"""Small-motion training pairs: the ground truth is the motion that made frame 2, a static
pair is frame 1 again with zero flow, and a stream without them is unchanged."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from semarflow_core.errors import InputError
from training.small_motion_pairs import SmallMotion, draw_affine, small_motion_pair
from training.train_stream import StreamAugment, TrainView


def _item(h: int = 48, w: int = 64) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, size=(h // 4, w // 4, 3)).astype(np.float32)


    img = cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC).clip(0, 255)
    sem = np.zeros((h, w), np.uint8)
    sem[h // 2:] = 0
    sem[: h // 2] = 10
    return {"img1": torch.from_numpy(img.astype(np.uint8)).permute(2, 0, 1),
            "img2": torch.zeros(3, h, w, dtype=torch.uint8),
            "sem1": torch.from_numpy(sem), "sem2": torch.from_numpy(sem),
            "flow": torch.full((2, h, w), 7.0), "valid": torch.ones(h, w, dtype=torch.bool)}


def test_static_pairs_are_frame_one_with_zero_flow():
    cfg = SmallMotion(fraction=1.0, static=1.0)
    out = small_motion_pair(_item(), cfg, np.random.default_rng(1))
    assert torch.equal(out["img2"], out["img1"])
    assert torch.equal(out["sem2"], out["sem1"])
    assert out["flow"].abs().max() == 0 and out["valid"].all()


def test_the_flow_is_the_motion_that_made_frame_two():
    cfg = SmallMotion(fraction=1.0, static=0.0, shift_px=2.0, zoom=0.02, rotate_deg=0.5)
    item = _item()
    out = small_motion_pair(item, cfg, np.random.default_rng(3))
    flow = out["flow"].numpy()
    assert 0.05 < np.abs(flow).max() <= 2.0 + 0.02 * 64 + 1.0
    # sampling frame 2 at x + flow(x) gives frame 1 back (away from the border)


    h, w = flow.shape[1:]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    img2 = out["img2"].permute(1, 2, 0).numpy().astype(np.float32)
    back = cv2.remap(img2, xs + flow[0], ys + flow[1], cv2.INTER_CUBIC)
    img1 = item["img1"].permute(1, 2, 0).numpy().astype(np.float32)
    inner = np.s_[6:-6, 6:-6]
    assert np.abs(back[inner] - img1[inner]).mean() < 3.0
    assert np.abs(img2[inner] - img1[inner]).mean() > 3.0  # it did move


def test_draws_are_within_the_configured_ranges():
    cfg = SmallMotion(fraction=1.0, static=0.0, shift_px=1.0, zoom=0.01, rotate_deg=0.2)
    rng = np.random.default_rng(0)
    for _ in range(50):
        m = draw_affine(cfg, 100, 200, rng)
        s = np.sqrt(abs(np.linalg.det(m[:, :2])))
        assert 0.99 - 1e-9 <= s <= 1.01 + 1e-9


class _Pairs(torch.utils.data.Dataset):
    def __len__(self) -> int:
        return 4

    def __getitem__(self, i):
        it = _item()
        return {k: it[k] for k in ("img1", "img2", "sem1", "sem2")}


def test_a_stream_without_small_motion_is_unchanged_and_with_it_only_frame_two_changes():
    plain = TrainView(_Pairs(), seed=5, augment=StreamAugment(swap=False))
    mixed = TrainView(_Pairs(), seed=5, augment=StreamAugment(
        swap=False, small_motion=SmallMotion(fraction=1.0)))
    for n in range(4):
        a, b = plain[n], mixed[n]
        assert torch.equal(a["img1"], b["img1"])  # the same flip: the other draws kept
        assert not torch.equal(a["img2"], b["img2"])


def test_bad_values_are_refused_with_the_key():
    for kwargs, key in (({"fraction": 1.5}, "fraction"), ({"static": -0.1}, "static"),
                        ({"shift_px": float("nan")}, "shift_px"), ({"zoom": 3.0}, "zoom")):
        with pytest.raises(InputError, match=key):
            SmallMotion(**kwargs)
