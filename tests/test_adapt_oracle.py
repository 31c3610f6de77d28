"""benchmarks/adapt_domain_shift.py --oracle: the ceiling run is the adapt recipe with
labels, i.e. supervised only, on ground-truth pairs of the benchmark's own shifted domain
(its generator, camera geometry and light), validated on the held-out bags."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import adapt_domain_shift as bench  # noqa: E402

from training.config import load_config  # noqa: E402
from training.datasets import build_dataset  # noqa: E402


def _sets(cmd: list[str]) -> list[str]:
    return [cmd[i + 1] for i, a in enumerate(cmd) if a == "--set"]


def test_oracle_trains_supervised_only_on_the_shifted_domain(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["x", "--work", str(tmp_path), "--oracle",
                                      "--generator", "2", "--every", "7",
                                      "--set", "run.threads=1"])
    args = bench.parse_args()
    cmd = bench.oracle_command(args, tmp_path / "oracle", tmp_path / "start.pt",
                               tmp_path / "val")
    assert cmd[cmd.index("-m") + 1:][:2] == ["semarflow_ros.cli", "train"]
    cfg = load_config(ROOT / "training/configs/adapt.yaml", _sets(cmd))
    spec = cfg["data"]["stages"][0]["dataset"]
    assert spec["type"] == "synthetic" and spec["generator"] == 2
    assert cfg["model"]["init"] == str(tmp_path / "start.pt")
    assert cfg["data"]["val"][0]["root"] == str((tmp_path / "val").resolve())
    assert cfg["loss"]["supervised"]["weight"] == 1 and cfg["loss"]["photometric"]["weight"] == 0
    assert not cfg["ar"]["enabled"] and not cfg["sem_aug"]["enabled"]
    assert cfg["run"]["keep_every"] == 7 and cfg["run"]["threads"] == 1
    # the pairs are seen through the benchmark's camera AND light, with exact flow
    ds = build_dataset(spec, (64, 160), flow_gt=True)
    assert ds.domain == bench.domain_of(args)
    assert ds.domain.dusk == args.dusk and ds.domain.exposure == args.exposure
    assert "-light-" in ds.cache_dir.name
    item = ds[0]
    assert item["flow"].shape == (64, 160, 2) and np.isfinite(item["flow"]).all()
