"""In-memory generation: frame pairs with ground truth and driving sequences, plus the
fixed seed split (synth-val for evaluation, everything below it for training)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from semarflow_core.errors import InputError

from . import generators
from .camera import Intrinsics
from .domain import CaptureDomain
from .generators import generate_scene
from .render import flow_between, render_frame, to_uint8
from .scene import FRAME_DT, Scene

# generator number -> version name (cache directories, meta.json); training.synth.generators
GENERATORS = {n: g.name for n, g in generators.BY_NUMBER.items()}
GENERATOR_VERSION = GENERATORS[1]  # generator 1: synth-val and the first training cache
GENERATOR_VERSION_2 = GENERATORS[2]  # generator 2: more realism on the same streets
GENERATOR_VERSION_3 = GENERATORS[3]  # generator 3: real-camera texture contrast and tone
T0_NS = 1_700_000_000_000_000_000  # stamp of frame 0 in sequences and bags
MAX_SEQUENCE_FRAMES = 100  # 10 s: at 20 m/s the camera stays inside the generated street


@dataclass(frozen=True)
class SynthSplit:
    """A fixed benchmark: one scene seed per pair, rendered at `size`, no sensor noise."""

    name: str
    first_seed: int
    pairs: int
    size: tuple[int, int]

    @property
    def seeds(self) -> range:
        return range(self.first_seed, self.first_seed + self.pairs)


SYNTH_VAL = SynthSplit("synth-val", 1_000_000, 200, (256, 832))
SPLITS = {SYNTH_VAL.name: SYNTH_VAL}
# Seeds reserved for evaluation (synth-val and future test splits); training may use any
# other non-negative seed and never these.
RESERVED_SEEDS = range(1_000_000, 2_000_000)


def split_pairs(split: SynthSplit | str = "synth-val") -> Iterator[dict]:
    """The pairs of a fixed split in order, rendered in memory (as `write_benchmark`
    writes them: no sensor noise, the split's size)."""
    if isinstance(split, str):
        if split not in SPLITS:
            raise InputError(f"unknown split {split!r} (known: {', '.join(SPLITS)})")
        split = SPLITS[split]
    for seed in split.seeds:
        yield render_pair(seed, split.size, noise=False)


def check_training_seeds(seeds: range | list[int]) -> None:
    """Raise InputError if any seed is reserved for evaluation (synth-val and beyond)."""
    bad = [s for s in seeds if s in RESERVED_SEEDS]
    if bad:
        raise InputError(
            f"seed {bad[0]} is reserved for evaluation (seeds {RESERVED_SEEDS.start}.."
            f"{RESERVED_SEEDS.stop - 1} include synth-val); use seeds outside that range "
            "for training data")


def generator_name(generator: int = 1) -> str:
    """The version name of a registered generator (the cache directory and meta.json use
    it); InputError for an unknown one."""
    if isinstance(generator, bool) or generator not in tuple(GENERATORS):
        raise InputError(f"generator must be one of {', '.join(map(str, GENERATORS))}, "
                         f"got {generator!r}")
    return GENERATORS[generator]


def check_size(size: tuple[int, int]) -> tuple[int, int]:
    h, w = int(size[0]), int(size[1])
    if h < 16 or w < 16 or h > 4096 or w > 4096:
        raise InputError(f"image size {h}x{w} out of range (16..4096 per side)")
    return h, w


def _sensor(seed: int, n: int, noise: bool) -> list[tuple[float, float, np.random.Generator]]:
    """Per-frame (exposure gain, noise sigma, rng) of the sensor model."""
    rng = np.random.Generator(np.random.PCG64([seed, 0x5E45]))
    out = []
    gain = float(rng.uniform(0.9, 1.1)) if noise else 1.0
    sigma = float(rng.uniform(0.5, 2.5)) if noise else 0.0
    for _ in range(n):
        out.append((gain, sigma, rng))
        if noise:
            gain = gain * float(rng.uniform(0.95, 1.05))
    return out


def render_pair(seed: int, size: tuple[int, int] = (256, 832), noise: bool = True,
                scene: Scene | None = None, t0: float = 0.0,
                supersample: bool = True, domain: CaptureDomain | None = None,
                generator: int = 1) -> dict:
    """One frame pair (t0 -> t0 + 0.1 s) of the scene of `seed`, with exact ground truth.

    Returns image1, image2 (H x W x 3 uint8 RGB), sem1, sem2 (H x W uint8 trainIds),
    flow_occ (H x W x 2 float32, frame 1 -> frame 2, 0 where invalid), valid_occ,
    valid_noc (H x W bool), obj_map (H x W uint8, > 0 = moving object) and meta (dict).
    `noise` adds an exposure change and Gaussian sensor noise (training); `scene`
    overrides the generated scene (tests build special cases); `domain` changes camera
    and light (training.synth.domain; None = the default capture, unchanged output);
    `generator` 1 (default, GENERATOR_VERSION), 2 or 3 (GENERATORS) builds the scene."""
    h, w = check_size(size)
    generator_name(generator)
    dom = domain if domain is not None and not domain.is_default else None
    k = Intrinsics.kitti_like(h, w) if dom is None else dom.intrinsics(h, w)
    scn = generate_scene(seed, generator) if scene is None else scene
    if dom is not None:
        scn = dom.apply_scene(scn)
    f1 = render_frame(scn, t0, k, supersample)
    f2 = render_frame(scn, t0 + FRAME_DT, k, supersample)
    gt = flow_between(f1, f2, k)
    (g1, s1, rng), (g2, s2, _) = _sensor(seed, 2, noise)
    rgb1, rgb2 = (f1.rgb, f2.rgb) if dom is None else (dom.apply_color(f1.rgb),
                                                        dom.apply_color(f2.rgb))
    out = {
        "image1": to_uint8(rgb1, g1, s1, rng), "image2": to_uint8(rgb2, g2, s2, rng),
        "sem1": f1.semantic, "sem2": f2.semantic, "flow_occ": gt["flow"],
        "valid_occ": gt["valid_occ"], "valid_noc": gt["valid_noc"], "obj_map": gt["obj_map"],
        "meta": {"seed": int(seed), "t0": t0, "intrinsics": k.to_dict(),
                 "pose1": f1.pose.to_dict(), "pose2": f2.pose.to_dict(),
                 "ego_speed_mps": scn.ego.speed, "ego_yaw_rate": scn.ego.yaw_rate,
                 "moving_objects": int(sum(o.motion.moving for o in scn.objects)),
                 "exposure_gain": [g1, g2], "noise_sigma": [s1, s2]},
    }
    if scn.version != 1:
        out["meta"]["generator"] = generator_name(scn.version)
    if dom is not None:
        out["meta"]["domain"] = dom.to_dict()
    return out


def render_sequence(seed: int, length: int, size: tuple[int, int] = (256, 832),
                    noise: bool = False, with_flow: bool = False,
                    scene: Scene | None = None,
                    domain: CaptureDomain | None = None, generator: int = 1) -> Iterator[dict]:
    """Frames 0..length-1 (10 Hz) of the scene of `seed`.

    Yields dicts with index, stamp_ns, image (uint8 RGB), semantic (uint8 trainIds) and,
    with `with_flow`, for frames > 0: flow (previous -> current, float32), valid_occ,
    valid_noc, obj_map. `domain` and `generator` as in `render_pair`."""
    if not 1 <= length <= MAX_SEQUENCE_FRAMES:
        raise InputError(f"sequence length must be 1..{MAX_SEQUENCE_FRAMES} frames (the "
                         f"generated street is ~260 m long), got {length}")
    h, w = check_size(size)
    generator_name(generator)
    dom = domain if domain is not None and not domain.is_default else None
    k = Intrinsics.kitti_like(h, w) if dom is None else dom.intrinsics(h, w)
    scn = generate_scene(seed, generator) if scene is None else scene
    if dom is not None:
        scn = dom.apply_scene(scn)
    sensor = _sensor(seed, length, noise)
    prev = None
    for i in range(length):
        f = render_frame(scn, i * FRAME_DT, k)
        gain, sigma, rng = sensor[i]
        rgb = f.rgb if dom is None else dom.apply_color(f.rgb)
        item = {"index": i, "stamp_ns": T0_NS + i * 100_000_000,
                "image": to_uint8(rgb, gain, sigma, rng), "semantic": f.semantic,
                "pose": f.pose.to_dict()}
        if with_flow and prev is not None:
            gt = flow_between(prev, f, k)
            item.update(flow=gt["flow"], valid_occ=gt["valid_occ"], valid_noc=gt["valid_noc"],
                        obj_map=gt["obj_map"])
        prev = f
        yield item


def training_pairs(first_seed: int = 0, size: tuple[int, int] = (256, 832),
                   noise: bool = True, generator: int = 1) -> Iterator[dict]:
    """Endless stream of independent training pairs (seeds first_seed, first_seed + 1, ...),
    never touching the reserved evaluation seeds."""
    generator_name(generator)
    seed = first_seed
    while True:
        if seed in RESERVED_SEEDS:
            seed = RESERVED_SEEDS.stop
        yield render_pair(seed, size, noise, generator=generator)
        seed += 1
