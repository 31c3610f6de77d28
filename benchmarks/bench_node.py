"""Flow node overhead: end-to-end latency against the bare FlowEstimator, same machine, same run.

For each input size the script starts `flow_node` (network size 256 x 832, CPU by
default) on an isolated ROS domain, publishes frame pairs one at a time (each pair waits
for the previous flow, so nothing queues) and reads three numbers:
  node latency   from the node's /diagnostics: second message of a pair received ->
                 `flow` published (decode, sync, inference, flow encoding, publish)
  node inference the FlowEstimator call inside the node
  round trip     harness publishes the second message -> harness receives `flow`
                 (adds DDS transport of the image in and the flow out)
After each pair it times the bare `FlowEstimator.estimate` on the same frames in this
process while the node is idle (so both see the same machine load) and reports
overhead = node latency / bare estimator - 1, and the node's own overhead
(latency / its inference time - 1), which shared-machine noise affects least.

With `--burst S` it then publishes frames for S seconds at ten times the rate the node
processes them and reports what a burst costs (measured here, not asserted in the tests):
input and output rates, pairs dropped as busy, the node's resident memory before and
after, and the round-trip latency of the first and the last third of the flows (flat
when the node drops stale pairs instead of queueing them).

    python benchmarks/bench_node.py --pairs 10 --sizes 832x256,1242x375
    python benchmarks/bench_node.py --pairs 4 --sizes 160x96 --network 64x128 --burst 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pairs", type=int, default=10, help="timed frame pairs per size")
    p.add_argument("--sizes", default="832x256,1242x375", help="input sizes WxH, comma separated")
    p.add_argument("--network", default="256x832", help="network input HxW (multiples of 64)")
    p.add_argument("--checkpoint", default="", help="checkpoint (default: a random-init final)")
    p.add_argument("--device", default="cpu", help="torch device for node and estimator")
    p.add_argument("--engine", default="auto", help="engine of node and estimator (auto: "
                   "openvino on the CPU)")
    p.add_argument("--precision", default="auto", help="precision of node and estimator")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads of node and bare estimator (1: steadiest on a shared CPU)")
    p.add_argument("--burst", type=float, default=0.0, metavar="S",
                   help="after the timed pairs, a burst of S seconds at 10x the node's rate")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p.parse_args(argv)


def burst(harness, node_pid: int, frames, seconds: float, period_s: float, stamp: int,
          make_msg, mono8_to_fields, rgb_to_fields, stamp_of) -> dict:
    """Publish frames every `period_s` for `seconds`; rates, drops, memory, latency."""
    import numpy as np
    import psutil

    proc = psutil.Process(node_pid)
    msgs = [(make_msg(mono8_to_fields(lab), 0), make_msg(rgb_to_fields(rgb), 0))
            for rgb, lab in frames]
    before = harness.status("", after=time.monotonic(), timeout=5)[2]
    rss0 = proc.memory_info().rss
    sent: dict[int, float] = {}
    t_end, k, next_send = time.monotonic() + seconds, 0, time.perf_counter()
    while time.monotonic() < t_end:
        sem, img = msgs[k % 2]
        stamp += 1_000_000
        for m in (sem, img):
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        harness.publish("/semantic", sem)
        sent[stamp] = harness.publish("/image", img)
        k += 1
        next_send += period_s
        time.sleep(max(0.0, next_send - time.perf_counter()))
    time.sleep(1.0)
    rss1 = proc.memory_info().rss
    with harness.lock:
        lat = [(recv - sent[stamp_of(m)]) * 1e3 for recv, m in harness.received["/flow"]
               if stamp_of(m) in sent]
    after = harness.status("", after=time.monotonic(), timeout=5)[2]
    third = max(len(lat) // 3, 1)
    return {
        "burst_s": seconds, "pairs_in_per_s": round(len(sent) / seconds, 1),
        "flows_out_per_s": round(len(lat) / seconds, 1),
        "dropped_busy": int(after["dropped_busy"]) - int(before["dropped_busy"]),
        "rss_before_mib": round(rss0 / 2**20), "rss_after_mib": round(rss1 / 2**20),
        "latency_first_third_ms": round(float(np.median(lat[:third])), 1) if lat else None,
        "latency_last_third_ms": round(float(np.median(lat[-third:])), 1) if lat else None,
        "latency_max_ms": round(max(lat), 1) if lat else None,
        "pending_images": int(after["pending_images"]),
    }


def _test_frames(w: int, h: int) -> list:
    """Two (rgb, labels) frames of random texture with a car box moving 8 px between them."""
    import numpy as np

    rng = np.random.default_rng(0)
    frames = []
    for k in range(2):
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        lab = np.full((h, w), 0, np.uint8)
        lab[h // 3:2 * h // 3, w // 4 + 8 * k:w // 2 + 8 * k] = 13
        frames.append((rgb, lab))
    return frames


def _start_node(args: argparse.Namespace, ckpt: Path, net: tuple[int, int], env: dict,
                log) -> subprocess.Popen:
    """`flow_node` on the bench's estimator settings, reliable QoS, no frame-gap limit."""
    return subprocess.Popen(
        [sys.executable, "-m", "semarflow_ros.flow_node", "--ros-args",
         "-p", f"checkpoint:={ckpt}", "-p", f"device:={args.device}",
         "-p", f"engine:={args.engine}", "-p", f"precision:={args.precision}",
         "-p", f"input_height:={net[0]}", "-p", f"input_width:={net[1]}",
         "-p", "max_frame_gap:=3600.0", "-p", "qos_reliability:=reliable"],
        cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)


def _timed_pairs(harness, nh, frames: list, pairs: int, bare_timer, tmp: Path
                 ) -> tuple[list[float], list[float], int]:
    """Publish pairs one at a time (3 warm-up pairs first); per timed pair the round trip
    and the bare estimator's time on the same frames. Returns (trips, bare, last stamp)."""
    from semarflow_core.image_msg import mono8_to_fields, rgb_to_fields

    stamp = 1_000_000_000
    trips, bare = [], []
    received = harness.received["/flow"]
    for k in range(-1, pairs + 3):  # frame -1 starts the first pair; 3 warm up
        rgb, lab = frames[k % 2]
        stamp += 100_000_000
        harness.publish("/semantic", nh.make_msg(mono8_to_fields(lab), stamp))
        t0 = harness.publish("/image", nh.make_msg(rgb_to_fields(rgb), stamp))
        if k < 0:
            time.sleep(0.5)
            continue
        got = harness.wait(lambda s=stamp, rec=received: next(
            (r for r, m in rec if nh.stamp_of(m) == s), None), 120)
        if got is None:
            raise SystemExit(f"no flow for pair {k}; see {tmp}")
        time.sleep(0.2)  # let flow_color/motion_boundary go out before the next pair
        # the bare estimator on the same pair while the node is idle (same load)
        bare_ms = bare_timer(frames[(k - 1) % 2], frames[k % 2])
        if k >= 3:
            trips.append((got - t0) * 1e3)
            bare.append(bare_ms)
    return trips, bare, stamp


def _result(args: argparse.Namespace, size: tuple[int, int], st: dict, trips: list[float],
            bare: list[float]) -> dict:
    """One size's row: the node's latency and inference (its /diagnostics), the round
    trip and the bare estimator (medians), and the overheads."""
    w, h = size
    net_h, net_w = (int(v) for v in args.network.lower().split("x"))
    bare_ms = statistics.median(bare)
    lat_ms = float(st["latency_mean_ms"])  # mean over the last 100 outputs (incl. warm-up)
    return {
        "input": f"{w}x{h}", "network": f"{net_h}x{net_w}", "device": args.device,
        "engine": st["engine"], "precision": st["precision"],
        "threads": args.threads, "pairs": args.pairs,
        "bare_estimator_ms": round(bare_ms, 1),
        "node_latency_ms": round(lat_ms, 1),
        "node_inference_ms": float(st["inference_mean_ms"]),
        "round_trip_ms": round(statistics.median(trips), 1),
        "overhead_pct": round(100.0 * (lat_ms / bare_ms - 1.0), 1),
        "overhead_vs_node_inference_pct": round(
            100.0 * (lat_ms / float(st["inference_mean_ms"]) - 1.0), 1),
    }


def _print_result(res: dict) -> None:
    print(f"{res['input']:>9} -> net {res['network']} ({res['engine']} "
          f"{res['precision']}): bare estimator "
          f"{res['bare_estimator_ms']:.1f} ms | node latency {res['node_latency_ms']:.1f}"
          f" ms (inference inside {res['node_inference_ms']:.1f} ms) | round trip "
          f"{res['round_trip_ms']:.1f} ms | overhead {res['overhead_pct']:+.1f} %")
    if "burst" in res:
        print("  burst: " + ", ".join(f"{k} {v}" for k, v in res["burst"].items()))


def main(argv=None) -> int:
    args = parse_args(argv)
    import torch

    sys.path.insert(0, str(REPO / "tests"))
    import node_helpers as nh

    from semarflow_core.estimator import FlowEstimator
    from semarflow_core.image_msg import mono8_to_fields, rgb_to_fields

    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    net = tuple(int(v) for v in args.network.lower().split("x"))
    sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.sizes.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="bench_node_"))
    ckpt = Path(args.checkpoint) if args.checkpoint else nh.make_checkpoint(tmp / "m.pt",
                                                                            "final")
    est = FlowEstimator(ckpt, args.device, args.precision, net, engine=args.engine,
                        threads=args.threads)
    worker = ThreadPoolExecutor(1)

    def timed(a, b) -> float:
        t = time.perf_counter()
        est.estimate(a[0], b[0], a[1], b[1])
        return (time.perf_counter() - t) * 1e3

    def bare_timer(a, b) -> float:  # on a thread, as in the node
        return worker.submit(timed, a, b).result()

    results = []
    for w, h in sizes:
        frames = _test_frames(w, h)
        domain = nh.pick_domain_id()
        env = dict(nh.ros_env(domain), OMP_NUM_THREADS=str(args.threads))
        log = open(tmp / f"node_{w}x{h}.log", "w")  # noqa: SIM115 - closed below
        node = _start_node(args, ckpt, net, env, log)
        harness = nh.Harness(domain, [""])
        try:
            if not harness.wait_connected(["/image", "/semantic"], "/flow", timeout=120):
                raise SystemExit(f"node did not start; see {tmp}")
            trips, bare, stamp = _timed_pairs(harness, nh, frames, args.pairs, bare_timer, tmp)
            st = harness.status("", after=time.monotonic(), timeout=5)[2]
            if args.burst > 0:
                period = min(float(st["latency_mean_ms"]) / 1e3 / 10.0, 0.1)
                burst_res = burst(harness, node.pid, frames, args.burst, period, stamp,
                                  nh.make_msg, mono8_to_fields, rgb_to_fields, nh.stamp_of)
        finally:
            harness.close()
            node.terminate()
            node.wait(30)
            log.close()
        res = _result(args, (w, h), st, trips, bare)
        if args.burst > 0:
            res["burst"] = burst_res
        results.append(res)
        if not args.json:
            _print_result(res)
    if args.json:
        print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
