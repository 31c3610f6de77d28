"""The ``synthetic`` dataset: pairs rendered on the fly by training.synth, with an optional
on-disk cache per generator version and camera, and the ``camera`` option that renders
them through another rig (training.synth.domain)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from torch.utils.data import Dataset

from semarflow_core.errors import DatasetError, InputError
from training.pair_datasets import to_item


class SyntheticPairs(Dataset):
    """Pairs rendered on the fly by `training.synth.render_pair(seed, size, noise)`.

    Item i uses seed ``seed_offset + i``. Training seeds are checked against the seeds the
    synth package reserves for evaluation (synth-val); validation uses those. With
    `cache_dir`, every rendered pair is stored in its sub-directory of the generator
    version (`GENERATOR_VERSION`; compressed .npz, atomic) and reused
    by later epochs, workers and resumed runs, since rendering costs about a second per
    pair on a CPU.
    """

    def __init__(self, size, num_pairs: int = 100000, seed_offset: int = 0,
                 noise: bool = True, with_gt: bool = False,
                 cache_dir: str | Path | None = None, evaluation: bool | None = None,
                 generator: int = 1, camera: dict[str, float] | None = None) -> None:
        try:
            from training.synth import check_training_seeds, generator_name, render_pair
        except ImportError as exc:
            raise DatasetError(f"synthetic dataset needs training.synth.render_pair ({exc})"
                               ) from None
        self.render = render_pair
        self.size = (int(size[0]), int(size[1]))
        self.num_pairs = int(num_pairs)
        self.seed_offset = int(seed_offset)
        if self.num_pairs < 1:
            raise DatasetError(f"synthetic dataset: num_pairs must be >= 1, got {num_pairs}")
        self.evaluation = with_gt if evaluation is None else bool(evaluation)
        if not self.evaluation:
            try:
                check_training_seeds(range(self.seed_offset, self.seed_offset + self.num_pairs))
            except Exception as exc:
                raise DatasetError(f"synthetic training dataset: {exc}") from None
        self.noise = bool(noise)
        self.with_gt = with_gt
        self.has_semantics = True
        try:  # generator 1, 2 or 3 (training.synth.GENERATORS)
            version = generator_name(generator)
        except Exception as exc:
            raise DatasetError(f"synthetic dataset: {exc}") from None
        self.generator = generator
        self.domain, camera_tag = _camera_domain(camera)
        # one sub-directory per generator version (a changed renderer never reuses old
        # pairs) and per camera geometry
        self.cache_dir = Path(cache_dir) / (version + camera_tag) if cache_dir else None
        if self.cache_dir is not None:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
        self.name = f"synthetic[{seed_offset}:{seed_offset + num_pairs}]"

    def __len__(self) -> int:
        return self.num_pairs

    def cache_path(self, seed: int) -> Path | None:
        """Where the pair of `seed` is cached (None without a cache)."""
        if self.cache_dir is None:
            return None
        h, w = self.size
        return self.cache_dir / f"{seed}_{h}x{w}_{int(self.noise)}.npz"

    def ensure_cached(self, idx: int) -> None:
        """Render item `idx` into the cache unless it is there (training.prerender)."""
        path = self.cache_path(self.seed_offset + int(idx))
        if path is None or not path.is_file():
            self._render(self.seed_offset + int(idx))

    def _render(self, seed: int) -> dict[str, np.ndarray]:
        keys = ("image1", "image2", "sem1", "sem2", "flow_occ", "valid_occ", "valid_noc",
                "obj_map")
        path = self.cache_path(seed)
        if path is not None and path.is_file():
            try:
                with np.load(path) as z:
                    return {k: z[k] for k in keys}
            except (OSError, ValueError, KeyError):
                pass  # a damaged cache entry is rendered again
        d = self.render(seed, size=self.size, noise=self.noise, generator=self.generator,
                        domain=self.domain)
        d = {k: np.asarray(d[k]) for k in keys}
        if path is not None:
            from semarflow_core.fileutil import atomic_write

            with atomic_write(path) as tmp, open(tmp, "wb") as fh:
                np.savez_compressed(fh, **d)
        return d

    def __getitem__(self, idx: int) -> dict[str, Any]:
        d = self._render(self.seed_offset + int(idx))
        item: dict[str, Any] = to_item(d["image1"], d["image2"], d["sem1"], d["sem2"])
        if self.with_gt:
            item.update(flow=d["flow_occ"].astype(np.float32),
                        valid_occ=d["valid_occ"].astype(bool),
                        valid_noc=d["valid_noc"].astype(bool),
                        obj_map=d["obj_map"] > 0, sem_orig=d["sem1"])
        return item


CAMERA_KEYS = ("focal_scale", "camera_height", "pitch_deg")  # the rig's geometry
LIGHT_KEYS = ("color_cast", "exposure", "dusk")  # the sensor's colours and the light


def _camera_domain(camera: dict[str, Any] | None) -> tuple[Any, str]:
    """The capture domain of a synthetic set's ``camera`` option and the cache sub-directory
    suffix that keeps its pairs apart; (None, "") for the default camera.

    The rig's geometry (`focal_scale` = fx / (0.58 W), `camera_height` in metres,
    `pitch_deg` nose down) and, optionally, its light (`color_cast` R, G, B gains,
    `exposure`, `dusk` 0..1); see training.synth.domain. Geometry-only cameras keep the
    suffix they always had (``-cam-F-H-P``), so existing caches stay valid."""
    if not camera:
        return None, ""
    from training.synth import CaptureDomain

    allowed = (*CAMERA_KEYS, *LIGHT_KEYS)
    if not isinstance(camera, dict) or set(camera) - set(allowed):
        raise DatasetError(f"synthetic dataset: camera takes {', '.join(allowed)}, "
                           f"got {camera!r}")
    try:
        dom = CaptureDomain.from_dict(camera)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"synthetic dataset: camera {camera!r}: {exc}") from None
    except InputError as exc:  # a value out of its range
        raise DatasetError(f"synthetic dataset: {exc}") from None
    if dom.is_default:
        return None, ""
    tag = "-cam-" + "-".join(f"{getattr(dom, k):g}" for k in CAMERA_KEYS)
    neutral = CaptureDomain()
    if any(getattr(dom, k) != getattr(neutral, k) for k in LIGHT_KEYS):
        cast = "-".join(f"{c:g}" for c in dom.color_cast)
        tag += f"-light-{cast}-{dom.exposure:g}-{dom.dusk:g}"
    return dom, tag
