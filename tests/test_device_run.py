"""benchmarks/device_run.py, the prepared GPU script: its CPU dry run with the packages a
GPU machine lacks hidden, the round trip of what it returns into the long run, its CPU
reference flows, the YAML stand-in, and the training stream it feeds the trainer."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "device_run.py"
SNAPSHOT = REPO / "snapshots" / "long_run"
sys.path.insert(0, str(REPO))

from benchmarks.device_kit import reference, stretch, yaml_compat  # noqa: E402

# what the GPU machine may not have: nothing the script imports may need them
HIDDEN = ("rclpy", "rosbags", "mcap", "openvino", "onnxruntime", "tensorboard", "yaml",
          "tqdm")
# an import of a hidden package fails as a missing one does (find_spec still answers, for
# torch._dynamo, which only looks the names up)
BLOCKER = textwrap.dedent(f"""
    import importlib.abc, importlib.machinery, runpy, sys
    class Missing(importlib.abc.Loader):
        def create_module(self, spec):
            raise ModuleNotFoundError(f"No module named {{spec.name!r}} (hidden: not on the "
                                      "GPU machine)", name=spec.name)
        def exec_module(self, module):
            pass
    class Hide(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {HIDDEN!r}:
                return importlib.machinery.ModuleSpec(name, Missing())
    sys.meta_path.insert(0, Hide())
    sys.argv = [{str(SCRIPT)!r}] + sys.argv[1:]
    runpy.run_path({str(SCRIPT)!r}, run_name="__main__")
""")
OUTPUTS = {"report.json", "report.md", "checkpoint_fp16.pt", "snapshot/model_fp16.pt",
           "snapshot/config.yaml", "snapshot/metrics.jsonl", "snapshot/train.log"}


@pytest.fixture(scope="module")
def dry_run(tmp_path_factory):
    """The CPU dry run (`--device cpu --minutes 0.5 --tiny`), packages hidden."""
    out = tmp_path_factory.mktemp("device_out")
    proc = subprocess.run(
        [sys.executable, "-c", BLOCKER, "--out", str(out), "--device", "cpu",
         "--minutes", "0.5", "--tiny"],
        capture_output=True, text=True, timeout=240, cwd=str(out))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out, json.loads((out / "report.json").read_text()), proc


def test_dry_run_writes_its_seven_outputs_and_a_complete_report(dry_run):
    out, rep, proc = dry_run
    files = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert files == OUTPUTS  # at most 8 files come back from the device; no temporaries left
    assert rep["status"] == "complete" and not rep["errors"]
    assert rep["elapsed_s"] < 0.5 * 60 + 15  # the budget holds (a few s for the last save)
    assert rep["environment"]["yaml"].startswith("stand-in")  # PyYAML was hidden
    assert "Traceback" not in proc.stderr
    md = (out / "report.md").read_text()
    assert "## Inference at 64x192" in md and "## Training stretch" in md


def test_dry_run_inference_times_variants_and_measures_parity(dry_run):
    _, rep, _ = dry_run
    res = rep["inference"]["64x192"]
    rows = res["variants"]
    assert {"eager_fp32", "autocast_bf16", "channels_last_fp32", "engine_bf16",
            "estimate"} <= set(rows)
    assert res["skipped"]["autocast_fp16"] == "needs CUDA"
    for name, row in rows.items():
        assert row["median_ms"] > 0 and row["pairs_per_s"] > 0, name
        assert row["speedup_vs_eager_fp32"] > 0
        assert len(row["parity_vs_cpu_fp32"]["pairs"]) == 2
    # the CPU fp32 paths reproduce the stored CPU flows (to its 1/256 px quantisation)
    assert rows["eager_fp32"]["parity_vs_cpu_fp32"]["max_px"] < 0.01
    assert rows["estimate"]["parity_vs_cpu_fp32"]["max_px"] < 0.01
    # bf16 is measurably different, and still close
    assert 0.0005 < rows["engine_bf16"]["parity_vs_cpu_fp32"]["mean_px"] < 0.5
    # torch.compile cannot start within 2 s on a CPU: the guard kills it and says so
    assert rep["compile"]["status"].startswith("timed out after 2 s")


def test_dry_run_trains_from_the_snapshot_and_returns_it_resumable(dry_run, tmp_path,
                                                                   monkeypatch):
    from semarflow_core.checkpoint import load_checkpoint
    from training.config import load_config
    from training.run_snapshot import restore_snapshot
    from training.trainer import Trainer

    out, rep, _ = dry_run
    tr = rep["training"]
    start = int(torch.load(SNAPSHOT / "model_fp16.pt", weights_only=True)["iteration"])
    assert tr["start_iteration"] == start and tr["steps"] >= 1
    assert tr["end_iteration"] == start + tr["steps"] * tr["iterations_per_step"]
    assert len(tr["validation"]) >= 2 and all(
        math.isfinite(v["validation"]["synth_val/EPE_all"]) for v in tr["validation"])
    # the snapshot folder continues the long run's files: config unchanged, logs appended
    snap = out / "snapshot"
    assert (snap / "config.yaml").read_text() == (SNAPSHOT / "config.yaml").read_text()
    for name in ("metrics.jsonl", "train.log"):
        assert (snap / name).read_text().startswith((SNAPSHOT / name).read_text())
    last = [json.loads(x) for x in (snap / "metrics.jsonl").read_text().splitlines()][-1]
    assert last["iteration"] == tr["end_iteration"] and "validation" in last
    # restored as a run, the trainer resumes at the returned iteration with its weights
    monkeypatch.chdir(tmp_path)  # the config's relative cache_dir lands here
    run = tmp_path / "run"
    assert restore_snapshot(snap, run) == tr["end_iteration"]
    cfg = load_config(run / "config.yaml", ["run.tensorboard=false", "run.progress=false",
                                            "run.device=cpu"])
    trainer = Trainer(cfg, run, resume=True)
    assert trainer.iteration == tr["end_iteration"]
    ckpt = load_checkpoint(out / "checkpoint_fp16.pt")
    assert ckpt.metadata["iteration"] == tr["end_iteration"]
    for k, v in trainer.model.state_dict().items():
        assert torch.equal(v.float(), ckpt.state_dict[k].float()), k


def test_yaml_stand_in_reads_and_writes_configs_as_pyyaml_does():
    text = (SNAPSHOT / "config.yaml").read_text()
    cfg = yaml.safe_load(text)
    assert yaml_compat.safe_load(text) == cfg
    dumped = yaml_compat.safe_dump(cfg, sort_keys=False)
    assert dumped == yaml.safe_dump(cfg, sort_keys=False)
    odd = {"a": "1e-6", "b": "yes", "c": "", "d": "x: y", "e": "it's", "f": 1e-6,
           "g": [[1, 2], [3]], "h": [{"x": [{"y": None}]}], "i": -0.5, "j": "null",
           "k": float("inf"), "l": {"m": [], "n": {}}, "o": True}
    for text in (yaml_compat.safe_dump(odd), yaml.safe_dump(odd)):
        assert yaml_compat.safe_load(text) == odd
        assert yaml.safe_load(text) == odd
    # outside the subset: an error, never a misreading
    for bad in ("a: {b: 1}\n", "a: &x 1\n", "a: |\n  text\n", "a: 1\n  b: 2\n"):
        with pytest.raises(yaml_compat.YAMLError):
            yaml_compat.safe_load(bad)


def test_reference_flows_are_the_bundled_models_cpu_flows():
    from semarflow_core.checkpoint import load_checkpoint
    from semarflow_core.estimator import DEFAULT_CHECKPOINT

    sha = reference.file_sha256(DEFAULT_CHECKPOINT)
    for size in reference.REFERENCE_SEEDS:
        _, meta = reference.load_reference(size)
        assert meta["checkpoint_sha256"] == sha, (
            f"{reference.reference_path(size).name} was made with another bundled model: "
            "run `python benchmarks/device_run.py --write-reference`")
    pairs, _ = reference.load_reference((64, 192))
    model = load_checkpoint(DEFAULT_CHECKPOINT).build_model()
    for pair in pairs:
        flow = reference.cpu_reference_flow(model, pair)
        assert reference.flow_difference(flow, pair.flow)["max_px"] < 0.003
        assert np.abs(pair.flow).max() > 0.1  # a real flow, not zeros


def test_stream_continues_the_runs_batch2_stream(tmp_path):
    """Batch B from iteration k takes the samples the run at batch 2 takes at k, k+1, ..."""
    from training.config import resolve
    from training.trainer import Trainer

    cfg = resolve({
        "name": "t", "data": {"size": [64, 128], "workers": 0, "crop": [64, 64],
                              "stages": [{"start": 0, "dataset": {"type": "synthetic",
                                                                  "num_pairs": 50}}]},
        "optim": {"iters": 100, "batch_size": 2},
        "run": {"device": "cpu", "tensorboard": False, "progress": False}})
    tr = Trainer(cfg, tmp_path / "run")
    tr.iteration = 7
    ref = [tr._next_batch(), tr._next_batch()]  # the run's batches at iterations 7 and 8
    big = next(iter(stretch.stream_loader(tr, batch=4, base_batch=2, workers=0, prefetch=2)))
    for key in ("img1", "img2", "sem1", "sem2"):
        assert torch.equal(big[key], torch.cat([ref[0][key], ref[1][key]]))


def test_learning_rate_scaling_multiplies_the_schedule():
    from training.schedule import lr_at

    phases = [{"start": 0, "type": "onecycle", "max_lr": 1e-4, "pct_start": 0.02},
              {"start": 30000, "type": "constant", "lr": 1e-5}]
    f = stretch.lr_factor(16, 2, "sqrt")
    assert f == pytest.approx(math.sqrt(8))
    scaled = stretch.scaled_lr(phases, f)
    for it in (0, 500, 9595, 29999, 35000):
        assert lr_at(it, scaled, 40000) == pytest.approx(f * lr_at(it, phases, 40000))
    assert phases[0]["max_lr"] == 1e-4  # the run's own schedule is left alone


def test_a_variant_that_fails_is_reported_and_the_others_still_timed():
    from benchmarks.device_kit import inference
    from benchmarks.device_kit.outputs import Deadline

    def broken(_k):
        raise RuntimeError("no kernel for this dtype")

    failed: dict[str, str] = {}
    times, first = inference.time_calls(
        {"eager_fp32": lambda _k: torch.zeros(1), "broken": broken}, torch.device("cpu"),
        warmup=1, rounds=2, per_round=2, deadline=Deadline(1), reserve_s=0, failed=failed)
    assert list(times) == ["eager_fp32"] and len(times["eager_fp32"]) == 4
    assert list(first) == ["eager_fp32"]
    assert "no kernel for this dtype" in failed["broken"]


def test_loader_plan_fits_the_shared_memory_batches_travel_through():
    opts = {"workers": 14, "prefetch": 16, "batch": 8}
    per_batch = 8 * 192 * 448 * stretch.BYTES_PER_PIXEL
    assert stretch.loader_plan(opts, (192, 448), 64 * 2**30) == (14, 16)  # room: as asked
    assert stretch.loader_plan(opts, (192, 448), None) == (14, 16)  # unknown: as asked
    workers, prefetch = stretch.loader_plan(opts, (192, 448), 4 * 30 * per_batch)
    assert (workers, prefetch) == (14, 2) and workers * prefetch <= 30
    assert stretch.loader_plan(opts, (192, 448), 4 * 5 * per_batch) == (5, 1)
    assert stretch.loader_plan(opts, (192, 448), 64 * 2**20) == (1, 1)  # docker's 64 MiB
    assert stretch.loader_plan(opts, (192, 448), per_batch)[0] == 0  # main process renders


def test_a_step_that_fails_part_way_is_never_returned(tmp_path):
    """A non-finite step ends the stretch; its weights are not saved over the last save."""
    from benchmarks import device_run

    out = tmp_path / "out"
    args = device_run.parse_args(["--out", str(out), "--device", "cpu", "--minutes", "0.5",
                                  "--tiny", "--no-inference", "--save-every", "1000"])
    run = device_run.Run(args)
    run.start_training()
    st = run.stretch
    real_step, calls = st.trainer.step, []

    def step(batch):
        logs = real_step(batch)
        calls.append(1)
        if len(calls) == 2:
            logs["loss/total"] = float("nan")
        return logs

    st.trainer.step = step
    try:
        run.train()
    finally:
        shutil.rmtree(run.work, ignore_errors=True)
    assert st.steps == 1 and not st.consistent
    assert st.trainer.iteration == st.start_iteration + 1  # the failed step is not counted
    assert "non-finite loss" in run.rep["errors"][0]
    assert "failed part-way" in run.rep["errors"][1]
    assert not (out / "checkpoint_fp16.pt").exists()  # no save yet, and none of that step
    assert not (out / "snapshot").exists()
