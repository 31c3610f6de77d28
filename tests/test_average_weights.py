"""training.average_weights: the mean of checkpoints (or long-run snapshots) of one model,
with its sources in the metadata; bad combinations and overwrites refused."""

import torch

from semarflow_core.checkpoint import load_checkpoint, save_checkpoint
from semarflow_core.model import ModelConfig, build_model
from training.average_weights import average_files, main


def _ckpt(path, seed, iteration, config=None):
    config = config or ModelConfig.final()
    torch.manual_seed(seed)
    state = build_model(config).state_dict()
    save_checkpoint(path, config, state, {"iteration": iteration, "input_size": [256, 832],
                                          "validation": {"x": 1.0}})
    return state


def test_mean_of_checkpoint_and_snapshot_with_sources_in_metadata(tmp_path):
    a = _ckpt(tmp_path / "a.pt", 0, 1000)
    b = _ckpt(tmp_path / "b.pt", 1, 900)
    snap_state = {k: v.half() for k, v in b.items()}
    torch.save({"version": 1, "iteration": 1100, "partial": True, "best": None,
                "model_config": ModelConfig.final().to_dict(), "model": snap_state},
               tmp_path / "model_fp16.pt")
    out = average_files([tmp_path / "a.pt", tmp_path / "model_fp16.pt"], tmp_path / "mean.pt")
    mean = load_checkpoint(out)
    for name, tensor in a.items():
        want = (tensor.float() + snap_state[name].float()) / 2
        assert torch.equal(mean.state_dict[name], want), name
    meta = mean.metadata
    assert meta["weights"] == {"mean_of_iterations": [1000, 1100]}
    assert meta["iteration"] == 1100 and meta["input_size"] == [256, 832]
    assert [s["fp16_snapshot"] for s in meta["averaged_from"]] == [False, True]
    assert "validation" not in meta  # the sources' scores are not the mean's


def test_refusals_are_one_line_errors(tmp_path, capsys):
    _ckpt(tmp_path / "a.pt", 0, 1)
    _ckpt(tmp_path / "b.pt", 1, 2)
    _ckpt(tmp_path / "base.pt", 2, 3, ModelConfig.baseline())
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    before = (tmp_path / "a.pt").read_bytes()
    cases = [
        ([str(tmp_path / "a.pt"), str(tmp_path / "b.pt"), "--out", str(tmp_path / "a.pt")],
         "is one of the sources"),
        ([str(tmp_path / "a.pt"), "--out", str(tmp_path / "m.pt")], "at least two"),
        ([str(tmp_path / "a.pt"), str(tmp_path / "base.pt"), "--out", str(tmp_path / "m.pt")],
         "cannot average"),
        ([str(tmp_path / "a.pt"), str(tmp_path / "junk.pt"), "--out", str(tmp_path / "m.pt")],
         "junk.pt"),
    ]
    for argv, text in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert text in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert (tmp_path / "a.pt").read_bytes() == before and not (tmp_path / "m.pt").exists()
    two = [str(tmp_path / "a.pt"), str(tmp_path / "b.pt"), "--out", str(tmp_path / "m.pt")]
    assert main(two) == 0
    assert main(two) == 2 and "--force" in capsys.readouterr().err
    assert main([*two, "--force"]) == 0
