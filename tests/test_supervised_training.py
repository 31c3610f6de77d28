"""Supervised pre-training on synthetic ground truth, load-time augmentation (scale, crop,
photometric, blank label maps) and `run.amp: auto`."""

import json

import numpy as np
import pytest
import torch
import yaml
from _training_data import make_sequences, tiny_config

from semarflow_core.cpu_features import cpu_flags, cpu_has_fast_bf16
from semarflow_core.errors import DatasetError, InputError
from training.config import resolve
from training.losses import PWC_LEVEL_WEIGHTS, supervised_flow_loss
from training.pair_augment import (
    FramePhotometrics,
    blank_semantics,
    hflip,
    photometric_pair,
    scale_and_crop,
)
from training.run_setup import resolve_amp
from training.train_stream import StreamAugment, TrainView
from training.trainer import run_training


def _pyramid(flow: torch.Tensor, levels: int = 5) -> list[torch.Tensor]:
    """Network-style outputs: level l at 1 / 2^l resolution in its own pixel units."""
    return [torch.nn.functional.avg_pool2d(flow, 2**lvl) / 2**lvl if lvl else flow
            for lvl in range(levels)]


def test_supervised_loss_zero_for_exact_flow_and_pwc_weighting_for_zero_flow():
    gt = torch.zeros(2, 2, 64, 128)
    gt[:, 0], gt[:, 1] = 4.0, -2.0
    valid = torch.ones(2, 1, 64, 128)
    exact = supervised_flow_loss(_pyramid(gt), gt, valid, norm="epe")
    assert float(exact) < 1e-3
    zero = supervised_flow_loss(_pyramid(torch.zeros_like(gt)), gt, valid, norm="epe")
    # per-pixel-mean weights of PWC-Net's per-level sums: 1, 1/2, 1/4, 1/4, 1/4
    rel = sum(w / PWC_LEVEL_WEIGHTS[0] / 4**lvl for lvl, w in enumerate(PWC_LEVEL_WEIGHTS))
    assert rel == pytest.approx(2.25)
    assert float(zero) == pytest.approx(20**0.5 * rel, rel=1e-4)


def test_supervised_loss_ignores_invalid_pixels():
    gt = torch.full((1, 2, 64, 64), 1.0)
    valid = torch.ones(1, 1, 64, 64)
    valid[..., :32] = 0
    pred = _pyramid(gt.clone())
    base = supervised_flow_loss(pred, gt, valid)
    gt_bad = gt.clone()
    gt_bad[..., :32] = 500.0  # garbage where invalid
    assert float(supervised_flow_loss(pred, gt_bad, valid)) == pytest.approx(float(base))
    with pytest.raises(ValueError, match="norm"):
        supervised_flow_loss(pred, gt, valid, norm="l3")


def _item(h: int = 64, w: int = 128) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    flow = torch.zeros(2, h, w)
    flow[0], flow[1] = 3.0, -1.0
    return {"img1": torch.randint(0, 256, (3, h, w), dtype=torch.uint8, generator=g),
            "img2": torch.randint(0, 256, (3, h, w), dtype=torch.uint8, generator=g),
            "sem1": torch.full((h, w), 13, dtype=torch.uint8),
            "sem2": torch.full((h, w), 0, dtype=torch.uint8),
            "flow": flow, "valid": torch.ones(h, w, dtype=torch.bool)}


def test_scale_scales_flow_values_and_crop_keeps_them():
    out = scale_and_crop(_item(), None, (2.0, 2.0), np.random.default_rng(0))
    assert out["img1"].shape == (3, 128, 256) and out["sem1"].shape == (128, 256)
    assert torch.allclose(out["flow"][0], torch.tensor(6.0))
    assert torch.allclose(out["flow"][1], torch.tensor(-2.0))
    assert set(out["sem1"].unique().tolist()) == {13}  # nearest: no mixed labels
    crop = scale_and_crop(_item(), (64, 64), (1.0, 1.0), np.random.default_rng(1))
    assert crop["img1"].shape == (3, 64, 64) and crop["flow"].shape == (2, 64, 64)
    assert torch.allclose(crop["flow"][0], torch.tensor(3.0))
    # a crop larger than the scaled frame scales the frame up first
    small = scale_and_crop(_item(), (64, 192), (0.5, 0.5), np.random.default_rng(2))
    assert small["img1"].shape == (3, 64, 192)
    assert torch.allclose(small["flow"][0], torch.tensor(4.5))


def test_hflip_negates_u_and_blank_semantics_ignores_all():
    item = _item()
    f = hflip(item)
    assert torch.equal(f["img1"], item["img1"].flip(-1))
    assert torch.allclose(f["flow"][0], torch.tensor(-3.0))
    assert torch.allclose(f["flow"][1], torch.tensor(-1.0))
    b = blank_semantics(item)
    assert int(b["sem1"].min()) == 255 and int(b["sem2"].max()) == 255


def test_photometric_pair_is_deterministic_and_grey_when_asked():
    item = _item()
    cfg = FramePhotometrics(enabled=True, gray_p=1.0, jpeg_p=1.0, blur_p=1.0)
    a = photometric_pair(item["img1"], item["img2"], cfg, np.random.default_rng(5))
    b = photometric_pair(item["img1"], item["img2"], cfg, np.random.default_rng(5))
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    assert a[0].dtype == torch.uint8 and a[0].shape == item["img1"].shape
    assert not torch.equal(a[0], item["img1"])
    # grey frames: three equal channels (up to JPEG chroma rounding)
    assert (a[0][0].int() - a[0][1].int()).abs().max() <= 3


class _GTPairs(torch.utils.data.Dataset):
    def __len__(self):
        return 4

    def __getitem__(self, i):
        it = _item()
        return {**{k: it[k] for k in ("img1", "img2", "sem1", "sem2")},
                "flow": it["flow"].permute(1, 2, 0).numpy(), "valid_occ": it["valid"].numpy()}


def test_train_view_with_ground_truth_never_swaps_and_is_reproducible():
    aug = StreamAugment(crop=(64, 64), scale=(0.9, 1.2), blank_semantics=0.5,
                        photometric=FramePhotometrics(enabled=True), flow_gt=True)
    view, again = TrainView(_GTPairs(), seed=3, augment=aug), TrainView(_GTPairs(), 3,
                                                                         augment=aug)
    blanks = 0
    for n in range(24):
        a, b = view[n], again[n]
        assert all(torch.equal(a[k], b[k]) for k in a)
        assert a["img1"].shape == (3, 64, 64) and a["flow"].shape == (2, 64, 64)
        # frame 1 is always the dataset's frame 1: its label map is car (13) unless blanked
        assert set(a["sem1"].unique().tolist()) <= {13, 255}
        assert float(a["flow"][1].mean()) < 0  # v keeps its sign (a flip negates only u)
        blanks += int(a["sem1"].min()) == 255
    assert 4 <= blanks <= 20


def test_supervised_config_needs_a_dataset_with_ground_truth(tmp_path):
    cfg = resolve(tiny_config(make_sequences(tmp_path / "seq"),
                              tensorboard=False) | {"loss": {"stage1": 2,
                                                             "supervised": {"weight": 1.0}}})
    with pytest.raises(DatasetError, match=r"loss\.supervised"):
        run_training(cfg, tmp_path / "run")


@pytest.mark.parametrize("override, message", [
    ("data.crop=[60, 64]", "data.crop"),
    ("data.crop=[128, 256]", "larger than data.size"),
    ("data.scale=[1.2, 0.8]", "data.scale"),
    ("data.blank_semantics=2", "blank_semantics"),
    ("loss.supervised.stop=0", "loss.supervised.stop"),
    ("loss.supervised.norm=l2", "norm"),
    ("run.amp=fp8", "run.amp"),
])
def test_config_rejects_bad_augmentation_and_loss_terms(tmp_path, override, message):
    base = tiny_config(tmp_path / "seq")
    with pytest.raises(InputError, match=message):
        resolve(base, [override])


def test_supervised_only_run_on_synthetic_pairs_learns(tmp_path):
    cfg = tiny_config(tmp_path / "unused", tensorboard=False)
    cfg["data"].update(stages=[{"start": 0, "dataset": {
        "type": "synthetic", "num_pairs": 1, "seed_offset": 7, "noise": False,
        "cache_dir": str(tmp_path / "cache")}}], hflip=False, crop=[64, 64], scale=[1.0, 1.0])
    cfg["optim"].update(iters=8, lr=[{"start": 0, "type": "constant", "lr": 1e-3}])
    cfg["loss"] = {"stage1": 0, "photometric": {"weight": 0.0},
                   "supervised": {"weight": 1.0, "norm": "epe"}}
    cfg["ar"] = {"enabled": False}
    cfg["sem_aug"] = {"enabled": False}
    cfg["run"].update(ckpt_every=8, val_every=100, amp="none")
    (tmp_path / "cfg.yaml").write_text(yaml.safe_dump(cfg))
    run_training(resolve(cfg), tmp_path / "run")
    recs = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text()
            .splitlines()]
    recs = [r for r in recs if "loss/supervised" in r]
    assert len(recs) == 8 and all("loss/photo" not in r for r in recs)
    assert recs[-1]["loss/supervised"] < recs[0]["loss/supervised"]
    assert "train/epe" in recs[0]
    # trained on 64 x 64 crops of 64 x 128 frames: the checkpoint recommends the frame size
    from semarflow_core.checkpoint import load_checkpoint

    meta = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt").metadata
    assert meta["input_size"] == [64, 128]


def test_amp_auto_is_bf16_only_on_cpus_with_native_bf16():
    cpu = torch.device("cpu")
    assert resolve_amp("auto", cpu) == ("bf16" if cpu_has_fast_bf16() else "none")
    assert resolve_amp("none", cpu) == "none" and resolve_amp("bf16", cpu) == "bf16"
    assert resolve_amp("auto", torch.device("cuda")) == "none"
    assert "amx_bf16" in cpu_flags("processor : 0\nflags : fpu sse amx_bf16 avx512f\n")
    assert cpu_flags("no flags here") == set()
