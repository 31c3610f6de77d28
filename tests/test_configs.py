"""Every training config the repository ships (training/configs/ and the finished studies in
experiments/) resolves the way `semarflow train` resolves it, and the ablation pairs differ
only in what they ablate (equal budget)."""
from __future__ import annotations

from pathlib import Path

import pytest

from semarflow_core.model.config import ModelConfig
from training.config import load_config

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "training" / "configs"
EXPERIMENTS = REPO / "experiments"
SHIPPED = sorted(CONFIGS.glob("*.yaml")) + sorted(EXPERIMENTS.glob("*/*.yaml"))


def test_configs_are_found() -> None:
    assert len(list(CONFIGS.glob("*.yaml"))) > 25
    assert len(list(EXPERIMENTS.glob("*/*.yaml"))) >= 10


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_config_resolves(path: Path) -> None:
    cfg = load_config(path)
    ModelConfig.from_name(cfg["model"]["variant"])
    init = cfg["model"]["init"]
    if init and str(init).startswith("semarflow_core/"):  # a file the repository ships
        assert (REPO / init).is_file(), init


def _without(cfg: dict, *keys: str) -> dict:
    out = dict(cfg)
    for key in keys:
        out.pop(key)
    return out


def test_recipe_ablation_rows_share_their_budget() -> None:
    final = load_config(EXPERIMENTS / "recipe_ablation" / "synth_recipe_ablation_final.yaml")
    baseline = load_config(EXPERIMENTS / "recipe_ablation" /
                           "synth_recipe_ablation_baseline.yaml")
    assert ModelConfig.from_name(final["model"]["variant"]).uses_semantics
    assert not ModelConfig.from_name(baseline["model"]["variant"]).uses_semantics
    assert final["model"]["init"] is None and baseline["model"]["init"] is None
    assert final["sem_aug"]["enabled"] and not baseline["sem_aug"]["enabled"]
    assert _without(final, "name", "model", "sem_aug") == _without(baseline, "name", "model",
                                                                   "sem_aug")
