"""The bundled default model: present, loads safely, and says where it came from."""

from pathlib import Path

import numpy as np

from semarflow_core.checkpoint import load_checkpoint
from semarflow_core.estimator import DEFAULT_CHECKPOINT, FlowEstimator
from semarflow_core.model import ModelConfig


def test_bundled_checkpoint_is_the_final_variant_with_provenance():
    assert DEFAULT_CHECKPOINT.is_file(), f"{DEFAULT_CHECKPOINT} is not shipped"
    assert DEFAULT_CHECKPOINT.stat().st_size <= 12 * 2**20
    ckpt = load_checkpoint(DEFAULT_CHECKPOINT)
    assert ckpt.config == ModelConfig.final()
    meta = ckpt.metadata
    assert meta["iterations"] > 0
    assert meta["phases"] and all("config" in p for p in meta["phases"])
    seeds = [d["first_seed"] for p in meta["phases"] for d in p["train_data"]]
    assert all(s < 1_000_000 for s in seeds)  # never trained on synth-val seeds
    val = meta["synth_val"]
    assert val["pairs"] == 200
    for key in ("EPE_all", "EPE_noc", "EPE_occ", "Fl_all", "Fl_fg", "Fl_bg", "per_class"):
        assert key in val


def test_bundled_model_runs_at_its_recommended_size_by_default():
    meta = load_checkpoint(DEFAULT_CHECKPOINT).metadata
    assert FlowEstimator(device="cpu").input_size == tuple(meta["input_size"]) == (256, 832)
    assert FlowEstimator(device="cpu", input_size=(128, 384)).input_size == (128, 384)


def test_default_estimator_uses_the_bundled_model():
    est = FlowEstimator(device="cpu", input_size=(64, 192))
    assert est.uses_semantics
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, size=(60, 180, 3), dtype=np.uint8)
    sem = rng.integers(0, 19, size=(60, 180), dtype=np.uint8)
    flow = est.estimate(img, img, sem, sem).forward
    assert flow.shape == (60, 180, 2) and flow.dtype == np.float32
    assert np.isfinite(flow).all()


def test_bundled_model_estimates_real_motion_on_unseen_scenes():
    """On synth-val scenes (never trained on) the bundled model's flow is far closer to the
    ground truth than zero flow, and the model uses its semantic input: the same frames
    with another scene's label maps give a worse flow. Random or broken weights fail."""
    from semarflow_core.metrics import evaluate_pair
    from training.synth import render_pair

    est = FlowEstimator(device="cpu", engine="torch", precision="fp32")  # at its 256 x 832
    epe = {"model": [], "zero": [], "wrong_semantics": []}
    scenes = [render_pair(1_000_000 + k, size=(256, 832), noise=False) for k in range(3)]
    for k, d in enumerate(scenes):
        other = scenes[(k + 1) % len(scenes)]
        gt, valid = d["flow_occ"], d["valid_occ"]
        flows = {"model": est.estimate(d["image1"], d["image2"], d["sem1"], d["sem2"]).forward,
                 "zero": np.zeros_like(gt),
                 "wrong_semantics": est.estimate(d["image1"], d["image2"], other["sem1"],
                                                 other["sem2"]).forward}
        for name, flow in flows.items():
            epe[name].append(evaluate_pair(flow, gt, valid)["EPE_all"])
    mean = {k: float(np.mean(v)) for k, v in epe.items()}
    assert mean["model"] < 0.85 * mean["zero"], mean
    assert mean["wrong_semantics"] > 1.15 * mean["model"], mean


def test_the_shipped_file_has_the_recorded_sha256():
    from semarflow_core.bundled_model import BUNDLED_SHA256, check_bundled, sha256_of

    assert sha256_of(DEFAULT_CHECKPOINT) == BUNDLED_SHA256
    assert check_bundled(DEFAULT_CHECKPOINT) == DEFAULT_CHECKPOINT


def test_a_damaged_bundled_model_is_refused_in_one_clear_line(tmp_path, monkeypatch):
    import pytest

    import semarflow_core.estimator as est_mod
    from semarflow_core.errors import CheckpointError

    damaged = tmp_path / "semarflow_synth.pt"
    data = bytearray(DEFAULT_CHECKPOINT.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte: still a loadable zip, other weights
    damaged.write_bytes(bytes(data))
    monkeypatch.setattr(est_mod, "DEFAULT_CHECKPOINT", damaged)
    with pytest.raises(CheckpointError, match=r"damaged or was replaced .*git checkout"):
        FlowEstimator(device="cpu", engine="torch")


def test_record_sha256_rewrites_only_the_hash_line(tmp_path):
    import pytest

    import semarflow_core.bundled_model as bm

    module = tmp_path / "bundled_model.py"
    module.write_text(Path(bm.__file__).read_text())
    bm.record_sha256("0" * 64, module)
    text = module.read_text()
    assert f'BUNDLED_SHA256 = "{"0" * 64}"' in text
    assert text.replace("0" * 64, bm.BUNDLED_SHA256) == Path(bm.__file__).read_text()
    with pytest.raises(ValueError):
        bm.record_sha256("not-a-hash", module)
