"""A tiny synthetic bag with exact ground truth, for tests, benchmarks and trying the tools.

`write_translation_bag` writes a camera stream in which a smooth random texture (and its
label map) translates by a fixed whole-pixel shift per frame, so the ground-truth flow
(previous -> current) is exactly that shift wherever the source pixel stays inside the
image; pixels that enter from outside are NaN (invalid). Topics are those of the real
sample bags: /camera/image_raw (rgb8), /camera/semantic (mono8 trainIds),
/camera/camera_info and /ground_truth/flow (32FC2, stamped with the current frame).
For realistic street scenes use `semarflow synth --bag`.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from bags.writer import BagWriter

T0_NS = 1_700_000_000_000_000_000


def translation_frames(
    n: int, size: tuple[int, int], shift: tuple[int, int], seed: int = 0
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """(rgb frames, trainId maps, ground-truth flows for frames 1..n-1)."""
    h, w = size
    dx, dy = shift
    rng = np.random.default_rng(seed)
    big_h, big_w = h + abs(dy) * n + 2, w + abs(dx) * n + 2
    noise = rng.random((big_h // 4 + 2, big_w // 4 + 2, 3)).astype(np.float32)
    tex = cv2.resize(noise, (big_w, big_h), interpolation=cv2.INTER_CUBIC)
    tex = np.clip(tex * 255, 0, 255).astype(np.uint8)
    lab = np.where(tex[..., 0] > 128, 13, 0).astype(np.uint8)  # car on road
    lab[: big_h // 4] = 10  # sky band
    rgbs, sems, flows = [], [], []
    y0 = abs(dy) * n if dy > 0 else 0
    x0 = abs(dx) * n if dx > 0 else 0
    for t in range(n):
        # content moves by +shift per frame: frame t shows the texture offset by -t*shift
        ys, xs = y0 - t * dy, x0 - t * dx
        rgbs.append(np.ascontiguousarray(tex[ys : ys + h, xs : xs + w]))
        sems.append(np.ascontiguousarray(lab[ys : ys + h, xs : xs + w]))
    gt = np.empty((h, w, 2), np.float32)
    gt[..., 0], gt[..., 1] = dx, dy
    yy, xx = np.mgrid[0:h, 0:w]
    outside = (xx + dx < 0) | (xx + dx >= w) | (yy + dy < 0) | (yy + dy >= h)
    gt[outside] = np.nan
    flows = [gt.copy() for _ in range(n - 1)]
    return rgbs, sems, flows


def write_translation_bag(
    path: str | Path,
    n: int = 6,
    size: tuple[int, int] = (64, 128),
    shift: tuple[int, int] = (2, 1),
    *,
    storage: str = "mcap",
    fps: float = 10.0,
    seed: int = 0,
    semantic_delay_ns: int = 0,
    semantic_stamp_offset_ns: int = 0,
    with_gt: bool = True,
    frame_id: str = "camera",
) -> Path:
    """Write the bag and return its path. `semantic_delay_ns` offsets the semantic maps'
    bag time (a segmenter's latency; their header stamps still equal the images');
    `semantic_stamp_offset_ns` offsets their header stamps (a segmenter stamping with its
    own clock), which is what the synchronizer's tolerance is for."""
    rgbs, sems, flows = translation_frames(n, size, shift, seed)
    h, w = size
    dt = round(1e9 / fps)
    k = [[w * 0.8, 0, w / 2], [0, w * 0.8, h / 2], [0, 0, 1]]
    with BagWriter(path, storage) as bag:
        for t in range(n):
            stamp = T0_NS + t * dt
            bag.write_image("/camera/image_raw", stamp, frame_id, rgbs[t], "rgb8")
            bag.write_camera_info("/camera/camera_info", stamp, frame_id, k, w, h)
            sem_stamp = stamp + semantic_stamp_offset_ns
            bag.write_image("/camera/semantic", sem_stamp, frame_id, sems[t], "mono8",
                            log_time_ns=sem_stamp + semantic_delay_ns)
            if with_gt and t > 0:
                bag.write_image("/ground_truth/flow", stamp, frame_id, flows[t - 1], "32FC2",
                                log_time_ns=stamp + 1)
    return Path(path)
