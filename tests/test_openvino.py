"""OpenVINO engine and the engine/precision `auto` choice: OpenVINO reproduces torch fp32
within 0.01 px (fp32) and stays close in bf16, the export is cached on disk and reused,
a corrupt cache entry is removed with a clear error, and `auto` picks what the docs say."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from semarflow_core import engines
from semarflow_core.checkpoint import load_checkpoint, save_checkpoint
from semarflow_core.engines import cache, openvino_engine
from semarflow_core.errors import CheckpointError, InputError
from semarflow_core.estimator import FlowEstimator
from semarflow_core.model import ModelConfig, build_model

NET = (64, 128)


@pytest.fixture(scope="module")
def cached(tmp_path_factory):
    """A random-init checkpoint and a cache dir holding its OpenVINO export at NET."""
    tmp = tmp_path_factory.mktemp("ov")
    torch.manual_seed(0)
    cfg = ModelConfig.final()
    save_checkpoint(tmp / "m.pt", cfg, build_model(cfg).state_dict(), {})
    mp = pytest.MonkeyPatch()
    mp.setenv("SEMARFLOW_CACHE", str(tmp / "cache"))
    est = FlowEstimator(tmp / "m.pt", device="cpu", input_size=NET, engine="openvino",
                        precision="fp32", threads=2)
    yield tmp / "m.pt", tmp / "cache", est
    mp.undo()


def _frames(h=70, w=150, seed=0):
    """A smooth pattern moving by (3, 1) px (non-trivial flow) and a label map."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    def pattern(dx, dy):
        return np.stack([127 + 120 * np.sin((xx - dx) / 5 + c) * np.cos((yy - dy) / 7)
                         for c in range(3)], -1).astype(np.uint8)
    lab = ((xx // 16 + yy // 16) % 19).astype(np.uint8)
    lab[:5] = 255
    return pattern(0, 0), pattern(3, 1), lab, np.roll(lab, 3, axis=1)


def test_openvino_fp32_matches_torch_and_bf16_stays_close(cached):
    path, _, est = cached
    assert (est.engine, est.precision, est.threads) == ("openvino", "fp32", 2)
    assert est.describe() == "openvino fp32 on cpu, 64x128, 2 threads"
    img1, img2, lab1, lab2 = _frames()
    ref = FlowEstimator(path, device="cpu", input_size=NET, engine="torch",
                        precision="fp32").estimate(img1, img2, lab1, lab2, backward=True)
    res = est.estimate(img1, img2, lab1, lab2, backward=True)
    assert res.forward.shape == (70, 150, 2) and res.forward.dtype == np.float32
    assert np.abs(res.forward - ref.forward).max() < 0.01
    assert np.abs(res.backward - ref.backward).max() < 0.01
    assert np.linalg.norm(ref.forward, axis=-1).mean() > 0.1  # a non-trivial flow
    bf16 = FlowEstimator(path, device="cpu", input_size=NET, engine="openvino",
                         precision="bf16").estimate(img1, img2, lab1, lab2)
    epe = np.linalg.norm(bf16.forward - ref.forward, axis=-1).mean()
    assert 0 < epe < 0.1 * np.linalg.norm(ref.forward, axis=-1).mean() + 0.05


def test_export_is_cached_and_reused(cached, monkeypatch):
    path, cache_root, est = cached
    ckpt = load_checkpoint(path)
    xml = openvino_engine.ir_path(ckpt, NET)
    assert xml.is_file() and xml.with_suffix(".bin").is_file()
    assert cache.onnx_path(ckpt, NET).is_file()
    assert any((cache_root / "openvino" / "compiled").iterdir())  # OpenVINO's model cache
    # nothing temporary left behind
    assert not [p for p in cache_root.rglob(".*")]

    def no_export(*a, **k):
        raise AssertionError("exported again although the cache holds the model")

    monkeypatch.setattr("semarflow_core.model.export.export_onnx", no_export)
    monkeypatch.setattr(openvino_engine, "_with_uint8_inputs", no_export)
    again = FlowEstimator(path, device="cpu", input_size=NET, engine="openvino",
                          precision="fp32", threads=2)
    img1, img2, lab1, lab2 = _frames(*NET)
    np.testing.assert_array_equal(again.estimate(img1, img2, lab1, lab2).forward,
                                  est.estimate(img1, img2, lab1, lab2).forward)
    # other weights, other key: a different cache entry
    other = load_checkpoint(path)
    other.state_dict["conv_1x1.0.0.bias"] = other.state_dict["conv_1x1.0.0.bias"] + 1
    assert cache.model_key(other, NET) != cache.model_key(ckpt, NET)
    assert cache.model_key(ckpt, (128, 128)) != cache.model_key(ckpt, NET)


def test_corrupt_cached_model_is_removed_with_a_clear_error(cached, tmp_path, monkeypatch):
    path = cached[0]
    monkeypatch.setenv("SEMARFLOW_CACHE", str(tmp_path))
    ckpt = load_checkpoint(path)
    xml = openvino_engine.ir_path(ckpt, NET)
    xml.parent.mkdir(parents=True)
    xml.write_text("<net>garbage")
    xml.with_suffix(".bin").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="could not be compiled and has been removed"):
        FlowEstimator(path, device="cpu", input_size=NET, engine="openvino")
    assert not xml.exists() and not xml.with_suffix(".bin").exists()


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("SEMARFLOW_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == tmp_path / "xdg" / "semarflow"
    monkeypatch.setenv("SEMARFLOW_CACHE", str(tmp_path / "mine"))
    assert cache.cache_dir() == tmp_path / "mine"
    monkeypatch.delenv("SEMARFLOW_CACHE")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "semarflow"


@pytest.mark.parametrize("flags, want", [
    ({"avx512f", "amx_bf16", "amx_tile"}, "bf16"),
    ({"avx512f", "avx512_bf16"}, "bf16"),
    ({"avx2", "avx512f"}, "fp32"),
])
def test_auto_precision_follows_the_cpu_flags(monkeypatch, flags, want):
    monkeypatch.setattr(engines, "cpu_flags", lambda: frozenset(flags))
    assert engines.resolve_precision("auto", "openvino", "cpu") == want
    assert engines.resolve_precision("auto", "torch", "cpu") == want
    assert engines.resolve_precision("auto", "onnxruntime", "cpu") == "fp32"
    assert engines.resolve_precision("auto", "torch", "cuda") == "fp16"


def test_explicit_bf16_warns_where_the_cpu_has_no_native_bf16(monkeypatch, caplog):
    monkeypatch.setattr(engines, "cpu_flags", lambda: frozenset({"avx2", "fma"}))
    with caplog.at_level("WARNING", logger="semarflow_core.engines"):
        assert engines.resolve_precision("bf16", "torch", "cpu") == "bf16"
    assert "emulated" in caplog.text and "AMX" in caplog.text
    caplog.clear()
    monkeypatch.setattr(engines, "cpu_flags", lambda: frozenset({"avx512f", "amx_bf16"}))
    with caplog.at_level("WARNING", logger="semarflow_core.engines"):
        assert engines.resolve_precision("bf16", "torch", "cpu") == "bf16"
    assert caplog.text == ""


def test_auto_engine_and_defaults(cached, monkeypatch):
    assert engines.resolve_engine("auto", "cpu") == "openvino"
    assert engines.resolve_engine("auto", "cuda") == "torch"
    assert engines.resolve_engine("auto", "cuda:1") == "torch"
    with pytest.raises(InputError, match="CPU only"):
        engines.resolve_engine("openvino", "cuda")
    monkeypatch.setattr(engines, "openvino_available", lambda: False)
    assert engines.resolve_engine("auto", "cpu") == "torch"
    monkeypatch.undo()
    # the defaults of FlowEstimator are the auto choices (the cache already holds the model)
    monkeypatch.setenv("SEMARFLOW_CACHE", str(cached[1]))
    est = FlowEstimator(cached[0], input_size=NET)
    want = "bf16" if engines.cpu_has_native_bf16() else "fp32"
    assert (est.device, est.engine, est.precision) == ("cpu", "openvino", want)
    assert est.threads == torch.get_num_threads()


def test_model_without_semantics_runs_on_openvino(tmp_path, monkeypatch):
    monkeypatch.setenv("SEMARFLOW_CACHE", str(tmp_path / "cache"))
    torch.manual_seed(1)
    cfg = ModelConfig.arflow()
    save_checkpoint(tmp_path / "a.pt", cfg, build_model(cfg).state_dict(), {})
    img1, img2, _, _ = _frames()
    ref = FlowEstimator(tmp_path / "a.pt", device="cpu", input_size=NET, engine="torch",
                        precision="fp32").estimate(img1, img2)
    est = FlowEstimator(tmp_path / "a.pt", device="cpu", input_size=NET, engine="openvino",
                        precision="fp32")
    assert not est.uses_semantics
    assert np.abs(est.estimate(img1, img2).forward - ref.forward).max() < 0.01


def test_cache_keeps_only_the_most_recently_used_models(tmp_path):
    import os

    for k in range(3):  # three IR entries, used at t = 0, 1, 2
        for suffix in (".xml", ".bin"):
            f = tmp_path / f"semarflow-m{k}{suffix}"
            f.write_text("x")
            os.utime(f, (1000 + k, 1000 + k))
    cache.touch(tmp_path / "semarflow-m0.xml")  # m0 used again now: m1 is the oldest
    cache.prune(tmp_path, "semarflow-*.xml", keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "semarflow-m0.bin", "semarflow-m0.xml", "semarflow-m2.bin", "semarflow-m2.xml"]


SIGNAL_AFTER_ENGINES = """
import gc, os, signal, sys
from semarflow_core.estimator import FlowEstimator
path = sys.argv[1]
first = FlowEstimator(path, device="cpu", input_size=(64, 128), engine="openvino")
second = FlowEstimator(path, device="cpu", input_size=(64, 128), engine="openvino")
del first  # released before the one created after it, as the garbage collector may do
gc.collect()
del second
gc.collect()
caught = []
signal.signal(signal.SIGUSR1, lambda *_: caught.append(1))  # Python handlers: SA_ONSTACK
os.kill(os.getpid(), signal.SIGUSR1)
print("handled", len(caught))
"""


def test_signals_are_still_delivered_after_engines_are_released(cached):
    """OpenVINO's CPU plugin gives the calling thread its own alternate signal stack and
    puts the previous one back when released; plugins released out of order left the
    main thread pointing at unmapped memory, and the next Python-handled signal (SIGINT,
    SIGTERM, the SIGCHLD torch's DataLoader handles) killed the process with SIGSEGV.
    One OpenVINO Core per process keeps the stack valid (docs/node.md, "Engines")."""
    path, cache_dir, _ = cached
    proc = subprocess.run([sys.executable, "-c", SIGNAL_AFTER_ENGINES, str(path)],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "SEMARFLOW_CACHE": str(cache_dir)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "handled 1" in proc.stdout


def test_one_core_per_process_and_a_forked_child_makes_its_own(monkeypatch):
    """Keyed by pid: the same Core on every call; another process id (a forked child)
    gets a new one. Checked by changing the pid seen, not by forking this multi-threaded
    pytest process (a child there can hang on a lock held by a thread that is gone)."""
    parent = openvino_engine.shared_core()
    assert openvino_engine.shared_core() is parent
    monkeypatch.setattr(openvino_engine, "_CORES", dict(openvino_engine._CORES))
    monkeypatch.setattr(openvino_engine.os, "getpid", lambda: -1)
    child = openvino_engine.shared_core()
    assert child is not parent and openvino_engine.shared_core() is child
    monkeypatch.undo()
    assert openvino_engine.shared_core() is parent
