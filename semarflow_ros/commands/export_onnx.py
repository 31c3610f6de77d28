"""Export a checkpoint to an ONNX model (network + one-hot encoding, forward flow output 0).

Inputs `image1`, `image2` (1 x 3 x H x W float32 RGB in [0, 1]) and, for models with
semantics, `labels1`, `labels2` (1 x H x W int64 trainIds, 255 = ignore); output `flow`
(1 x 2 x H x W, pixels at network resolution). The size is fixed at export (--size).
After writing, the model is run once with ONNX Runtime and compared with PyTorch.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from semarflow_core.errors import InputError

from . import network_size_arg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", type=Path, help="output .onnx file")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="checkpoint (default: the bundled model)")
    parser.add_argument("--size", type=network_size_arg, default=None, metavar="HxW",
                        help="network input size, multiples of 64 (default: the model's "
                             "recommended size; 256x832 unless its metadata says otherwise)")
    parser.add_argument("--force", action="store_true",
                        help="replace OUT if it exists (only that file)")
    parser.add_argument("--no-check", action="store_true",
                        help="skip the ONNX Runtime vs PyTorch comparison")


def compare_with_torch(model, onnx_path: Path, size: tuple[int, int], seed: int = 0) -> float:
    """Max |flow difference| in px between ONNX Runtime and PyTorch on random inputs."""
    import onnxruntime as ort
    import torch

    from semarflow_core.model import one_hot_labels

    g = torch.Generator().manual_seed(seed)
    h, w = size
    img1 = torch.rand(1, 3, h, w, generator=g)
    img2 = torch.roll(img1, 3, dims=3)
    lab1 = torch.randint(0, 19, (1, h, w), generator=g)
    lab1[:, : h // 8] = 255
    lab2 = torch.roll(lab1, 3, dims=2)
    feeds = {"image1": img1.numpy(), "image2": img2.numpy()}
    sem = (None, None)
    if model.config.uses_semantics:
        feeds.update(labels1=lab1.numpy(), labels2=lab2.numpy())
        sem = (one_hot_labels(lab1), one_hot_labels(lab2))
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    got = sess.run(["flow"], feeds)[0]
    with torch.inference_mode():
        want = model.float().eval()(img1, img2, *sem, finest_only=True)["flows_fw"][0]
    return float(abs(torch.from_numpy(got) - want).max())


def run(args: argparse.Namespace) -> int:
    if args.out.suffix.lower() != ".onnx":
        raise InputError(f"output must be a .onnx file, got {args.out}")
    from semarflow_core.bundled_model import check_bundled
    from semarflow_core.checkpoint import load_checkpoint
    from semarflow_core.estimator import DEFAULT_CHECKPOINT, recommended_input_size
    from semarflow_core.fileutil import atomic_write, check_outputs, refuse_existing
    from semarflow_core.model.export import export_onnx

    path = args.checkpoint if args.checkpoint is not None else check_bundled(DEFAULT_CHECKPOINT)
    check_outputs([path], [args.out])
    refuse_existing([args.out], args.force)
    ckpt = load_checkpoint(path)
    size = args.size or recommended_input_size(ckpt)
    model = ckpt.build_model()
    with atomic_write(args.out) as tmp:
        export_onnx(model, tmp, size)
        if not args.no_check:
            diff = compare_with_torch(model, tmp, size)
            if diff != diff or diff == float("inf"):  # a NaN comparison never passes
                raise InputError("the exported model's output is not finite (NaN or Inf; "
                                 "non-finite weights?); not writing the model")
            if diff > 0.01:
                raise InputError(f"ONNX Runtime output differs from PyTorch by {diff:.4f} px "
                                 "(> 0.01); not writing the model")
    msg = "" if args.no_check else f"; ONNX Runtime vs PyTorch max diff {diff:.2e} px"
    print(f"wrote {args.out} ({size[0]}x{size[1]}, {model.config.name}{msg})")
    return 0
