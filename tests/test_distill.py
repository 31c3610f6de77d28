"""Distillation from the frozen starting model (loss.distill): what the unsupervised terms
cannot see (occluded pixels) is held to the flow of the model the run started from."""

from __future__ import annotations

import copy
import json

import pytest
import torch
from _training_data import make_sequences, tiny_config

from semarflow_core.errors import InputError
from training.config import resolve
from training.losses import distill_loss
from training.trainer import run_training


def test_distill_loss_counts_only_occluded_pixels_unless_told_all():
    teacher = torch.zeros(1, 2, 4, 4)
    visible = torch.ones(1, 1, 4, 4)
    visible[..., :2] = 0  # the left half of frame 1 is occluded
    flow = teacher.clone()
    flow[:, 0, :, 2:] = 5.0  # differs on visible pixels only
    assert float(distill_loss(flow, teacher, visible, "occluded")) == 0.0
    assert float(distill_loss(flow, teacher, visible, "all")) == pytest.approx(2.5)
    flow[:, 1, :, :2] = -3.0  # and on occluded ones
    assert float(distill_loss(flow, teacher, visible, "occluded")) == pytest.approx(3.0)
    with pytest.raises(ValueError, match="region"):
        distill_loss(flow, teacher, visible, "visible")


def _records(run) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()
            if '"loss/total"' in line]


def test_distilled_run_starts_at_its_teacher_and_is_held_to_it(tmp_path):
    seq = make_sequences(tmp_path / "seq")
    base = tiny_config(seq, tensorboard=False)
    base["optim"].update(iters=1)
    base["run"].update(ckpt_every=1, val_every=100, amp="none")
    run_training(resolve(copy.deepcopy(base)), tmp_path / "start")
    start = tmp_path / "start" / "checkpoints" / "last.pt"

    cfg = copy.deepcopy(base)
    cfg["model"] = {"init": str(start)}
    cfg["optim"].update(iters=4, lr=[{"start": 0, "type": "constant", "lr": 1e-3}])
    cfg["loss"] = {"stage1": 0, "distill": {"weight": 1.0, "region": "all"}}
    cfg["ar"] = {"start": 100}
    cfg["sem_aug"] = {"start": 100}
    run_training(resolve(cfg), tmp_path / "run")
    recs = _records(tmp_path / "run")
    assert len(recs) == 4 and all("loss/distill" in r for r in recs)
    # the student starts as its teacher; the photometric term moves it away, the
    # distillation term is what pulls it back
    assert recs[0]["loss/distill"] < 1e-4
    assert any(r["loss/distill"] > 1e-4 for r in recs[1:])


def test_distill_needs_a_starting_model_and_a_known_region(tmp_path):
    cfg = tiny_config(make_sequences(tmp_path / "seq"), tensorboard=False)
    cfg["loss"] = {"stage1": 0, "distill": {"weight": 1.0}}
    with pytest.raises(InputError, match=r"loss\.distill needs model\.init"):
        run_training(resolve(copy.deepcopy(cfg)), tmp_path / "run")
    cfg["loss"]["distill"]["region"] = "visible"
    with pytest.raises(InputError, match=r"loss\.distill\.region"):
        resolve(cfg)
