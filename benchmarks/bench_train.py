"""Seconds per training iteration, split by pass (first pass + photometric loss, AR pass,
semantic-augmentation pass, backward + optimiser step).

    python benchmarks/bench_train.py --size 256x832 --batch 4 --iters 3
    python benchmarks/bench_train.py --size 128x384 --batch 4 --device cuda
    python benchmarks/bench_train.py --size 128x384 --batch 2 --amp bf16 --compare-channels-last

Uses real synthetic frames (training.synth.render_pair) so the semantic pass finds objects;
the occluder cache is pre-filled (capacity 1) so every pass runs. Not a test.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time

import torch

PASSES = ("time/first_pass", "time/ar_pass", "time/sem_pass", "time/backward")


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="256x832")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--amp", default="none")
    ap.add_argument("--model", default="final")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--compare-channels-last", action="store_true",
                    help="alternate iterations between the contiguous and the channels-last "
                         "memory format (model and inputs) and report both and their ratio; "
                         "interleaved in one process, so shared load hits both alike")
    return ap.parse_args()


def bench_config(args: argparse.Namespace, h: int, w: int) -> dict:
    """Every pass from the first iteration, a one-entry occluder cache, no logging."""
    from training.config import resolve

    return resolve({
        "name": "bench", "model": {"variant": args.model},
        "data": {"size": [h, w], "workers": 0,
                 "stages": [{"start": 0, "dataset": {"type": "synthetic", "num_pairs": 10}}]},
        "optim": {"iters": 10**6, "batch_size": args.batch},
        "loss": {"stage1": 0}, "ar": {"start": 0}, "sem_aug": {"start": 0, "cache_size": 1},
        "run": {"device": args.device, "amp": args.amp, "tensorboard": False,
                "progress": False},
    })


def synthetic_batch(n: int, h: int, w: int) -> dict[str, torch.Tensor]:
    """`n` rendered pairs as a training batch (uint8 images, label maps)."""
    from training.synth import render_pair

    pairs = [render_pair(100 + i, size=(h, w)) for i in range(n)]
    return {
        "img1": torch.stack([torch.from_numpy(p["image1"]).permute(2, 0, 1) for p in pairs]),
        "img2": torch.stack([torch.from_numpy(p["image2"]).permute(2, 0, 1) for p in pairs]),
        "sem1": torch.stack([torch.from_numpy(p["sem1"]) for p in pairs]),
        "sem2": torch.stack([torch.from_numpy(p["sem2"]) for p in pairs]),
    }


def fill_cache(tr, batch: dict[str, torch.Tensor], h: int, w: int) -> None:
    """One real object per class from the batch, a synthetic one where the frames have none,
    so that the semantic pass always runs."""
    dev = tr.device
    img = batch["img1"].float().to(dev) / 255
    tr.cache.add_batch(img, batch["sem1"].to(dev),
                       torch.zeros(img.shape[0], 2, h, w, device=dev), tr.aug_cfg, tr.gen)
    for cls in tr.cache.classes:
        if not tr.cache.ready(cls):
            tr.cache.push(cls, {
                "img": torch.full((3, h // 8, w // 16), 128, dtype=torch.uint8, device=dev),
                "sem": torch.full((h // 8, w // 16), 13, dtype=torch.uint8, device=dev),
                "mask": torch.ones(h // 8, w // 16, dtype=torch.bool, device=dev),
                "pos": torch.tensor([h // 2, w // 2]),
                "flow": torch.tensor([3.0, 0.0], device=dev)}, tr.gen)


def timed_steps(tr, batch: dict[str, torch.Tensor], formats: list, warmup: int,
                iters: int) -> dict:
    """Per memory format, each pass's seconds and the total of every timed iteration;
    the formats alternate iteration by iteration."""
    samples = {f: {k: [] for k in (*PASSES, "total")} for f in formats}
    for i in range(len(formats) * (warmup + iters)):
        fmt = formats[i % len(formats)]
        tr.model.to(memory_format=fmt)
        step_batch = {k: v.contiguous(memory_format=fmt) if v.dim() == 4 else v
                      for k, v in batch.items()}
        t0 = time.perf_counter()
        logs = tr.step(step_batch)
        total = time.perf_counter() - t0
        if i // len(formats) >= warmup:
            for k in PASSES:
                samples[fmt][k].append(logs.get(k, 0.0))
            samples[fmt]["total"].append(total)
    return samples


def print_table(res: dict, args: argparse.Namespace) -> None:
    print(f"{res['size']} batch {args.batch} on {res['device']} ({res['threads']} threads, "
          f"{args.model}, amp {args.amp}): s/iteration, median of {args.iters}")
    cl = res.get("channels_last")
    print(f"  {'':<11} {'contiguous':>10}" + (f" {'channels-last':>14}" if cl else ""))
    for k in ("first_pass", "ar_pass", "sem_pass", "backward", "total"):
        print(f"  {k:<11} {res[k]:>10.3f}" + (f" {cl[k]:>14.3f}" if cl else ""))
    if cl:
        print(f"  channels-last / contiguous (total): {res['channels_last_ratio']:.3f}")


def main() -> None:
    args = parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    h, w = (int(v) for v in args.size.lower().split("x"))

    from training.trainer import Trainer

    formats = ([torch.contiguous_format, torch.channels_last] if args.compare_channels_last
               else [torch.contiguous_format])
    with tempfile.TemporaryDirectory() as tmp:
        tr = Trainer(bench_config(args, h, w), tmp)
        batch = synthetic_batch(args.batch, h, w)
        fill_cache(tr, batch, h, w)
        samples = timed_steps(tr, batch, formats, args.warmup, args.iters)

    def medians(fmt) -> dict:
        return {k.replace("time/", ""): statistics.median(v) for k, v in samples[fmt].items()}

    res = medians(torch.contiguous_format)
    if args.compare_channels_last:
        res["channels_last"] = medians(torch.channels_last)
        res["channels_last_ratio"] = res["channels_last"]["total"] / res["total"]
    res.update(size=f"{h}x{w}", batch=args.batch, device=str(tr.device),
               threads=torch.get_num_threads(), model=args.model, amp=args.amp)
    if args.json:
        print(json.dumps(res))
    else:
        print_table(res, args)


if __name__ == "__main__":
    main()
