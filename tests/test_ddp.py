"""Two-process DistributedDataParallel run on CPU (gloo) through torchrun."""

import os
import subprocess
import sys
from pathlib import Path

import torch
import yaml
from _training_data import make_sequences, tiny_config

from semarflow_core.checkpoint import load_checkpoint
from semarflow_core.model import ModelConfig, build_model

REPO = Path(__file__).resolve().parents[1]


def test_two_process_ddp_keeps_replicas_identical(tmp_path):
    data = make_sequences(tmp_path / "seq")
    cfg = tiny_config(data, ckpt_every=2, tensorboard=False)
    cfg["optim"].update(iters=2, batch_size=1)
    cfg["loss"]["stage1"] = 0
    cfg["ar"]["start"] = 0
    cfg["sem_aug"].update(start=0, cache_size=1)
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    env = dict(os.environ, OMP_NUM_THREADS="1", TQDM_DISABLE="1")
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node",
         "2", "-m", "semarflow_ros.cli", "train", str(cfg_path), "--out", str(tmp_path / "run")],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ck = tmp_path / "run" / "checkpoints"
    s0 = torch.load(ck / "state_rank0.pt", weights_only=True)
    s1 = torch.load(ck / "state_rank1.pt", weights_only=True)
    assert s0["world_size"] == s1["world_size"] == 2 and s0["iteration"] == 2
    for k in s0["model"]:
        assert torch.equal(s0["model"][k], s1["model"][k]), k
        assert torch.equal(s0["optimizer"]["state"][0]["exp_avg"],
                           s1["optimizer"]["state"][0]["exp_avg"])
    last = load_checkpoint(ck / "last.pt")  # rank 0 wrote the model checkpoint
    for k, v in last.state_dict.items():
        assert torch.equal(v, s0["model"][k])
    # the replicas trained (weights moved), each with its own augmentation generator
    torch.manual_seed(cfg["seed"])
    fresh = build_model(ModelConfig.final()).state_dict()
    changed = sum(not torch.equal(fresh[k], s0["model"][k]) for k in fresh)
    assert changed > len(fresh) // 2
    assert not torch.equal(s0["rng"]["gen"], s1["rng"]["gen"])
    assert (tmp_path / "run" / "train.log").read_text().count("world 2") == 1
