"""Convert a released SemARFlow checkpoint (`model_ckpt.pth.tar`) into our format.

The network variant (semantic encoder depth, learned or bilinear upsampler) is read off
the tensor names; every tensor must then match that variant's layout exactly, and any
that do not are reported by name. The file is read with `torch.load(weights_only=True)`,
so nothing in it is executed.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("ckpt", type=Path, help="released checkpoint (model_ckpt.pth.tar)")
    parser.add_argument("out", type=Path, help="output checkpoint (.pt) in our format")
    parser.add_argument("--force", action="store_true",
                        help="replace OUT if it exists (only that file)")
    parser.add_argument("--note", default=None, help="free text stored in the metadata")


def run(args: argparse.Namespace) -> int:
    from semarflow_core.checkpoint import convert_official, save_checkpoint
    from semarflow_core.fileutil import check_outputs, refuse_existing

    check_outputs([args.ckpt], [args.out])  # never the input; a file, not a directory
    refuse_existing([args.out], args.force)  # a run's checkpoints/best.pt, say
    ckpt = convert_official(args.ckpt)
    if args.note:
        ckpt.metadata["note"] = args.note
    save_checkpoint(args.out, ckpt.config, ckpt.state_dict, ckpt.metadata)
    n = sum(v.numel() for v in ckpt.state_dict.values())
    print(f"wrote {args.out}: variant {ckpt.config.name} (sem_enc_layers="
          f"{ckpt.config.sem_enc_layers}, learned_upsampler={ckpt.config.learned_upsampler}), "
          f"{n:,} parameters")
    return 0
