"""Fixed frame pairs and the bundled model's CPU fp32 flow on them, kept in the tree.

The GPU run checks every inference variant against these flows (mean and maximum
endpoint distance), so parity is measured against the CPU, not against another GPU
number. One file per network size, ``reference/ref_HxW.npz``: the frames as PNG bytes
(lossless, exact), the label maps, and the flow of `SemARFlow.forward(finest_only=True)`
in eager fp32 on the CPU, quantised to 1/256 px (int32; at most 0.002 px off), plus
``meta`` (JSON: scene seeds, generator, the checkpoint's sha256, torch version).

    python benchmarks/device_run.py --write-reference   # after the bundled model changes
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

REFERENCE_DIR = Path(__file__).resolve().parent / "reference"
FLOW_SCALE = 256  # flows stored as round(flow * FLOW_SCALE), int32
# network size -> synth-val scene seeds: two full-size pairs, one large, two tiny (CPU dry run)
REFERENCE_SEEDS = {(256, 832): (1_000_000, 1_000_001), (384, 1280): (1_000_002,),
                   (64, 192): (1_000_003, 1_000_004)}
GENERATOR = 1  # synth-val's generator


@dataclass
class RefPair:
    """One frame pair at network size: uint8 RGB frames, trainId maps, CPU fp32 flow."""

    img1: np.ndarray
    img2: np.ndarray
    sem1: np.ndarray
    sem2: np.ndarray
    flow: np.ndarray  # H x W x 2 float32, pixels


def reference_path(size: tuple[int, int]) -> Path:
    return REFERENCE_DIR / f"ref_{size[0]}x{size[1]}.npz"


def file_sha256(path: str | Path) -> str:
    """Hex sha256 of a file (the bundled model's check, semarflow_core/bundled_model.py)."""
    from semarflow_core.bundled_model import sha256_of

    return sha256_of(path)


def model_inputs(pair: RefPair, device: torch.device | str, dtype: torch.dtype = torch.float32,
                 channels_last: bool = False) -> tuple[torch.Tensor, ...]:
    """(img1, img2, one-hot sem1, one-hot sem2) as the network takes them (docs/method.md)."""
    from semarflow_core.model import one_hot_labels

    imgs = [torch.from_numpy(i).permute(2, 0, 1)[None].float() / 255.0
            for i in (pair.img1, pair.img2)]
    sems = [one_hot_labels(torch.from_numpy(s)[None]) for s in (pair.sem1, pair.sem2)]
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    return tuple(x.to(device=device, dtype=dtype).contiguous(memory_format=fmt)
                 for x in (*imgs, *sems))


@torch.no_grad()
def cpu_reference_flow(model: torch.nn.Module, pair: RefPair) -> np.ndarray:
    """The flow the reference stores: eager fp32 forward on the CPU, finest output."""
    out = model(*model_inputs(pair, "cpu"), finest_only=True)["flows_fw"][0]
    return out[0].permute(1, 2, 0).numpy().astype(np.float32)


def _png(img: np.ndarray) -> np.ndarray:
    ok, buf = cv2.imencode(".png", img[..., ::-1] if img.ndim == 3 else img,
                           [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.reshape(-1)


def _unpng(buf: np.ndarray) -> np.ndarray:
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    return img[..., ::-1].copy() if img.ndim == 3 else img


def write_reference(size: tuple[int, int], checkpoint: str | Path | None = None) -> Path:
    """Render the size's scenes, run the CPU fp32 model on them and store the file."""
    from semarflow_core.checkpoint import load_checkpoint
    from semarflow_core.estimator import DEFAULT_CHECKPOINT
    from semarflow_core.fileutil import atomic_write
    from training.synth import render_pair

    ckpt_path = Path(checkpoint or DEFAULT_CHECKPOINT)
    model = load_checkpoint(ckpt_path).build_model().float().eval()
    arrays: dict[str, Any] = {}
    seeds = REFERENCE_SEEDS[tuple(size)]
    for k, seed in enumerate(seeds):
        d = render_pair(seed, size=tuple(size), noise=False, generator=GENERATOR)
        pair = RefPair(d["image1"], d["image2"], d["sem1"].astype(np.uint8),
                       d["sem2"].astype(np.uint8), np.zeros(0))
        flow = cpu_reference_flow(model, pair)
        arrays.update({f"png1_{k}": _png(pair.img1), f"png2_{k}": _png(pair.img2),
                       f"sem1_{k}": pair.sem1, f"sem2_{k}": pair.sem2,
                       f"flow_{k}": np.round(flow * FLOW_SCALE).astype(np.int32)})
    meta = {"size": list(size), "seeds": list(seeds), "generator": GENERATOR,
            "flow_scale": FLOW_SCALE, "checkpoint_sha256": file_sha256(ckpt_path),
            "torch": torch.__version__, "forward": "eager fp32 on the CPU, finest_only"}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    path = reference_path(size)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


def load_reference(size: tuple[int, int]) -> tuple[list[RefPair], dict[str, Any]]:
    """The pairs and metadata stored for `size`; FileNotFoundError when there are none."""
    path = reference_path(size)
    with np.load(path) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        pairs = []
        for k in range(len(meta["seeds"])):
            flow = z[f"flow_{k}"].astype(np.float32) / float(meta["flow_scale"])
            pairs.append(RefPair(_unpng(z[f"png1_{k}"]), _unpng(z[f"png2_{k}"]),
                                 z[f"sem1_{k}"], z[f"sem2_{k}"], flow))
    return pairs, meta


def flow_difference(flow: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """Mean and maximum endpoint distance (px) between two H x W x 2 flows."""
    d = np.linalg.norm(flow.astype(np.float64) - ref.astype(np.float64), axis=-1)
    return {"mean_px": float(d.mean()), "max_px": float(d.max())}
