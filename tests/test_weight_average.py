"""The moving average of the weights (optim.ema_decay): the recurrence, what is exported
and validated, exact resume, and what a long-run snapshot carries."""

import json
from contextlib import nullcontext

import pytest
import torch
from _training_data import make_benchmark, make_sequences, tiny_config

from semarflow_core.checkpoint import load_checkpoint
from semarflow_core.errors import InputError
from semarflow_core.model import one_hot_labels
from training.config import resolve
from training.run_snapshot import save_snapshot
from training.trainer import run_training
from training.validation import build_val_set, evaluate_sets
from training.weight_average import WeightEMA


def test_recurrence_first_update_copies_then_decays():
    net = torch.nn.Linear(2, 1)
    ema = WeightEMA(net, 0.75)
    seen = []
    for value in (1.0, 3.0, -1.0):
        with torch.no_grad():
            net.weight.fill_(value)
        ema.update(net)
        seen.append(value)
    want = seen[0]
    for w in seen[1:]:
        want = 0.75 * want + 0.25 * w
    assert torch.allclose(ema.module.weight, torch.full_like(net.weight, want))
    assert ema.updates == 3
    assert not torch.equal(ema.module.weight, net.weight)  # the trained weights untouched


def _ema_config(tmp_path, decay=0.5):
    cfg = tiny_config(make_sequences(tmp_path / "seq"), make_benchmark(tmp_path / "bench",
                                                                      n_pairs=1),
                      ckpt_every=2, val_every=2, tensorboard=False)
    cfg["optim"].update(iters=4, ema_decay=decay)
    # fp32, so that re-scoring the exported weights below (fp32) reproduces the logged
    # validation to 1e-5; the default `auto` validates in bf16 on CPUs with native bf16
    cfg["run"]["amp"] = "none"
    return resolve(cfg)


def test_average_is_exported_validated_and_resumed_exactly(tmp_path):
    cfg = _ema_config(tmp_path)
    run_training(cfg, tmp_path / "ref")
    ckpts = tmp_path / "ref" / "checkpoints"
    state = torch.load(ckpts / "state_rank0.pt", weights_only=True)
    last = load_checkpoint(ckpts / "last.pt")
    assert last.metadata["weights"] == {"ema_decay": 0.5, "ema_updates": 4}
    for name, tensor in last.state_dict.items():  # last.pt holds the average ...
        assert torch.equal(tensor, state["ema"][f"module.{name}"]), name
    assert any(not torch.equal(t, state["model"][n])  # ... not the trained weights
               for n, t in last.state_dict.items())
    # validation scored the exported (averaged) weights: re-scoring last.pt's weights on
    # the same set gives the validation logged at the last step, the trained ones do not
    logged = [json.loads(line) for line in (tmp_path / "ref" / "metrics.jsonl").read_text()
              .splitlines() if '"validation"' in line][-1]
    assert logged["iteration"] == 4
    spec = {k: v for k, v in cfg["data"]["val"][0].items() if k != "name"}
    val_sets = [("bench", build_val_set(spec, tuple(cfg["data"]["size"])))]

    def rescored(state):
        model = last.build_model()
        model.load_state_dict(state)
        return evaluate_sets(model, val_sets, torch.device("cpu"), nullcontext, one_hot_labels)

    key = "bench/EPE_all"
    assert rescored(last.state_dict)[key] == pytest.approx(logged["validation"][key], rel=1e-5)
    assert rescored(state["model"])[key] != pytest.approx(logged["validation"][key], rel=1e-5)

    # stopped at 2 and resumed: the same average at 4 as the uninterrupted run
    run_training(cfg, tmp_path / "cut", max_iters=2)
    run_training(None, resume=tmp_path / "cut", max_iters=4)
    again = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")
    for name, tensor in last.state_dict.items():
        torch.testing.assert_close(again.state_dict[name], tensor, rtol=1e-6, atol=1e-7)


def test_snapshot_carries_the_average(tmp_path):
    cfg = _ema_config(tmp_path)
    run_training(cfg, tmp_path / "run", max_iters=2)
    snap = torch.load(save_snapshot(tmp_path / "run", tmp_path / "carried"), weights_only=True)
    last = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert snap["weights"] == "ema"
    for name, tensor in last.state_dict.items():
        assert torch.equal(snap["model"][name], tensor.half()), name


def test_decay_out_of_range_is_a_config_error(tmp_path):
    with pytest.raises(InputError, match="ema_decay"):
        _ema_config(tmp_path, decay=1.0)
