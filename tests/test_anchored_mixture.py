"""Mixtures of training sets (``concat`` with ``fractions``) and the synthetic anchor of an
adaptation: unlabelled frames beside synthetic pairs with exact flow, one supervised run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from _training_data import make_sequences, tiny_config

from semarflow_core.errors import DatasetError
from training.config import resolve
from training.datasets import MixedPairs, Unlabelled, build_dataset
from training.losses import supervised_flow_loss
from training.train_stream import StreamAugment, TrainView
from training.trainer import run_training

SIZE = (64, 128)


class _Numbered(torch.utils.data.Dataset):
    def __init__(self, n: int, tag: int) -> None:
        self.n, self.tag = n, tag

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict:
        return {"tag": self.tag, "i": i}


def test_mixed_pairs_draw_each_part_in_its_share_and_cover_the_long_part():
    mix = MixedPairs([_Numbered(3, 0), _Numbered(40, 1)], [0.25, 0.75])
    items = [mix[j] for j in range(len(mix))]
    tags = [it["tag"] for it in items]
    # the 40-pair part at 75 %: an epoch is 40 / 0.75 ~ 53 pairs, 13 of the short part
    assert tags.count(1) == 40 and tags.count(0) == 13
    assert sorted(it["i"] for it in items if it["tag"] == 1) == list(range(40))
    assert {it["i"] for it in items if it["tag"] == 0} == {0, 1, 2}  # repeated, all seen
    with pytest.raises(IndexError):
        mix[len(mix)]
    # a training stream over it keeps the shares in any window of a few epochs
    view = TrainView(mix, seed=0, hflip=False, swap=False)
    drawn = [mix[view.index_of(n)]["tag"] for n in range(4 * len(mix))]
    assert drawn.count(0) == 4 * 13


@pytest.mark.parametrize("fractions, message", [([1.0], "one positive share"),
                                                ([0.5, 0.0], "one positive share"),
                                                (["a", 1], "numbers")])
def test_mixed_pairs_refuse_bad_fractions(fractions, message):
    with pytest.raises(DatasetError, match=message):
        MixedPairs([_Numbered(2, 0), _Numbered(2, 1)], fractions)


def _mixture_spec(seq_root, cache) -> dict:
    return {"type": "concat", "fractions": [0.5, 0.5], "datasets": [
        {"type": "sequences", "root": str(seq_root), "split": "all"},
        {"type": "synthetic", "num_pairs": 2, "seed_offset": 7, "noise": False,
         "cache_dir": str(cache)}]}


def test_unlabelled_part_of_a_supervised_mixture_gets_invalid_ground_truth(tmp_path):
    spec = _mixture_spec(make_sequences(tmp_path / "seq"), tmp_path / "cache")
    mix = build_dataset(spec, SIZE, flow_gt=True)
    assert isinstance(mix, MixedPairs) and isinstance(mix.parts[0], Unlabelled)
    view = TrainView(mix, seed=1, augment=StreamAugment(flow_gt=True))
    seen = {True: 0, False: 0}
    for n in range(len(mix)):
        item = view[n]
        assert item["flow"].shape == (2, *SIZE) and item["valid"].shape == SIZE
        labelled = bool(item["valid"].any())
        seen[labelled] += 1
        if not labelled:
            assert float(item["flow"].abs().max()) == 0.0
    assert seen[True] > 0 and seen[False] > 0
    # ... which the supervised loss ignores: a batch of both scores as the labelled alone
    items = [view[n] for n in range(len(mix))]
    both = [next(i for i in items if i["valid"].any()), next(i for i in items
                                                           if not i["valid"].any())]
    gt = torch.stack([i["flow"] for i in both])
    valid = torch.stack([i["valid"] for i in both])[:, None].float()
    pred = [torch.randn(2, 2, SIZE[0] >> lvl, SIZE[1] >> lvl) for lvl in range(5)]
    alone = supervised_flow_loss([p[:1] for p in pred], gt[:1], valid[:1])
    assert float(supervised_flow_loss(pred, gt, valid)) == pytest.approx(float(alone))


def test_supervised_mixture_needs_a_labelled_part(tmp_path):
    seq = make_sequences(tmp_path / "seq")
    spec = {"type": "concat", "datasets": [{"type": "sequences", "root": str(seq)}] * 2}
    with pytest.raises(DatasetError, match="at least one part with dense ground truth"):
        build_dataset(spec, SIZE, flow_gt=True)
    assert len(build_dataset(spec, SIZE)) == 2 * len(build_dataset(spec["datasets"][0], SIZE))


def test_anchored_run_trains_both_losses_on_a_mixture(tmp_path):
    cfg = tiny_config(make_sequences(tmp_path / "seq"), tensorboard=False)
    cfg["data"]["stages"] = [{"start": 0, "dataset": _mixture_spec(tmp_path / "seq",
                                                                     tmp_path / "cache")}]
    cfg["optim"].update(iters=4, batch_size=2)
    cfg["loss"] = {"stage1": 0, "supervised": {"weight": 1.0}}
    cfg["run"].update(ckpt_every=4, val_every=100, amp="none")
    run_training(resolve(cfg), tmp_path / "run")
    recs = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text()
            .splitlines() if '"loss/total"' in line]
    assert len(recs) == 4
    assert all(np.isfinite(r["loss/supervised"]) and np.isfinite(r["loss/photo"]) for r in recs)
    assert any(r["loss/supervised"] > 0 for r in recs)


def test_synthetic_pairs_through_another_camera_render_and_cache_apart(tmp_path):
    from training.datasets import SyntheticPairs

    spec = {"type": "synthetic", "num_pairs": 1, "seed_offset": 3, "noise": False,
            "cache_dir": str(tmp_path)}
    default = build_dataset(spec, SIZE, flow_gt=True)
    wide = build_dataset({**spec, "camera": {"focal_scale": 0.7, "camera_height": 2.3}},
                         SIZE, flow_gt=True)
    a, b = default[0], wide[0]
    assert isinstance(wide, SyntheticPairs) and wide.cache_dir != default.cache_dir
    assert not torch.equal(a["img1"], b["img1"]) and not np.array_equal(a["flow"], b["flow"])
    assert wide.cache_dir.name.endswith("-cam-0.7-2.3-0")
    assert len(list(wide.cache_dir.glob("*.npz"))) == 1  # cached, apart from the default's
    assert build_dataset({**spec, "camera": {"focal_scale": 1.0}}, SIZE).domain is None
    with pytest.raises(DatasetError, match="camera takes"):
        build_dataset({**spec, "camera": {"fov": 90}}, SIZE)
    with pytest.raises(DatasetError, match="colour cast"):
        build_dataset({**spec, "camera": {"color_cast": [1.0, 0.0, 1.0]}}, SIZE)
    with pytest.raises(DatasetError, match="focal scale"):
        build_dataset({**spec, "camera": {"focal_scale": 9}}, SIZE)


def test_synthetic_pairs_in_another_light_render_darker_and_cache_apart(tmp_path):
    """`camera` also takes the capture domain's light (colour cast, exposure, dusk): the
    same scene, darker and warmer, the same flow, cached apart from the daylight pairs."""
    spec = {"type": "synthetic", "num_pairs": 1, "seed_offset": 3, "noise": False,
            "cache_dir": str(tmp_path)}
    day = build_dataset({**spec, "camera": {"focal_scale": 0.7}}, SIZE, flow_gt=True)
    dusk = build_dataset({**spec, "camera": {"focal_scale": 0.7, "color_cast": [1.1, 1.0, 0.8],
                                             "exposure": 0.75, "dusk": 0.7}},
                         SIZE, flow_gt=True)
    a, b = day[0], dusk[0]
    assert dusk.cache_dir.name.endswith("-cam-0.7-1.65-0-light-1.1-1-0.8-0.75-0.7")
    assert day.cache_dir.name.endswith("-cam-0.7-1.65-0")
    assert float(b["img1"].float().mean()) < 0.8 * float(a["img1"].float().mean())
    def warmth(img):
        return float(img[0].float().mean() / img[2].float().mean())

    assert warmth(b["img1"]) > 1.2 * warmth(a["img1"])  # the warm cast
    assert np.array_equal(a["flow"], b["flow"])  # light changes pixels, not motion
    assert len(list(dusk.cache_dir.glob("*.npz"))) == 1


def test_match_appearance_moves_the_anchor_to_the_colours_of_your_frames(tmp_path):
    from training.appearance_match import AppearanceMatched, channel_stats, target_stats

    seq = make_sequences(tmp_path / "seq")
    spec = {**_mixture_spec(seq, tmp_path / "cache"), "match_appearance": True}
    plain = build_dataset(_mixture_spec(seq, tmp_path / "cache"), SIZE, flow_gt=True)
    mix = build_dataset(spec, SIZE, flow_gt=True)
    anchor, raw_anchor = mix.parts[1], plain.parts[1]
    assert isinstance(anchor, AppearanceMatched) and not isinstance(mix.parts[0],
                                                                    AppearanceMatched)
    want_mean, want_std = target_stats([plain.parts[0].dataset])
    for j in range(len(anchor)):
        got, raw = anchor[j], raw_anchor[j]
        mean, std = channel_stats([got["img1"]])
        # the first frame takes the target statistics (up to uint8 rounding / clipping) ...
        assert np.allclose(mean, want_mean, atol=2.0) and np.allclose(std, want_std, rtol=0.1)
        assert not np.allclose(channel_stats([raw["img1"]])[0], want_mean, atol=2.0)
        # ... and both frames move by the same map: where frame 1 and 2 agreed, they still do
        same = (raw["img1"] == raw["img2"]).all(dim=0)
        assert bool(same.any()) and torch.equal(got["img1"][:, same], got["img2"][:, same])
        assert np.array_equal(got["flow"], raw["flow"]) and torch.equal(got["sem1"], raw["sem1"])
    # the unlabelled frames are left alone
    assert torch.equal(mix.parts[0][0]["img1"], plain.parts[0][0]["img1"])


def test_match_appearance_needs_a_synthetic_and_another_part(tmp_path):
    seq = make_sequences(tmp_path / "seq")
    spec = {"type": "concat", "match_appearance": True,
            "datasets": [{"type": "sequences", "root": str(seq)}] * 2}
    with pytest.raises(DatasetError, match="match_appearance needs both"):
        build_dataset(spec, SIZE)
