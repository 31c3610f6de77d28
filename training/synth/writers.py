"""Write synthetic data to disk: a KITTI-2015-style flow benchmark or driving sequences,
both through `semarflow_core.dataset_layout`, into a fresh directory that replaces the
output only when complete (`staged_output`)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np

from semarflow_core.dataset_layout import (
    BENCHMARK_FORMAT,
    SEQUENCE_FORMAT,
    FlowBenchmarkLayout,
    SequenceLayout,
    frame_name,
)
from semarflow_core.errors import DatasetError, InputError
from semarflow_core.fileutil import atomic_write, replace_dir, report_kept, staging_dir
from semarflow_core.flow_io import write_kitti_png

from .api import (
    MAX_SEQUENCE_FRAMES,
    check_size,
    generator_name,
    render_pair,
    render_sequence,
)
from .camera import CAMERA_HEIGHT, Intrinsics
from .scene import FRAME_RATE_HZ

Progress = Callable[[int, int], None]


def write_png(path: Path, array: np.ndarray) -> None:
    """Write an RGB (H x W x 3) or single-channel uint8 image as PNG, atomically."""
    img = array[..., ::-1] if array.ndim == 3 else array
    with atomic_write(path) as tmp:
        if not cv2.imwrite(os.fspath(tmp), np.ascontiguousarray(img)):
            raise DatasetError(f"{path}: could not write PNG")


def _is_ours(path: Path) -> bool:
    try:
        meta = json.loads((path / "meta.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and meta.get("format") in (BENCHMARK_FORMAT, SEQUENCE_FORMAT)


# the top-level folders write_benchmark writes (replaced by --force, with meta.json and
# the sequence folders a sequences dataset's meta.json lists; docs/data_safety.md)
_BENCHMARK_NAMES = ("image_2", "flow_occ", "flow_noc", "obj_map", "semantic", "meta.json")


def _own_names(target: Path) -> list[str]:
    """Names in the existing dataset `target` that this tool wrote (never a user's file)."""
    names = list(_BENCHMARK_NAMES)
    try:
        meta = json.loads((target / "meta.json").read_text())
    except (OSError, ValueError):
        return names
    seqs = meta.get("sequences") if isinstance(meta, dict) else None
    if isinstance(seqs, list):
        names += [s for s in seqs
                  if isinstance(s, str) and "/" not in s and s not in ("", ".", "..")]
    return names


@contextlib.contextmanager
def staged_output(out: str | os.PathLike[str], force: bool = False) -> Iterator[Path]:
    """Yield a temporary directory beside `out`; on success it replaces `out`.

    `out` must not exist or be empty, unless `force` is set and `out` is a dataset this
    tool wrote (has our meta.json) — any other non-empty directory is never deleted. On
    failure the temporary directory is removed and `out` is left as it was."""
    target = Path(out)
    if target.exists() and not target.is_dir():
        raise InputError(f"{target}: exists and is not a directory")
    if target.is_dir() and any(target.iterdir()):
        if not force:
            raise InputError(f"{target}: directory is not empty (pass --force to replace it)")
        if not _is_ours(target):
            raise InputError(f"{target}: not empty and not a semarflow dataset; refusing to "
                             "replace it even with --force")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = staging_dir(target)
    try:
        yield tmp
        report_kept(target, replace_dir(target, tmp, _own_names(target)))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _map(fn: Callable, items: list, jobs: int, progress: Progress | None,
         weights: list[int] | None = None) -> list:
    """[fn(*item) for item in items], in `jobs` worker processes when jobs > 1; results
    keep the order of `items` (so the output never depends on `jobs`)."""
    weights = weights or [1] * len(items)
    total, done = sum(weights), 0
    if jobs <= 1 or len(items) <= 1:
        out = []
        for item, wgt in zip(items, weights, strict=True):
            out.append(fn(*item))
            done += wgt
            if progress:
                progress(done, total)
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results: list = [None] * len(items)
    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(fn, *item): i for i, item in enumerate(items)}
        try:
            for fut in as_completed(futures):
                i = futures[fut]
                results[i] = fut.result()
                done += weights[i]
                if progress:
                    progress(done, total)
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
    return results


def _write_pair(root: str, index: int, seed: int, size: tuple[int, int], noise: bool,
                generator: int = 1) -> dict:
    lay = FlowBenchmarkLayout(root)
    pid = frame_name(index)
    d = render_pair(seed, size, noise=noise, generator=generator)
    write_png(lay.image_path(pid, 10), d["image1"])
    write_png(lay.image_path(pid, 11), d["image2"])
    write_png(lay.semantic_path(pid, 10), d["sem1"])
    write_png(lay.semantic_path(pid, 11), d["sem2"])
    write_kitti_png(lay.flow_occ_path(pid), d["flow_occ"], d["valid_occ"])
    write_kitti_png(lay.flow_noc_path(pid), d["flow_occ"], d["valid_noc"])
    write_png(lay.obj_map_path(pid), d["obj_map"])
    m = d["meta"]
    return {"id": pid, "seed": int(seed), "pose1": m["pose1"], "pose2": m["pose2"],
            "ego_speed_mps": m["ego_speed_mps"], "ego_yaw_rate": m["ego_yaw_rate"],
            "moving_objects": m["moving_objects"],
            "valid_occ_fraction": round(float(d["valid_occ"].mean()), 6),
            "valid_noc_fraction": round(float(d["valid_noc"].mean()), 6)}


def write_benchmark(root: str | os.PathLike[str], seeds: list[int] | range,
                    size: tuple[int, int], noise: bool = False, split: str | None = None,
                    progress: Progress | None = None, jobs: int = 1, generator: int = 1) -> dict:
    """Render one pair per seed into `root` (KITTI 2015 layout); returns the meta dict.
    `jobs` > 1 renders in that many processes (same files as with one); `generator` 1, 2 or 3
    (training.synth.api.GENERATORS; meta.json names it)."""
    h, w = check_size(size)
    name = generator_name(generator)
    lay = FlowBenchmarkLayout(root)
    seeds = [int(s) for s in seeds]
    items = [(os.fspath(root), i, seed, (h, w), noise, generator)
             for i, seed in enumerate(seeds)]
    pairs = _map(_write_pair, items, jobs, progress)
    meta = {
        "generator": name, "split": split, "seeds": seeds,
        "size": [h, w], "intrinsics": Intrinsics.kitti_like(h, w).to_dict(),
        "camera_height_m": CAMERA_HEIGHT, "frame_rate_hz": FRAME_RATE_HZ, "noise": noise,
        "label_format": "trainid", "flow": "frame 10 -> frame 11, pixels; sky has no ground "
        "truth; flow_noc = visible in both frames and inside frame 11", "pairs": pairs,
    }
    lay.write_meta(meta)
    return meta


def _write_sequence(root: str, name: str, seed: int, length: int, size: tuple[int, int],
                    noise: bool, generator: int = 1) -> str:
    lay = SequenceLayout(root)
    rows = []
    for item in render_sequence(seed, length, size, noise=noise, generator=generator):
        frame = frame_name(item["index"])
        write_png(lay.image_path(name, frame), item["image"])
        write_png(lay.semantic_path(name, frame), item["semantic"])
        rows.append((frame, item["stamp_ns"]))
    lay.write_index(name, rows)
    return name


def write_sequences(root: str | os.PathLike[str], seeds: list[int] | range, length: int,
                    size: tuple[int, int], noise: bool = True, val_fraction: float = 0.0,
                    progress: Progress | None = None, jobs: int = 1, generator: int = 1) -> dict:
    """Render one sequence of `length` frames per seed into `root` (sequence layout) with
    `generator` 1, 2 or 3."""
    h, w = check_size(size)
    gen_name = generator_name(generator)
    if not 1 <= length <= MAX_SEQUENCE_FRAMES:
        raise InputError(f"sequence length must be 1..{MAX_SEQUENCE_FRAMES}, got {length}")
    lay = SequenceLayout(root)
    seeds = [int(s) for s in seeds]
    items = [(os.fspath(root), f"synth_{seed:07d}", seed, length, (h, w), noise, generator)
             for seed in seeds]
    names = _map(_write_sequence, items, jobs, progress, [length] * len(items))
    n_val = round(len(names) * val_fraction)
    meta = {
        "sequences": names,
        "split": {"train": names[: len(names) - n_val], "val": names[len(names) - n_val:]},
        "source": {"generator": gen_name, "seeds": seeds,
                   "length": length, "size": [h, w], "noise": noise,
                   "frame_rate_hz": FRAME_RATE_HZ,
                   "intrinsics": Intrinsics.kitti_like(h, w).to_dict()},
    }
    lay.write_meta(meta)
    return meta
