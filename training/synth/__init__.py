"""Procedural driving scenes with exact ground-truth optical flow.

A seeded street layout (road, lane markings, sidewalks and kerbs, buildings, walls, fences,
vegetation, terrain, poles, signs, traffic lights, parked and moving vehicles, pedestrians,
cyclists, sky) is ray-cast with NumPy through a KITTI-like camera; every surface carries a
Cityscapes trainId, and the flow between frames follows from the known rigid motions.

Public API::

    render_pair(seed, size=(256, 832), noise=True, domain=None, generator=1) -> dict
    render_sequence(seed, length, size, noise=False, with_flow=False, generator=1) -> frames
    training_pairs(first_seed=0, size, noise=True) -> endless iterator of pairs
    write_benchmark(root, seeds, size), write_sequences(root, seeds, length, size)
    SYNTH_VAL  (200 pairs, seeds 1_000_000..1_000_199, 256 x 832, no noise)
    split_pairs("synth-val") -> iterator of its pairs, in memory

The generator versions are registered by number in `training.synth.generators`, one
module each: 1 (GENERATOR_VERSION, the default) `plain_street`; 2 (GENERATOR_VERSION_2)
`detailed_street`, more realism on the same streets (docs/training.md "Generator version
2"); 3 (GENERATOR_VERSION_3) `camera_contrast`, generator 2's scenes with real-camera
texture contrast and tone (same flow).
See docs/synthetic_scenes.md for the scene model and the ground-truth definition.
"""

from .api import (
    GENERATOR_VERSION,
    GENERATOR_VERSION_2,
    GENERATOR_VERSION_3,
    GENERATORS,
    MAX_SEQUENCE_FRAMES,
    RESERVED_SEEDS,
    SPLITS,
    SYNTH_VAL,
    T0_NS,
    SynthSplit,
    check_training_seeds,
    generator_name,
    render_pair,
    render_sequence,
    split_pairs,
    training_pairs,
)
from .camera import CAMERA_HEIGHT, CameraPose, Intrinsics
from .domain import CaptureDomain
from .generators import generate_scene
from .writers import staged_output, write_benchmark, write_sequences

__all__ = [
    "CAMERA_HEIGHT", "GENERATORS", "GENERATOR_VERSION", "GENERATOR_VERSION_2",
    "GENERATOR_VERSION_3", "MAX_SEQUENCE_FRAMES", "RESERVED_SEEDS", "SPLITS", "SYNTH_VAL",
    "T0_NS",
    "CameraPose", "CaptureDomain", "Intrinsics", "SynthSplit", "check_training_seeds",
    "generate_scene", "generator_name",
    "render_pair", "render_sequence", "split_pairs", "staged_output", "training_pairs",
    "write_benchmark", "write_sequences",
]
