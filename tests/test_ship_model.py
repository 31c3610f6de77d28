"""training.ship_model: the bundled model's provenance names every phase and its signal."""

import pytest
import yaml

from semarflow_core.checkpoint import load_checkpoint
from semarflow_core.estimator import DEFAULT_CHECKPOINT
from training.ship_model import _inherited_phases, config_changes, trained_on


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
    assert "generators 1 and 2" in text
    assert "generators 1, 2 and 3" in trained_on([*both, _phase("gen3", 1.0, 3)])
    # a run that switched generator at a resume: its config names only the last one
    switched = _phase("long", 1.0, 3)
    switched["config_changes"] = ["iteration 800 with --set data.stages.0.dataset.generator=2",
                                  "iteration 3200 with --set run.threads=1"]
    assert "generators 1, 2 and 3" in trained_on([*unsup, switched])
    assert "supervised multi-scale EPE on the generator's exact flow in gen2" in text
    assert "p1" not in text.split("flow in")[1]
    assert "moving average" not in text
    both[-1]["weights"] = {"ema_decay": 0.995, "ema_updates": 300}
    assert trained_on(both).endswith("moving average (decay 0.995, a window of about 200 "
                                     "iterations) kept over the last 300 iterations of gen2")
    both[-1]["weights"] = {"mean_of_iterations": [1000, 1100]}
    assert trained_on(both).endswith("the mean of gen2's weights at iterations 1000 and 1100")


def test_config_changes_at_resumes_are_recorded(tmp_path):
    log = tmp_path / "train.log"
    log.write_text("# start at iteration 0 / 9\nit 1 loss=1\n"
                   "# resumed at iteration 800 with --set data.stages.0.dataset.generator=2\n"
                   "# start at iteration 800 / 9\n# resumed at iteration 900\n"
                   "# resumed at iteration 1200 with --set optim.ema_decay=0.995\n")
    assert config_changes(log) == ["iteration 800 with --set data.stages.0.dataset.generator=2",
                                   "iteration 1200 with --set optim.ema_decay=0.995"]
    assert config_changes(tmp_path / "none.log") == []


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


def test_an_earlier_shipping_of_the_same_run_gives_the_phases_before_it(tmp_path):
    """The bundled file replaced the run's start (`model.init`): shipping its last run again
    inherits the phases before that run, as from the real start, which is not kept."""
    from semarflow_core.checkpoint import save_checkpoint

    bundled = load_checkpoint(DEFAULT_CHECKPOINT)
    phases = bundled.metadata["phases"]
    run = tmp_path / phases[-1]["run"]  # the bundled model's last run, shipped again later
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump({"model": {"init": str(DEFAULT_CHECKPOINT)}}))
    assert _inherited_phases(run, shipped_runs=(run.name,)) == phases[:-1]
    # the run recorded with another run after it: not an earlier shipping of it -> refused
    later = save_checkpoint(tmp_path / "later.pt", bundled.config, bundled.state_dict,
                            {"phases": [*phases, {"run": "fine_tune", "config": {}}]})
    with pytest.raises(SystemExit, match="followed by other runs"):
        _inherited_phases(run, later, (run.name,))
    start = tmp_path / "start.pt"  # the checkpoint that run really started from
    save_checkpoint(start, bundled.config, bundled.state_dict, {"phases": phases[:-1]})
    assert _inherited_phases(run, start, (run.name,)) == phases[:-1]


def test_stored_weights_are_fp16_and_load_back_as_the_fp32_model(tmp_path):
    import torch

    from semarflow_core.checkpoint import save_checkpoint
    from training.ship_model import stored_weights

    ckpt = load_checkpoint(DEFAULT_CHECKPOINT)
    half = stored_weights(ckpt.state_dict, fp16=True)
    assert all(v.dtype == torch.float16 for v in half.values() if v.is_floating_point())
    assert stored_weights(ckpt.state_dict) is ckpt.state_dict
    path = save_checkpoint(tmp_path / "m.pt", ckpt.config, half, ckpt.metadata)
    model = load_checkpoint(path).build_model()
    p = next(model.parameters())
    assert p.dtype == torch.float32
    ref = ckpt.build_model()
    for (name, a), b in zip(model.state_dict().items(), ref.state_dict().values()):
        assert torch.allclose(a, b.half().float()), name
