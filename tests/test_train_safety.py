"""Training never destroys a run nor trains on misread labels (issue 14,
docs/data_safety.md): `train --out EXISTING_RUN` is refused (or, with --force, the old run
is moved aside intact); a labelId map read as trainIds is refused with the file's name."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml
from _training_data import make_sequences, tiny_config

from semarflow_core.errors import DatasetError
from semarflow_ros.cli import main
from training.datasets import read_labels, sequences


def _iterations(run: Path) -> list[int]:
    return [json.loads(line)["iteration"] for line in
            (run / "metrics.jsonl").read_text().splitlines() if "loss/total" in line]


def _snapshot(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*"))
            if p.is_file()}


def test_train_into_an_existing_run_is_refused_or_moves_it_aside(tmp_path, capsys):
    data = make_sequences(tmp_path / "seq", n_seq=1, n_frames=3)
    cfg = tiny_config(data, tensorboard=False)
    cfg["optim"]["iters"] = 2
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    threads = torch.get_num_threads()
    try:
        assert main(["train", str(cfg_path), "--out", str(run)]) == 0
        capsys.readouterr()
        before = _snapshot(run)
        assert _iterations(run) == [1, 2]
        # a second run into it: refused, pointing to --resume; not one byte changed
        assert main(["train", str(cfg_path), "--out", str(run)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"--resume {run}" in err and "--force" in err
        assert _snapshot(run) == before
        # --force: the old run moves to run.old-1 intact, the new one starts clean
        assert main(["train", str(cfg_path), "--out", str(run), "--force"]) == 0
        assert f"moved the earlier run in {run} to {run}.old-1" in capsys.readouterr().err
    finally:
        torch.set_num_threads(threads)
    assert _snapshot(tmp_path / "run.old-1") == before
    its = _iterations(run)
    assert its == sorted(set(its)) == [1, 2]  # strictly increasing: nothing appended


def test_train_refuses_force_with_resume(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path), "--force"]) == 2
    assert "--force" in capsys.readouterr().err


def _labels(path: Path, values: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), values)
    return path


def test_read_labels_refuses_labelid_maps_read_as_trainids(tmp_path):
    lid = np.full((8, 12), 7, np.uint8)  # road, as a Cityscapes labelId
    lid[:3] = 23  # sky
    lid[5:, :4] = 26  # car
    path = _labels(tmp_path / "sem" / "000000.png", lid)
    with pytest.raises(DatasetError, match=r"000000\.png: .*labelId map: use label_format: "
                                           r"labelid"):
        read_labels(path)
    train_ids = read_labels(path, "labelid")
    assert train_ids[0, 0] == 10 and train_ids[7, 0] == 13 and train_ids[4, 8] == 0
    with pytest.raises(DatasetError, match="labelid range"):  # no labelId either
        read_labels(_labels(tmp_path / "bad.png", np.full((4, 4), 200, np.uint8)), "labelid")
    with pytest.raises(DatasetError, match="channels"):
        read_labels(_labels(tmp_path / "rgb.png", np.zeros((4, 4, 3), np.uint8)))


def test_training_on_labelid_sequences_stops_with_the_file_name(tmp_path, capsys):
    data = make_sequences(tmp_path / "seq", n_seq=1, n_frames=2)
    sem = data / "seq0" / "semantic" / "000001.png"
    lid = cv2.imread(str(sem), cv2.IMREAD_UNCHANGED)
    lid[lid == 10] = 23  # the sky of this map written as a labelId
    cv2.imwrite(str(sem), lid)
    ds = sequences({"root": str(data), "split": "all"}, (64, 128), "required")
    with pytest.raises(DatasetError, match=r"seq0/semantic/000001\.png"):
        ds[0]
    cfg = tiny_config(data, tensorboard=False)
    cfg["optim"]["iters"] = 1
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    threads = torch.get_num_threads()
    try:
        assert main(["train", str(cfg_path), "--out", str(tmp_path / "run")]) == 2
    finally:
        torch.set_num_threads(threads)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "000001.png" in err and "labelid" in err
