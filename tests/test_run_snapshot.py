"""A long run carried between working stretches: snapshot (fp16 weights + logs) and
continuation on the same schedule."""

import json

import pytest
import torch
import yaml
from _training_data import make_sequences, tiny_config

from semarflow_core.errors import InputError
from training.config import resolve
from training.run_snapshot import main, restore_snapshot, save_snapshot
from training.schedule import lr_at
from training.trainer import run_training


def _records(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_snapshot_is_small_and_the_run_continues_on_its_schedule(tmp_path):
    cfg = resolve(tiny_config(make_sequences(tmp_path / "seq"), tensorboard=False))
    run = tmp_path / "run"
    run_training(cfg, run, max_iters=3)
    snap = save_snapshot(run, tmp_path / "carried")
    assert snap.stat().st_size < 6 * 2**20
    assert {p.name for p in (tmp_path / "carried").iterdir()} >= {
        "model_fp16.pt", "config.yaml", "metrics.jsonl", "train.log"}
    loaded = torch.load(snap, weights_only=True)
    assert all(v.dtype == torch.float16 for v in loaded["model"].values()
               if v.is_floating_point())

    again = tmp_path / "again"
    assert restore_snapshot(tmp_path / "carried", again) == 3
    run_training(None, resume=again, max_iters=6, overrides=["run.log_every=1"])
    # a config change at resume is kept in the run's config and said in its log
    assert "resumed at iteration 3 with --set run.log_every=1" in (again / "train.log").read_text()
    assert yaml.safe_load((again / "config.yaml").read_text())["run"]["log_every"] == 1
    recs = [r for r in _records(again) if "lr" in r]
    its = [r["iteration"] for r in recs]
    assert its == sorted(its) and its[-1] == 6 and its.count(3) == 1  # continued, not restarted
    for r in recs:  # the learning rate follows the one schedule: no restart at 3
        want = lr_at(r["iteration"] - 1, cfg["optim"]["lr"], 6)
        assert r["lr"] == pytest.approx(want, rel=1e-4, abs=1e-8)  # logs keep 8 decimals
    with pytest.raises(InputError, match="exists"):
        restore_snapshot(tmp_path / "carried", again)


def test_snapshot_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["save", str(tmp_path / "nope"), str(tmp_path / "dest")]) == 2
    assert main(["restore", str(tmp_path / "nope"), str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 2 and "Traceback" not in err
