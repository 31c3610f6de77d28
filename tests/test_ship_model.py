"""training.ship_model: the bundled model's provenance names every phase and its signal."""

import pytest
import yaml

from semarflow_core.checkpoint import load_checkpoint
from semarflow_core.estimator import DEFAULT_CHECKPOINT
from training.ship_model import _inherited_phases, trained_on


def _phase(run: str, supervised: float, generator: int | None) -> dict:
    ds = {"type": "synthetic"} if generator is None else {"type": "synthetic",
                                                          "generator": generator}
    return {"run": run, "config": {"loss": {"supervised": {"weight": supervised}},
                                   "data": {"stages": [{"dataset": ds}]}},
            "train_data": [{"first_seed": 0, "pairs": 10, "type": "synthetic",
                            **({} if generator is None else {"generator": generator})}]}


def test_trained_on_names_generators_and_supervised_phases():
    unsup = [_phase("p1", 0.0, None), _phase("p2", 0.0, 1)]
    assert trained_on(unsup) == ("procedural street scenes (training.synth, generator 1), "
                                 "unsupervised (the paper's passes)")
    both = [*unsup, _phase("gen2", 1.0, 2)]
    text = trained_on(both)
    assert "generator 1 and 2" in text
    assert "supervised multi-scale EPE on the generator's exact flow in gen2" in text
    assert "p1" not in text.split("flow in")[1]


def test_phases_of_the_starting_checkpoint_come_first(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump({"model": {"init": str(DEFAULT_CHECKPOINT)}}))
    inherited = _inherited_phases(run)
    assert inherited == load_checkpoint(DEFAULT_CHECKPOINT).metadata["phases"]
    assert inherited and all("config" in p for p in inherited)
    (run / "config.yaml").write_text(yaml.safe_dump({"model": {"init": str(tmp_path / "x.pt")}}))
    with pytest.raises(SystemExit, match="cannot be recorded"):
        _inherited_phases(run)
    (run / "config.yaml").write_text(yaml.safe_dump({"model": {"variant": "final"}}))
    assert _inherited_phases(run) == []
