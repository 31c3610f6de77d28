"""The bundled default model: present, loads safely, and says where it came from."""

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
