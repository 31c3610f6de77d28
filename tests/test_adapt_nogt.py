"""Validation without ground truth (training.nogt_validation)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from semarflow_core.dataset_layout import SequenceLayout
from semarflow_core.flow_io import write_kitti_png
from semarflow_core.model import ModelConfig, build_model, one_hot_labels
from training.nogt_validation import (
    NoGTSequences,
    build_nogt_dataset,
    evaluate_nogt,
    gt_flow_path,
    hidden_match_sums,
    hide_patches,
    pair_score,
    scored_indices,
)


def _textured(h: int = 48, w: int = 80, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(1, 3, h // 4, w // 4, generator=g)
    return torch.nn.functional.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)


def test_census_on_passing_pixels_ranks_flows_and_the_check_rejects_inconsistent_ones():
    img1 = _textured()
    d = 3
    img2 = torch.roll(img1, shifts=d, dims=-1)  # content moves d px to the right
    ones = torch.ones(1, 1, *img1.shape[-2:])
    true_fw, true_bw = torch.cat([ones * d, ones * 0]), torch.cat([ones * -d, ones * 0])
    true_fw, true_bw = true_fw.view(1, 2, *img1.shape[-2:]), true_bw.view(1, 2, *img1.shape[-2:])
    zero = torch.zeros_like(true_fw)

    c, p, n = pair_score(img1, img2, true_fw, true_bw)
    exact = c / p
    assert p / n > 0.9  # all but the strip that leaves the frame pass
    c0, p0, n0 = pair_score(img1, img2, zero, zero)
    assert p0 == n0  # zero flow is trivially consistent ...
    assert c0 / p0 > 5 * exact + 0.05  # ... but explains the second frame badly
    # forward and backward flow that disagree fail the check almost everywhere
    _, pbad, nbad = pair_score(img1, img2, true_fw, true_fw)
    assert pbad / nbad < 0.05


def _sequences(root, size=(64, 128)):
    """Two 3-frame sequences of random texture moving 2 px right per frame; 'b' is val
    with ground truth for its pairs."""
    import cv2

    lay = SequenceLayout(root)
    h, w = size
    base = (_textured(h, w + 8, seed=1)[0].permute(1, 2, 0).numpy() * 255).astype(np.uint8)
    for seq in ("a", "b"):
        rows = []
        for i in range(3):
            img = np.ascontiguousarray(base[:, 8 - 2 * i: 8 - 2 * i + w])
            frame = f"{i:06d}"
            lay.image_path(seq, frame).parent.mkdir(parents=True, exist_ok=True)
            lay.semantic_path(seq, frame).parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(lay.image_path(seq, frame)), img[..., ::-1])
            cv2.imwrite(str(lay.semantic_path(seq, frame)), np.zeros((h, w), np.uint8))
            rows.append((frame, i * 100_000_000))
            if seq == "b" and i > 0:
                path = gt_flow_path(lay.image_path(seq, frame))
                path.parent.mkdir(parents=True, exist_ok=True)
                flow = np.zeros((h, w, 2), np.float32)
                flow[..., 0] = 2.0
                write_kitti_png(path, flow, np.ones((h, w), bool))
        lay.write_index(seq, rows)
    lay.write_meta({"sequences": ["a", "b"], "split": {"train": ["a"], "val": ["b"]}})
    return root


def test_nogt_dataset_and_evaluation_with_ground_truth_beside(tmp_path):
    root = _sequences(tmp_path / "data")
    ds = build_nogt_dataset({"type": "sequences_nogt", "root": str(root)}, (64, 128))
    assert isinstance(ds, NoGTSequences) and ds.ground_truth is False
    assert len(ds) == 2 and "flow" in ds[0] and ds[0]["flow"].shape == (64, 128, 2)
    train = NoGTSequences({"root": str(root), "split": "train"}, (64, 128))
    assert len(train) == 2 and "flow" not in train[0]  # no ground truth for 'a'
    torch.manual_seed(0)
    model = build_model(ModelConfig.from_name("final"))
    res = evaluate_nogt(model, ds, torch.device("cpu"), one_hot_labels)
    assert set(res) == {"census_fb", "fb_pass", "hidden_epe", "pairs", "EPE_all", "Fl_all",
                        "gt_pairs"}
    assert res["hidden_epe"] >= 0.0
    assert res["pairs"] == 2 and res["gt_pairs"] == 2
    assert 0.0 <= res["fb_pass"] <= 1.0 and res["census_fb"] >= 0.0
    # a random network predicts ~no motion: EPE is about the true 2 px
    assert res["EPE_all"] == pytest.approx(2.0, abs=1.0)
    # without a ground-truth directory the same pairs get the no-GT score only
    res_t = evaluate_nogt(model, train, torch.device("cpu"), one_hot_labels, limit=1)
    assert "EPE_all" not in res_t and res_t["pairs"] == 1


def test_scored_indices_spread_over_the_set():
    assert scored_indices(5, 0) == [0, 1, 2, 3, 4]
    assert scored_indices(100, 3) == [0, 50, 99]  # linspace 0, 49.5, 99 rounded
    assert scored_indices(2, 8) == [0, 1]


def test_hidden_patches_cover_frame_two_with_its_own_content_reproducibly():
    img2, sem2 = _textured(50, 80, seed=2), torch.randint(0, 19, (1, 50, 80))
    a, sa, cov = hide_patches(img2, sem2, seed=5)
    b, _, cov_b = hide_patches(img2, sem2, seed=5)
    assert torch.equal(a, b) and torch.equal(cov, cov_b)  # the same for every model scored
    assert not torch.equal(hide_patches(img2, sem2, seed=6)[2], cov)
    inside = cov[0, 0].bool()
    assert 0 < inside.float().mean() <= 4 / 40 + 1e-6  # 4 patches of 1/5 x 1/8
    assert torch.equal(a[..., ~inside], img2[..., ~inside])  # only the patches change
    assert not torch.equal(a[..., inside], img2[..., inside])
    assert torch.equal(sa[0][~inside], sem2[0][~inside])


def test_hidden_epe_measures_the_flow_change_where_the_match_is_covered():
    h, w = 40, 64
    flow = torch.zeros(1, 2, h, w)
    flow[:, 0] = 4.0  # every pixel matches 4 px to the right
    covered = torch.zeros(1, 1, h, w)
    covered[..., 10:20, 24:40] = 1.0
    passing = torch.ones(1, 1, h, w)
    same, n = hidden_match_sums(flow, flow.clone(), passing, covered)
    assert same == 0.0 and n == pytest.approx(10 * 16, abs=10)  # frame-1 x in [20, 36)
    moved = flow.clone()
    moved[:, 1] += 3.0  # under the patches the flow now points 3 px down
    d, m = hidden_match_sums(flow, moved, passing, covered)
    assert d / m == pytest.approx(3.0)
    # pixels failing the forward-backward check are not scored
    assert hidden_match_sums(flow, moved, torch.zeros_like(passing), covered)[1] == 0.0
