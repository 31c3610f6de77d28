"""A procedural drive (`training.synth`) as a rosbag2 bag with exact ground truth.

Used by `semarflow synth --bag`, `semarflow demo` and the domain-shift benchmark. The
scenes come from `training.synth`, the bag from `bags.writer.write_sequence_bag` (topics
there); this module joins the two, as `semarflow_ros` does (bags and training do not
import each other).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bags.writer import write_sequence_bag


def write_synth_bag(path: Path, seed: int, length: int, size: tuple[int, int], noise: bool,
                    force: bool, progress: Callable[[int, int], None] | None,
                    domain: Any = None, generator: int = 1) -> dict[str, int]:
    """Render a `length`-frame drive from `seed` into a rosbag2 MCAP bag at `path`.

    `domain` (training.synth.CaptureDomain) changes camera and light; it is recorded in
    the bag's metadata when not the default. `force` replaces only a bag written by
    semarflow; `progress(done, total)` is called per frame. Returns the message count
    per topic. `generator`: 1, 2 or 3 (training.synth.GENERATORS).
    """
    from training.synth import Intrinsics, generator_name, render_sequence

    h, w = size
    custom = domain is not None and not domain.is_default
    k = domain.intrinsics(h, w) if custom else Intrinsics.kitti_like(h, w)
    metadata = {"generator": generator_name(generator), "seed": str(seed)}
    if custom:
        metadata["capture_domain"] = json.dumps(domain.to_dict(), sort_keys=True)
    frames = render_sequence(seed, length, size, noise=noise, with_flow=True,
                             domain=domain if custom else None, generator=generator)
    return write_sequence_bag(
        path, frames, k.matrix(), metadata=metadata, overwrite=force,
        on_frame=None if progress is None else (lambda i: progress(i + 1, length)))
