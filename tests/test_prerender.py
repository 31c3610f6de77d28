"""training.prerender renders exactly the pairs a run will ask for next, into its cache."""

import yaml
from _training_data import tiny_config

from training.datasets import SyntheticPairs
from training.prerender import main
from training.train_stream import TrainView


def test_prerender_fills_the_cache_in_the_runs_order(tmp_path):
    cfg = tiny_config(tmp_path / "unused")
    cfg["data"]["stages"] = [{"start": 0, "dataset": {
        "type": "synthetic", "num_pairs": 12, "seed_offset": 40, "noise": True,
        "cache_dir": str(tmp_path / "cache")}}]
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg))
    assert main([str(path), "--ahead", "3"]) == 0
    ds = SyntheticPairs((64, 128), num_pairs=12, seed_offset=40, noise=True,
                        cache_dir=tmp_path / "cache")
    view = TrainView(ds, seed=cfg["seed"] * 7919)
    wanted = {40 + view.index_of(n) for n in range(3)}
    cached = {int(p.name.split("_")[0]) for p in ds.cache_dir.glob("*.npz")}
    assert cached == wanted


def test_prerender_refuses_a_dataset_without_cache(tmp_path, capsys):
    cfg = tiny_config(tmp_path / "seq")
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg))
    assert main([str(path)]) == 2
    assert "error:" in capsys.readouterr().err
