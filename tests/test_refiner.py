"""The half-resolution refiner variant (`final_refined`): it starts as the model it refines,
trains alone when asked to, and leaves the released variants' configs untouched."""

from __future__ import annotations

import pytest
import torch

from semarflow_core.checkpoint import load_checkpoint, save_checkpoint
from semarflow_core.errors import InputError
from semarflow_core.model import ModelConfig, build_model
from training.run_setup import freeze_all_but, load_init_weights


def _inputs(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    img1, img2 = torch.rand(1, 3, 64, 128, generator=g), torch.rand(1, 3, 64, 128, generator=g)
    sem = torch.zeros(1, 19, 64, 128)
    sem[:, 0] = 1
    return img1, img2, sem, sem


def test_released_variant_dicts_do_not_name_the_refiner():
    for name in ("final", "baseline", "arflow"):
        assert "half_res_refiner" not in ModelConfig.from_name(name).to_dict()
    refined = ModelConfig.from_name("final_refined")
    assert refined.to_dict()["half_res_refiner"] is True
    assert ModelConfig.from_dict(refined.to_dict()) == refined
    assert refined.name == "final_refined"


def test_an_untrained_refiner_leaves_the_flow_exactly_unchanged(tmp_path):
    torch.manual_seed(0)
    base = build_model(ModelConfig.final()).eval()
    path = save_checkpoint(tmp_path / "base.pt", ModelConfig.final(), base.state_dict())
    refined = build_model(ModelConfig.final_refined())
    load_init_weights(refined, ModelConfig.final_refined(), load_checkpoint(path), path)
    refined.eval()
    with torch.no_grad():
        a = base(*_inputs(), with_backward=True)
        b = refined(*_inputs(), with_backward=True)
    for key in ("flows_fw", "flows_bw"):
        for fa, fb in zip(a[key], b[key]):
            assert torch.equal(fa, fb)
    # a trained (non-zero) output layer changes only the finest flow
    with torch.no_grad():
        refined.half_res_refiner.predict.bias.fill_(0.5)
        c = refined(*_inputs())
    assert not torch.allclose(c["flows_fw"][0], a["flows_fw"][0])
    assert torch.equal(c["flows_fw"][1], a["flows_fw"][1])


def test_init_from_another_variant_is_refused(tmp_path):
    other = build_model(ModelConfig.baseline())
    path = save_checkpoint(tmp_path / "baseline.pt", ModelConfig.baseline(), other.state_dict())
    with pytest.raises(InputError, match=r"model\.init is a"):
        load_init_weights(build_model(ModelConfig.final_refined()), ModelConfig.final_refined(),
                          load_checkpoint(path), path)


def test_train_only_the_refiner_gets_gradients():
    model = build_model(ModelConfig.final_refined())
    freeze_all_but(model, ["half_res_refiner"])
    out = model(*_inputs())["flows_fw"][0]
    out.abs().mean().backward()
    for name, p in model.named_parameters():
        if name.startswith("half_res_refiner."):
            assert p.requires_grad
        else:
            assert not p.requires_grad and p.grad is None, name
    assert model.half_res_refiner.predict.weight.grad.abs().sum() > 0
    with pytest.raises(InputError, match="no module"):
        freeze_all_but(model, ["decoder_that_does_not_exist"])


def test_refined_checkpoint_round_trip(tmp_path):
    model = build_model(ModelConfig.final_refined())
    with torch.no_grad():
        model.half_res_refiner.predict.weight.normal_()
    path = save_checkpoint(tmp_path / "r.pt", ModelConfig.final_refined(), model.state_dict())
    ckpt = load_checkpoint(path)
    assert ckpt.config == ModelConfig.final_refined()
    again = ckpt.build_model()
    with torch.no_grad():
        want = model.eval()(*_inputs())["flows_fw"][0]
        assert torch.equal(again(*_inputs())["flows_fw"][0], want)
