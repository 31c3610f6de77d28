"""Bag tool throughput: `replay` against the bare estimator in the same run, and
`bag2dataset` frames per second.

    .venv/bin/python benchmarks/bench_bags.py [--pairs 12] [--size 256x832] [--checkpoint C]

A synthetic bag (textured scene translating with exact ground truth, `bags.synthetic`)
is written to a temporary directory. The same `FlowEstimator` object first runs over the
decoded frames in memory (bare model), then `replay_bag` runs over the bag (decode, sync,
model, boundaries, colour, encode, write). Overhead = replay time / bare time - 1; the
target is <= 10 %. Without --checkpoint the bundled model is used if present, else a
random-init final model (speed does not depend on the weights).
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path


def _size(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.lower().split("x"))
    return h, w


def _estimator(args: argparse.Namespace, tmp: Path):
    from semarflow_core.checkpoint import save_checkpoint
    from semarflow_core.estimator import DEFAULT_CHECKPOINT, FlowEstimator
    from semarflow_core.model import ModelConfig, build_model

    ckpt = args.checkpoint
    if ckpt is None and not Path(DEFAULT_CHECKPOINT).exists():
        cfg = ModelConfig.final()
        ckpt = tmp / "random_final.pt"
        save_checkpoint(ckpt, cfg, build_model(cfg).state_dict(), {"note": "random init"})
    return FlowEstimator(checkpoint=ckpt, device=args.device, precision=args.precision,
                         input_size=args.input_size)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=12, help="frame pairs in the bag")
    p.add_argument("--size", type=_size, default=(256, 832), help="camera image size HxW")
    p.add_argument("--input-size", type=_size, default=(256, 832), help="network size HxW")
    p.add_argument("--checkpoint", type=Path, default=None)
    p.add_argument("--device", default="auto")
    p.add_argument("--precision", default="fp32")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--dataset-frames", type=int, default=60, help="frames for bag2dataset")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()

    import torch

    from bags.reader import BagReader
    from bags.replay import replay_bag
    from bags.synthetic import write_translation_bag
    from bags.to_dataset import ConvertOptions, convert_bags
    from bags.typesys import header_stamp_ns
    from semarflow_core import image_msg

    torch.set_num_threads(args.threads)
    result: dict = {"machine": f"{platform.processor() or platform.machine()}, "
                               f"{torch.get_num_threads()} torch threads",
                    "size": list(args.size), "input_size": list(args.input_size)}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bag = write_translation_bag(tmp / "bench", n=args.pairs + 1, size=args.size,
                                    shift=(3, 1))
        est = _estimator(args, tmp)
        result["device"], result["precision"] = est.device, est.precision
        frames, labels = [], []
        with BagReader(bag) as r:
            for m in r.messages(["/camera/image_raw", "/camera/semantic"]):
                if m.topic == "/camera/image_raw":
                    frames.append((header_stamp_ns(m.msg), image_msg.image_to_rgb(m.msg)))
                else:
                    labels.append(image_msg.image_to_labels(m.msg))
        est.estimate(frames[0][1], frames[1][1], labels[0], labels[1])  # warm-up
        t0 = time.perf_counter()
        for i in range(1, len(frames)):
            est.estimate(frames[i - 1][1], frames[i][1], labels[i - 1], labels[i])
        bare = time.perf_counter() - t0
        t0 = time.perf_counter()
        s = replay_bag(bag, tmp / "out", estimator=est, progress=False)
        rep = time.perf_counter() - t0
        assert s.pairs_processed == args.pairs
        result.update({
            "pairs": args.pairs,
            "bare_estimator_fps": args.pairs / bare,
            "replay_fps": args.pairs / rep,
            "replay_overhead_pct": 100.0 * (rep / bare - 1.0),
            "replay_model_s": s.model_s,
            "replay_post_thread_s": s.post_s,
            "replay_overhead_vs_own_model_pct": 100.0 * (rep / s.model_s - 1.0),
            "replay_total_s": rep,
            "replay_EPE_all": (s.metrics or {}).get("EPE_all"),
        })
        # bag2dataset: frames per second, with and without the DIS static-frame filter
        big = write_translation_bag(tmp / "ds_bag", n=args.dataset_frames, size=args.size,
                                    shift=(3, 1), seed=1)
        for name, opts in [("bag2dataset_fps", ConvertOptions()),
                           ("bag2dataset_minflow_fps", ConvertOptions(min_flow_px=1.0))]:
            t0 = time.perf_counter()
            cs = convert_bags([big], tmp / name, opts, progress=False)
            result[name] = cs.frames / (time.perf_counter() - t0)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"machine: {result['machine']}; device {result['device']} {result['precision']}")
    print(f"images {args.size[0]}x{args.size[1]}, network {args.input_size[0]}x"
          f"{args.input_size[1]}, {args.pairs} pairs")
    print(f"bare estimator : {result['bare_estimator_fps']:.2f} pairs/s")
    print(f"replay         : {result['replay_fps']:.2f} pairs/s "
          f"(overhead {result['replay_overhead_pct']:+.1f} % vs bare; "
          f"{result['replay_overhead_vs_own_model_pct']:+.1f} % vs its own model time; "
          "target <= 10 %)")
    print(f"  replay model {result['replay_model_s']:.2f} s, post-processing + writing "
          f"{result['replay_post_thread_s']:.2f} s (second thread), total "
          f"{result['replay_total_s']:.2f} s")
    print(f"bag2dataset    : {result['bag2dataset_fps']:.1f} frames/s "
          f"({result['bag2dataset_minflow_fps']:.1f} with --min-flow-px)")


if __name__ == "__main__":
    main()
