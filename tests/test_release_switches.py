"""The release switches as configs use them (docs/method.md, the "Release:" paragraphs):
every paper config selects the release's value, the synthetic and adapt recipes this
code's; every "Release:" paragraph names its switches; a bad value is one InputError;
`semarflow train --dry-run` shows each key's source; a short run with every switch at the
release's value trains. The numbers against the release are in test_release_equivalence.py."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from training.config import load_config
from training.release_switches import SWITCHES, behaviour

REPO = Path(__file__).resolve().parent.parent

CONFIGS = REPO / "training" / "configs"
PAPER = sorted([*CONFIGS.glob("kitti_*.yaml"), *CONFIGS.glob("cityscapes_*.yaml"),
                CONFIGS / "base_kitti_release.yaml", CONFIGS / "base_cityscapes.yaml"])
OURS = sorted([CONFIGS / "base_kitti.yaml", *CONFIGS.glob("synth_*.yaml"),
               *CONFIGS.glob("adapt*.yaml")])


@pytest.mark.parametrize("path", PAPER, ids=[p.stem for p in PAPER])
def test_every_paper_config_selects_the_release(path: Path) -> None:
    cfg = load_config(path)
    assert set(behaviour(cfg).values()) == {"release"}
    if path.stem.startswith("cityscapes") or path.stem == "base_cityscapes":
        assert [p["type"] for p in cfg["optim"]["lr"]] == ["onecycle"]
    else:
        stage_b = cfg["data"]["stages"][1]["dataset"]
        assert [(d["year"], d["splits"]) for d in stage_b["datasets"]] == [
            (2015, ["training"]), (2012, ["training"])]


@pytest.mark.parametrize("path", OURS, ids=[p.stem for p in OURS])
def test_synthetic_and_adapt_recipes_keep_this_codes_behaviour(path: Path) -> None:
    assert set(behaviour(load_config(path)).values()) == {"this code"}


def test_every_release_paragraph_names_its_switches() -> None:
    text = (REPO / "docs" / "method.md").read_text()
    paragraphs = [p for p in text.split("\n\n") if p.startswith("**Release:**")]
    assert len(paragraphs) == 7
    named = set()
    for p in paragraphs:
        keys = set(re.findall(r"`([a-z_]+\.[a-z_0-9]+)`", p)) & {s.key for s in SWITCHES}
        assert keys, p[:60]
        named |= keys
    assert named == {s.key for s in SWITCHES}


def test_dry_run_prints_every_key_with_its_source_and_creates_nothing(tmp_path, capsys,
                                                                      monkeypatch) -> None:
    from semarflow_ros.cli import main

    monkeypatch.chdir(REPO)
    out = tmp_path / "run"
    rc = main(["train", "training/configs/kitti_final.yaml", "--dry-run", "--out", str(out),
               "--set", "optim.batch_size=2"])
    text = capsys.readouterr().out
    assert rc == 0 and not out.exists()
    lines = text.splitlines()
    assert "optim.batch_size: 2  # --set" in lines
    assert "optim.eps: 1e-07  # training/configs/base_kitti_release.yaml" in lines
    assert 'model.variant: "final"  # training/configs/kitti_final.yaml' in lines
    assert "ar.start: 50000  # training/configs/base_kitti.yaml" in lines
    assert "run.deterministic: false  # default" in lines
    for sw in SWITCHES:
        assert any(line.startswith(f"# {sw.key}: ") and "= release" in line for line in lines)


@pytest.mark.parametrize("override", ["ar.flow_l1=half", "sem_aug.frame2_blend=blurred",
                                      "optim.eps=0", "ar.noise_std=-0.1",
                                      "sem_aug.cache_size=2"])
def test_a_bad_switch_value_is_one_input_error(override: str) -> None:
    from semarflow_core.errors import InputError

    with pytest.raises(InputError, match=override.split("=")[0].replace("cache_size",
                                                                        "entry_draw")):
        load_config(CONFIGS / "kitti_final.yaml", [override])


def test_a_short_run_with_every_release_switch_trains(tmp_path) -> None:
    """The switches wired through the trainer: two data stages (a new Adam at the second),
    the AR pass with soft one-hot labels, the third pass with jittered background and the
    soft blend; every term finite and computed."""
    import json

    from _training_data import make_sequences, tiny_config

    from training.config import resolve
    from training.trainer import run_training

    data = make_sequences(tmp_path / "seq", n_seq=1, n_frames=3)
    cfg = tiny_config(data, ckpt_every=100, val_every=100, tensorboard=False, amp="none")
    stage = cfg["data"]["stages"][0]
    cfg["data"]["stages"] = [stage, {"start": 2, "dataset": stage["dataset"]}]
    cfg["optim"].update(iters=4, lr=[{"start": 0, "type": "constant", "lr": 1e-4}])
    cfg["ar"]["start"], cfg["sem_aug"]["start"] = 1, 1
    for sw in SWITCHES:
        section, key = sw.key.split(".")
        cfg.setdefault(section, {})[key] = sw.release
    run_training(resolve(cfg), out=tmp_path / "run")
    logs = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    last = [r for r in logs if "loss/total" in r][-1]
    assert last["iteration"] == 4 and {"loss/ar", "loss/aug"} <= set(last)
    state = torch.load(tmp_path / "run" / "checkpoints" / "state_rank0.pt", weights_only=True)
    steps = {float(v["step"]) for v in state["optimizer"]["state"].values()}
    assert steps == {2.0}  # Adam rebuilt at the stage switch (iteration 2 of 4)
    assert len(state["optimizer"]["param_groups"]) == 3

