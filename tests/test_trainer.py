"""Tests of the trainer: schedule, learning, checkpoints, exact resume after SIGKILL, CLI."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest
import torch
import yaml
from _training_data import make_benchmark, make_sequences, tiny_config

from semarflow_core.checkpoint import load_checkpoint
from semarflow_core.errors import InputError
from training.config import load_config, resolve
from training.schedule import lr_at
from training.trainer import run_training

REPO = Path(__file__).resolve().parents[1]


def _losses(run_dir: Path) -> dict[int, float]:
    out = {}
    for line in (run_dir / "metrics.jsonl").read_text().splitlines():
        rec = json.loads(line)
        if "loss/total" in rec:
            out[rec["iteration"]] = rec["loss/total"]
    return out


def test_lr_schedule_matches_torch_onecycle():
    phases = [{"start": 0, "type": "constant", "lr": 2e-4},
              {"start": 100, "type": "onecycle", "max_lr": 4e-4, "pct_start": 0.05}]
    opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
    ref = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=4e-4, total_steps=200,
                                              pct_start=0.05, anneal_strategy="linear",
                                              cycle_momentum=False)
    for step in range(200):
        assert abs(lr_at(100 + step, phases, 300) - opt.param_groups[0]["lr"]) < 1e-12
        opt.step()
        ref.step()
    assert lr_at(50, phases, 300) == 2e-4


def test_config_base_overrides_and_unknown_keys(tmp_path):
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(tiny_config(tmp_path / "d")))
    (tmp_path / "child.yaml").write_text("base: base.yaml\noptim: {batch_size: 3}\n")
    cfg = load_config(tmp_path / "child.yaml", ["optim.iters=9", "data.stages.0.start=0",
                                                "sem_aug.vehicles=false"])
    assert cfg["optim"]["batch_size"] == 3 and cfg["optim"]["iters"] == 9
    assert cfg["sem_aug"]["vehicles"] is False and cfg["loss"]["stage1"] == 2
    assert cfg["ar"]["zoom"] == [1.0, 1.4]  # default filled in
    with pytest.raises(InputError, match=r"optim\.itres"):
        load_config(tmp_path / "child.yaml", ["optim.itres=9"])
    with pytest.raises(InputError, match="multiples of 64"):
        load_config(tmp_path / "child.yaml", ["data.size=[60, 128]"])


def test_short_run_lowers_photometric_loss(tmp_path):
    data = make_sequences(tmp_path / "seq", n_seq=1, n_frames=2)
    cfg = tiny_config(data, ckpt_every=100, val_every=100)
    cfg["data"].update(hflip=False, swap=False)
    cfg["optim"].update(iters=10, batch_size=1,
                        lr=[{"start": 0, "type": "constant", "lr": 2e-4}])
    cfg["loss"]["stage1"] = 1000
    cfg["ar"]["enabled"] = False
    cfg["sem_aug"]["enabled"] = False
    run_training(resolve(cfg), out=tmp_path / "run")
    losses = [v for _, v in sorted(_losses(tmp_path / "run").items())]
    assert len(losses) == 10
    assert sum(losses[-3:]) / 3 < 0.8 * sum(losses[:3]) / 3


def _check_outputs(run: Path, result: dict, iters: int) -> None:
    assert result["iteration"] == iters and "bench/EPE_all" in result["validation"]
    for name in ("config.yaml", "train.log", "metrics.jsonl", "checkpoints/last.pt",
                 "checkpoints/best.pt", "checkpoints/state_rank0.pt"):
        assert (run / name).is_file(), name
    assert any(p.name.startswith("events.out.tfevents") for p in (run / "tb").iterdir())
    ck = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ck.config.name == "final" and ck.metadata["iteration"] == iters
    assert ck.build_model() is not None
    recs = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    last = next(r for r in recs if r.get("iteration") == iters and "loss/total" in r)
    assert {"loss/photo", "loss/ar", "loss/aug", "lr", "time/first_pass", "time/ar_pass",
            "time/sem_pass", "time/backward"} <= set(last)
    assert any("validation" in r for r in recs)
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["optim"]["iters"] == iters and saved["data"]["size"] == [64, 128]


def _cli(args, **kw):
    env = dict(os.environ, OMP_NUM_THREADS="1", TQDM_DISABLE="1")
    return subprocess.Popen([sys.executable, "-m", "semarflow_ros.cli", "train", *args],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def test_resume_after_sigkill_matches_uninterrupted_run(tmp_path):
    """A run killed (SIGKILL) after a checkpoint and resumed reproduces the losses of an
    uninterrupted run; the uninterrupted one (in-process) also checks the run outputs."""
    data = make_sequences(tmp_path / "seq")
    bench = make_benchmark(tmp_path / "bench", n_pairs=1)
    iters = 7
    cfg = tiny_config(data, bench, ckpt_every=3, val_every=1000)
    cfg["optim"].update(iters=iters, batch_size=1)
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    killed = _cli([str(cfg_path), "--out", str(tmp_path / "b"), "--max-iters", "1000"])
    threads = torch.get_num_threads()
    try:
        result = run_training(load_config(cfg_path), out=tmp_path / "ref")
    finally:
        torch.set_num_threads(threads)
    _check_outputs(tmp_path / "ref", result, iters)
    state = tmp_path / "b" / "checkpoints" / "state_rank0.pt"
    deadline = time.time() + 120
    while not state.exists() and time.time() < deadline and killed.poll() is None:
        time.sleep(0.02)
    assert state.exists(), killed.communicate()[1]
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    saved_it = torch.load(state, weights_only=True)["iteration"]
    assert 3 <= saved_it < iters
    res = _cli(["--resume", str(tmp_path / "b"), "--max-iters", str(iters)])
    _, err = res.communicate()
    assert res.returncode == 0, err
    a, b = _losses(tmp_path / "ref"), _losses(tmp_path / "b")
    assert len(a) == iters
    for it in range(saved_it + 1, iters + 1):
        assert b[it] == pytest.approx(a[it], rel=1e-6, abs=1e-7), (it, a, b)


def _logged_iterations(run_dir: Path) -> list[int]:
    path = run_dir / "metrics.jsonl"
    return sorted(_losses(run_dir)) if path.exists() else []


def test_sigterm_to_the_process_group_saves_the_last_iteration_and_resumes_exactly(tmp_path):
    """`pkill -f` first (SIGTERM to the DataLoader worker alone: it keeps serving), then a
    scheduler's SIGTERM to the whole group while no periodic checkpoint is near: the
    trainer finishes the iteration, saves it, says how to resume and exits 143 without a
    traceback; the resumed run matches an uninterrupted one."""
    data = make_sequences(tmp_path / "seq")
    cfg = tiny_config(data, ckpt_every=1000, val_every=1000)
    cfg["data"]["workers"] = 1
    cfg["optim"].update(iters=200, batch_size=1)
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    run = tmp_path / "b"
    proc = _cli([str(cfg_path), "--out", str(run)], start_new_session=True)
    deadline = time.time() + 120
    while len(_logged_iterations(run)) < 2 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, proc.communicate()[1]
    (worker,) = psutil.Process(proc.pid).children()
    worker.send_signal(signal.SIGTERM)
    seen = len(_logged_iterations(run))
    while len(_logged_iterations(run)) < seen + 2 and time.time() < deadline:
        assert proc.poll() is None, proc.communicate()[1]  # a dead worker ends the run
        time.sleep(0.02)
    assert worker.is_running()
    os.killpg(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err and "DataLoader worker" not in err, err
    assert "SIGTERM: stopped after iteration" in err and f"--resume {run}" in err, err
    stopped_at = torch.load(run / "checkpoints" / "state_rank0.pt", weights_only=True)["iteration"]
    assert stopped_at == _logged_iterations(run)[-1] and 2 <= stopped_at < 200
    assert "# SIGTERM: stopped after iteration" in (run / "train.log").read_text()

    until = stopped_at + 2
    res = _cli(["--resume", str(run), "--max-iters", str(until)])
    _, err = res.communicate(timeout=120)
    assert res.returncode == 0, err
    threads = torch.get_num_threads()
    try:
        run_training(load_config(cfg_path), out=tmp_path / "ref", max_iters=until)
    finally:
        torch.set_num_threads(threads)
    a, b = _losses(tmp_path / "ref"), _losses(run)
    for it in range(1, until + 1):
        assert b[it] == pytest.approx(a[it], rel=1e-6, abs=1e-7), (it, a, b)


def test_a_second_ctrl_c_stops_at_once(tmp_path):
    """Ctrl-C waits for the iteration to end; pressed again it stops mid-iteration (exit
    130, one line), keeping only the periodic checkpoints."""
    data = make_sequences(tmp_path / "seq", n_seq=1, n_frames=2)
    cfg = tiny_config(data, ckpt_every=1000, val_every=1000)
    cfg["optim"].update(iters=50, batch_size=1)
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    code = textwrap.dedent(f"""
        import signal, sys, time
        # Ctrl-C as in a terminal, even when the runner ignores SIGINT (a `nohup ... &`
        # job): the trainer leaves an ignored SIGINT ignored, on purpose
        signal.signal(signal.SIGINT, signal.default_int_handler)
        import training.trainer as t
        step = t.Trainer.step
        def slow_step(self, batch):  # the third iteration takes minutes
            if self.iteration == 2:
                print("slow", file=sys.stderr, flush=True)
                time.sleep(300)
            return step(self, batch)
        t.Trainer.step = slow_step
        from semarflow_ros.cli import main
        sys.exit(main(["train", {str(cfg_path)!r}, "--out", {str(tmp_path / "r")!r}]))
    """)
    env = dict(os.environ, OMP_NUM_THREADS="1", TQDM_DISABLE="1", PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=env, text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert proc.stderr.readline().strip() == "slow"
    proc.send_signal(signal.SIGINT)
    # waiting for the acknowledgement, not a fixed time: two signals delivered before the
    # child runs again would arrive as one (POSIX signals do not queue)
    assert proc.stderr.readline() == "\n"
    assert "SIGINT: stopping after this iteration" in proc.stderr.readline()
    time.sleep(0.5)
    assert proc.poll() is None  # the first Ctrl-C waits for the iteration
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err, err
    assert not (tmp_path / "r" / "checkpoints" / "state_rank0.pt").exists()


def test_cli_errors_are_one_line(tmp_path, capsys):
    from semarflow_ros.cli import main

    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(tiny_config(tmp_path / "nowhere")))
    assert main(["train", str(cfg_path), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "nowhere" in err and "meta.json" in err and err.count("\n") == 1
    assert main(["train", str(cfg_path), "--set", "optim.bogus=1"]) == 2
    assert "optim.bogus" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path / "not_a_run")]) == 2
    assert "config.yaml" in capsys.readouterr().err


def test_model_init_starts_from_checkpoint_weights(tmp_path):
    data = make_sequences(tmp_path / "seq", n_seq=1, n_frames=2)
    first = tiny_config(data)
    first["optim"]["iters"] = 2
    run_training(resolve(first), out=tmp_path / "a")
    trained = load_checkpoint(tmp_path / "a" / "checkpoints" / "last.pt")
    second = tiny_config(data)
    second["optim"]["iters"] = 1
    second["optim"]["lr"] = [{"start": 0, "type": "constant", "lr": 0.0}]  # weights unchanged
    second["model"] = {"init": str(tmp_path / "a" / "checkpoints" / "last.pt")}
    run_training(resolve(second), out=tmp_path / "b")
    after = load_checkpoint(tmp_path / "b" / "checkpoints" / "last.pt")
    for name, tensor in trained.state_dict.items():
        assert torch.equal(tensor, after.state_dict[name]), name
    wrong = tiny_config(data)
    wrong["model"] = {"variant": "arflow", "init": str(tmp_path / "a" / "checkpoints" / "last.pt")}
    with pytest.raises(InputError, match=r"model\.init"):
        run_training(resolve(wrong), out=tmp_path / "c")
