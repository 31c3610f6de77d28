"""`semarflow adapt` end to end on tiny bags: bags in, best.pt out, node / infer load it,
a second run continues, a finished run says so, other bags are refused."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest

from semarflow_core.checkpoint import load_checkpoint
from semarflow_ros.cli import main

SIZE = "64x128"
FAST = ["--set", "data.size=[64,128]", "--set", "data.crop=null", "--set", "optim.batch_size=1",
        "--set", "run.val_every=1", "--set", "sem_aug.cache_size=4", "--no-progress"]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("adapt")
    paths = []
    for seed in range(3):  # a shifted domain: longer lens, higher camera, dusk
        p = root / f"drive{seed}"
        assert main(["synth", "--bag", str(p), "--length", "3", "--seed", str(seed), "--size",
                     SIZE, "--focal-scale", "1.2", "--camera-height", "2.0", "--dusk", "0.6",
                     "--no-progress"]) == 0
        paths.append(p)
    return root, paths


@pytest.fixture(scope="module")
def adapted(bags):
    root, paths = bags
    run = root / "run"
    rc = main(["adapt", *map(str, paths), "--out", str(run), "--max-iters", "2", *FAST])
    assert rc == 0
    return run, paths


def _validations(run):
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()
            if '"validation"' in line]


def test_bags_in_best_checkpoint_out_with_nogt_and_gt_scores(adapted):
    run, _ = adapted
    # one bag of three held out (--val-fraction 0.2), converted like bag2dataset
    train = json.loads((run / "data" / "train" / "meta.json").read_text())
    val = json.loads((run / "data" / "val" / "meta.json").read_text())
    assert len(train["sequences"]) == 2 and len(val["sequences"]) == 1
    seq = val["sequences"][0]
    assert sorted(p.name for p in (run / "data" / "val" / seq / "flow_gt").iterdir()) == [
        "000001.png", "000002.png"]  # ground truth of both held-out pairs, from the bag
    vals = _validations(run)
    assert [v["iteration"] for v in vals] == [0, 1, 2]  # the starting model is scored too
    for v in vals:
        res = v["validation"]
        assert 0 < res["own_val/census_fb"] < 1 and 0 < res["own_val/fb_pass"] <= 1
        assert res["own_val/gt_pairs"] == 2 and res["own_val/EPE_all"] > 0
    best = load_checkpoint(run / "checkpoints" / "best.pt")
    scores = [v["validation"]["own_val/hidden_epe"] for v in vals]
    assert all(s >= 0 for s in scores)
    assert best.metadata["best"] == {"own_val/hidden_epe": min(scores)}
    assert best.metadata["iteration"] == int(np.argmin(scores))
    cfg = (run / "config.yaml").read_text()
    assert "semarflow_synth.pt" in cfg and "hidden_epe" in cfg  # fine-tuned the bundled model
    assert any((run / "tb").iterdir())


def test_infer_and_flow_node_load_the_result(adapted, tmp_path):
    import cv2

    from semarflow_core.flow_io import read_flow

    run, _ = adapted
    best = run / "checkpoints" / "best.pt"
    frames = sorted((run / "data" / "val").glob("*/image/*.png"))
    sems = sorted((run / "data" / "val").glob("*/semantic/*.png"))
    out = tmp_path / "f.flo"
    assert main(["infer", str(frames[0]), str(frames[1]), str(sems[0]), str(sems[1]),
                 "--out", str(out), "--checkpoint", str(best)]) == 0
    flow, _ = read_flow(out)
    assert flow.shape == (*cv2.imread(str(frames[0])).shape[:2], 2)

    from node_helpers import pick_domain_id, start_node

    log = tmp_path / "node.log"
    # no input size given: the node runs the model at its training size (64 x 128 here)
    node = start_node(pick_domain_id(), log, ["-p", f"checkpoint:={best}"])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and "ready:" not in log.read_text():
            assert node.poll() is None, log.read_text()
            time.sleep(0.2)
        assert re.search(r"ready:.*\b64x128\b", log.read_text()), log.read_text()
    finally:
        node.terminate()
        node.wait(10)


def test_rerun_continues_then_says_finished_and_refuses_other_bags(adapted, capsys):
    run, paths = adapted
    capsys.readouterr()
    assert main(["adapt", *map(str, paths), "--out", str(run), "--max-iters", "3",
                 "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "already converted" in out and "continuing at iteration 2 of 3" in out
    log = (run / "train.log").read_text()
    assert "# start at iteration 2 / 3" in log and log.count("# start at iteration 0") == 1
    assert [v["iteration"] for v in _validations(run)] == [0, 1, 2, 3]
    assert load_checkpoint(run / "checkpoints" / "last.pt").metadata["iteration"] == 3
    assert main(["adapt", *map(str, paths), "--out", str(run), "--max-iters", "3",
                 "--no-progress"]) == 0
    assert "finished at iteration 3 of 3" in capsys.readouterr().out
    # other bags into the same run: one line, exit 2, nothing touched
    assert main(["adapt", str(paths[0]), "--out", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other bags" in err[0]
    assert main(["adapt", str(paths[0]), "--out", str(run / "data"), "--no-progress"]) == 2
    assert "not an adapt run" in capsys.readouterr().err
    # a bag that does not open, or RUN inside a bag: refused before RUN is created
    fresh = run.parent / "fresh"
    assert main(["adapt", str(paths[0]), str(run.parent / "nope"), "--out", str(fresh)]) == 2
    assert main(["adapt", str(paths[0]), "--out", str(paths[0] / "run")]) == 2
    assert "inside the input" in capsys.readouterr().err
    assert main(["adapt", str(paths[0]), "--semantic-topic", "/seg", "--out", str(fresh)]) == 2
    assert "/seg" in capsys.readouterr().err
    assert not fresh.exists() and not (paths[0] / "run").exists()


def test_train_runs_the_same_recipe_with_overrides(adapted, tmp_path, monkeypatch):
    """`semarflow train training/configs/adapt.yaml` (from the repository root, as the docs
    show: model.init is relative to it) with the data roots set by --set."""
    from pathlib import Path

    run, _ = adapted
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    out = tmp_path / "train_run"
    assert main(["train", "training/configs/adapt.yaml", "--out", str(out), "--max-iters", "1",
                 "--set", f"data.stages.0.dataset.root={run / 'data' / 'train'}",
                 "--set", f"data.val.0.root={run / 'data' / 'val'}", *FAST[:-1],
                 "--set", "run.progress=false"]) == 0
    vals = _validations(out)
    assert [v["iteration"] for v in vals] == [0, 1]
    assert "own_val/census_fb" in vals[-1]["validation"]
    assert (out / "checkpoints" / "best.pt").is_file()


def test_anchored_recipe_mixes_the_bags_with_synthetic_ground_truth(bags, tmp_path,
                                                                     monkeypatch):
    """--config adapt_anchored.yaml: adapt points the mixture's `sequences` part at the
    converted bags and renders the synthetic anchor into the user's cache."""
    import yaml

    from semarflow_ros.commands.adapt import RECIPE

    _, paths = bags
    monkeypatch.delenv("SEMARFLOW_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    run = tmp_path / "anchored"
    assert main(["adapt", *map(str, paths), "--out", str(run), "--max-iters", "2",
                 "--config", str(RECIPE.with_name("adapt_anchored.yaml")), *FAST,
                 "--set", "data.stages.0.dataset.datasets.1.num_pairs=2",
                 "--set", "run.log_every=1"]) == 0
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    own, synth = cfg["data"]["stages"][0]["dataset"]["datasets"]
    assert own["root"] == str((run / "data" / "train").resolve())
    assert synth["cache_dir"] == str(tmp_path / "xdg" / "semarflow" / "synth")
    assert len(list((tmp_path / "xdg" / "semarflow" / "synth").rglob("*.npz"))) >= 1
    recs = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()
            if '"loss/total"' in line]
    assert len(recs) == 2 and all("loss/supervised" in r and "loss/photo" in r for r in recs)
    scores = [v["validation"]["own_val/hidden_epe"] for v in _validations(run)]
    assert len(scores) == 3 and all(s >= 0 for s in scores)  # the start and both iterations
    best = load_checkpoint(run / "checkpoints" / "best.pt")
    assert best.metadata["best"] == {"own_val/hidden_epe": min(scores)}


def test_distill_recipe_teaches_from_the_starting_checkpoint(bags, tmp_path):
    """--config adapt_distill.yaml: the frozen teacher is the model adapt starts from
    (model.init = the checkpoint), and the distillation term is trained and logged."""
    import yaml

    from semarflow_core.estimator import DEFAULT_CHECKPOINT
    from semarflow_ros.commands.adapt import RECIPE

    _, paths = bags
    run = tmp_path / "distilled"
    assert main(["adapt", *map(str, paths), "--out", str(run), "--max-iters", "2",
                 "--config", str(RECIPE.with_name("adapt_distill.yaml")), *FAST,
                 "--set", "run.log_every=1"]) == 0
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["loss"]["distill"]["weight"] == 0.1
    assert cfg["optim"]["lr"][1]["lr"] == 3.0e-5
    assert Path(cfg["model"]["init"]).resolve() == Path(DEFAULT_CHECKPOINT).resolve()
    recs = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()
            if '"loss/total"' in line]
    assert len(recs) == 2 and all(r["loss/distill"] >= 0 for r in recs)
    assert (run / "checkpoints" / "best.pt").is_file()


def test_recipe_paths_find_the_bags_part_wherever_it_stands_in_the_mixture(tmp_path,
                                                                          monkeypatch):
    from semarflow_core.errors import InputError
    from semarflow_ros.commands.adapt import _recipe_paths, synth_cache_dir

    monkeypatch.setenv("SEMARFLOW_CACHE", str(tmp_path / "cache"))
    synth, seqs = {"type": "synthetic"}, {"type": "sequences", "root": "x"}
    cfg = {"data": {"stages": [{"dataset": {"type": "concat", "datasets": [synth, seqs]}}]}}
    train, val = tmp_path / "train", tmp_path / "val"
    assert _recipe_paths(cfg, train, val) == [
        f"data.stages.0.dataset.datasets.0.cache_dir={tmp_path / 'cache' / 'synth'}",
        f"data.stages.0.dataset.datasets.1.root={train.resolve()}",
        f"data.val.0.root={val.resolve()}"]
    assert synth_cache_dir() == tmp_path / "cache" / "synth"
    cfg["data"]["stages"][0]["dataset"]["datasets"] = [synth]
    with pytest.raises(InputError, match="no 'sequences' part"):
        _recipe_paths(cfg, train, val)
