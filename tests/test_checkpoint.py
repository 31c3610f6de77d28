"""Checkpoints: round trip, rejection of bad / truncated / malicious files, and conversion
of released checkpoints (state dicts generated from the release's tensor layout)."""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

import pytest
import torch

from semarflow_core.checkpoint import (
    Checkpoint,
    convert_official,
    detect_variant,
    load_checkpoint,
    save_checkpoint,
)
from semarflow_core.errors import CheckpointError
from semarflow_core.model import ModelConfig, build_model

LAYOUT = json.loads((Path(__file__).parent / "data" / "official_checkpoint_layout.json")
                    .read_text())["variants"]


def _official_file(path: Path, variant: str, **edits) -> dict:
    sd = {k: torch.randn(s) for k, s in LAYOUT[variant]["tensors"].items()}
    for name, value in edits.items():
        if value is None:
            del sd[name]
        else:
            sd[name] = value
    torch.save({"state_dict": sd, "epoch": 3, "iter": 150000, "best_error": 2.1,
                "optimizer_dict": {"state": {}, "param_groups": [{"lr": 1e-4}]}}, path)
    return sd


def test_round_trip(tmp_path):
    cfg = ModelConfig.final()
    model = build_model(cfg)
    meta = {"trained_on": "synth", "iterations": 12, "metrics": {"EPE_all": 1.5}}
    save_checkpoint(tmp_path / "m.pt", cfg, model.state_dict(), meta)
    ckpt = load_checkpoint(tmp_path / "m.pt")
    assert isinstance(ckpt, Checkpoint) and ckpt.config == cfg and ckpt.metadata == meta
    for k, v in model.state_dict().items():
        assert torch.equal(ckpt.state_dict[k], v)
    assert ckpt.build_model().num_parameters() == 2_646_164
    assert not list(tmp_path.glob(".*tmp*"))  # atomic write left no temp file


def test_save_rejects_state_dict_of_other_variant(tmp_path):
    with pytest.raises(CheckpointError, match="sem_convs"):
        save_checkpoint(tmp_path / "m.pt", ModelConfig.final(),
                        build_model(ModelConfig.baseline()).state_dict(), {})
    assert not (tmp_path / "m.pt").exists()


def test_missing_truncated_and_foreign_files(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    cfg = ModelConfig.arflow()
    save_checkpoint(tmp_path / "m.pt", cfg, build_model(cfg).state_dict(), {})
    data = (tmp_path / "m.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(tmp_path / "cut.pt")
    (tmp_path / "text.pt").write_text("hello, not a checkpoint\n")
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "text.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a semarflow checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    _official_file(tmp_path / "official.pth.tar", "final")
    with pytest.raises(CheckpointError, match="import-official"):
        load_checkpoint(tmp_path / "official.pth.tar")


class _Evil:
    """Unpickling this would create a marker file (code execution)."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.mark.parametrize("loader", [load_checkpoint, convert_official])
def test_malicious_pickle_is_rejected_without_running_code(tmp_path, loader):
    marker = tmp_path / "pwned"
    # a torch zip archive and bare pickle streams (protocol 2 reaches the GLOBAL opcode,
    # protocol 4 is refused earlier by its framing)
    torch.save({"format": "semarflow-checkpoint", "x": _Evil(str(marker))}, tmp_path / "a.pt")
    for name, protocol in (("b.pt", 2), ("c.pt", 4)):
        with open(tmp_path / name, "wb") as fh:
            pickle.dump({"state_dict": _Evil(str(marker))}, fh, protocol=protocol)
    for name in ("a.pt", "b.pt"):
        with pytest.raises(CheckpointError, match="refusing to load"):
            loader(tmp_path / name)
    with pytest.raises(CheckpointError, match="nothing was executed"):
        loader(tmp_path / "c.pt")
    assert not marker.exists()
    # the same payload does run code when unpickled without protection: the test is real
    with open(tmp_path / "b.pt", "rb") as fh:
        pickle.load(fh)
    assert marker.exists()


@pytest.mark.parametrize("variant", ["final", "baseline", "arflow"])
def test_convert_official_detects_variant(tmp_path, variant):
    sd = _official_file(tmp_path / "model_ckpt.pth.tar", variant)
    ckpt = convert_official(tmp_path / "model_ckpt.pth.tar")
    assert ckpt.config == ModelConfig.from_name(variant)
    assert ckpt.metadata["source"] == "official" and ckpt.metadata["iter"] == 150000
    model = ckpt.build_model()  # strict load
    assert torch.equal(model.state_dict()["conv_1x1.0.0.weight"], sd["conv_1x1.0.0.weight"])


def test_convert_official_reports_mismatching_tensors_by_name(tmp_path):
    _official_file(tmp_path / "bad.pth.tar", "final",
                   **{"flow_estimators.conv3.0.weight": torch.randn(96, 200, 3, 3),
                      "context_networks.flow_head.2.0.bias": None})
    with pytest.raises(CheckpointError) as err:
        convert_official(tmp_path / "bad.pth.tar")
    msg = str(err.value)
    assert "flow_estimators.conv3.0.weight" in msg and "(96, 200, 3, 3)" in msg
    assert "context_networks.flow_head.2.0.bias" in msg and "missing" in msg


def test_detect_variant_encoder_depth():
    for k in (1, 2, 4):
        cfg = ModelConfig(sem_enc_layers=k, learned_upsampler=False)
        assert detect_variant(build_model(cfg).state_dict()) == cfg
