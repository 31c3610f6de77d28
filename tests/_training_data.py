"""Tiny on-disk datasets for the training tests (made in tmp_path, never real data)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from semarflow_core.dataset_layout import FlowBenchmarkLayout, SequenceLayout, frame_name
from semarflow_core.flow_io import write_kitti_png
from semarflow_core.labels import CAR, POLE, ROAD, SKY

H, W = 64, 128


def _texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    small = rng.integers(0, 256, (h // 4 + 2, w // 4 + 2, 3)).astype(np.uint8)
    return cv2.resize(small, (w + 8, h + 8), interpolation=cv2.INTER_LINEAR)


def frame(tex: np.ndarray, t: int, h: int = H, w: int = W) -> tuple[np.ndarray, np.ndarray]:
    """Frame t of a scene: background panning 1 px / frame, a car moving 3 px / frame."""
    img = tex[4:4 + h, t:t + w].copy()
    sem = np.full((h, w), ROAD, np.uint8)
    sem[: h // 4] = SKY
    sem[:, 100:106] = POLE
    img[:, 100:106] = (90, 90, 90)
    x0 = 20 + 3 * t
    img[28:44, x0:x0 + 24] = (200, 30, 30)
    sem[28:44, x0:x0 + 24] = CAR
    return img, sem


def _write_png(path: Path, arr: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if arr.ndim == 3:
        arr = cv2.cvtColor(arr, cv2.COLOR_RGB2BGR)
    cv2.imwrite(str(path), arr)


def make_sequences(root: Path, n_seq: int = 2, n_frames: int = 4, seed: int = 0) -> Path:
    layout = SequenceLayout(root)
    rng = np.random.default_rng(seed)
    names = [f"seq{i}" for i in range(n_seq)]
    for name in names:
        tex = _texture(rng, H + 8, W + 8 + n_frames)
        rows = []
        for t in range(n_frames):
            img, sem = frame(tex, t)
            f = frame_name(t)
            _write_png(layout.image_path(name, f), img)
            _write_png(layout.semantic_path(name, f), sem)
            rows.append((f, t * 100_000_000))
        layout.write_index(name, rows)
    layout.write_meta({"sequences": names, "split": {"train": names, "val": []},
                       "source": {"kind": "test"}})
    return root


def make_benchmark(root: Path, n_pairs: int = 2, seed: int = 1) -> Path:
    layout = FlowBenchmarkLayout(root)
    rng = np.random.default_rng(seed)
    for i in range(n_pairs):
        pid = f"{i:06d}"
        tex = _texture(rng, H + 8, W + 16)
        for k, t in ((10, 0), (11, 1)):
            img, sem = frame(tex, t)
            _write_png(layout.image_path(pid, k), img)
            _write_png(layout.semantic_path(pid, k), sem)
        flow = np.zeros((H, W, 2), np.float32)
        flow[..., 0] = -1.0
        flow[28:44, 20:44, 0] = 3.0
        write_kitti_png(layout.flow_occ_path(pid), flow)
        write_kitti_png(layout.flow_noc_path(pid), flow)
        obj = np.zeros((H, W), np.uint8)
        obj[28:44, 20:44] = 1
        _write_png(layout.obj_map_path(pid), obj)
    layout.write_meta({"source": {"kind": "test"}})
    return root


def tiny_config(data_root: Path, val_root: Path | None = None, **run: object) -> dict:
    """A resolved-config-shaped dict for a few fast iterations at 64 x 128."""
    cfg = {
        "name": "tiny",
        "seed": 3,
        "data": {"size": [H, W], "workers": 0,
                 "stages": [{"start": 0, "dataset": {"type": "sequences",
                                                      "root": str(data_root)}}],
                 "val": ([{"name": "bench", "type": "benchmark", "root": str(val_root)}]
                         if val_root else [])},
        "optim": {"iters": 6, "batch_size": 2,
                  "lr": [{"start": 0, "type": "constant", "lr": 1e-4},
                         {"start": 3, "type": "onecycle", "max_lr": 2e-4}]},
        "loss": {"stage1": 2},
        "ar": {"start": 2},
        "sem_aug": {"start": 3, "cache_size": 2},
        "run": {"ckpt_every": 3, "val_every": 3, "log_every": 1, "image_every": 3,
                "progress": False, "threads": 1, **run},
    }
    return cfg
