"""benchmarks/ablation_synth.sh refuses bad input before it starts hours of training."""
from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "benchmarks" / "ablation_synth.sh"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)


def test_unknown_option_is_refused() -> None:
    result = _run("--bogus")
    assert result.returncode == 2
    assert "unknown option --bogus" in result.stderr


def test_missing_synth_val_is_refused(tmp_path: Path) -> None:
    result = _run(str(tmp_path / "runs"), str(tmp_path / "no-synth-val"))
    assert result.returncode == 2
    assert "synth-val not found" in result.stderr
    assert not (tmp_path / "runs").exists()


def test_missing_variant_config_is_refused(tmp_path: Path) -> None:
    result = _run("--configs", "experiments/recipe_ablation/", "--prefix",
                  "synth_recipe_ablation", "--variants", "final,enc",
                  str(tmp_path / "runs"), str(tmp_path))
    assert result.returncode == 2
    assert "no config experiments/recipe_ablation/synth_recipe_ablation_enc.yaml" in result.stderr
    assert "synth_recipe_ablation_final" not in result.stderr  # that one exists there
    assert not (tmp_path / "runs").exists()


def test_default_config_folder_is_training_configs(tmp_path: Path) -> None:
    result = _run("--variants", "final,nope", str(tmp_path / "runs"), str(tmp_path))
    assert result.returncode == 2
    assert "no config training/configs/synth_ablation_nope.yaml" in result.stderr


def test_missing_kitti_folder_is_refused(tmp_path: Path) -> None:
    result = _run("--kitti", str(tmp_path / "nope"), str(tmp_path / "runs"), str(tmp_path))
    assert result.returncode == 2
    assert "KITTI folder not found" in result.stderr
