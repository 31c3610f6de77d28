"""How many large best-effort frames cross three processes, with and without the profile.

    python benchmarks/dds_large_images.py --profile none|node|all [--runs N] [--frames N]

A camera (tests/dds_peers.py, best effort, 832 x 256 rgb8), `flow_node` with its default
QoS (random-init no-semantics model at 64 x 128, so inference is not the bottleneck) and
a best-effort consumer of `flow` (1.7 MB 32FC2) run on one random ROS domain. `--profile`
gives config/fastdds_large_images.xml to no process, to the node only, or to all three
(docs/node.md, "Large images over DDS"). Prints the flows received per run.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PROFILE = REPO / "config" / "fastdds_large_images.xml"


def one_run(profile: str, frames: int, rate: float, tmp: Path) -> int:
    sys.path.insert(0, str(REPO / "tests"))
    from node_helpers import make_checkpoint

    ck = tmp / "baseline.pt"
    if not ck.exists():
        make_checkpoint(ck, "baseline")
    domain = random.SystemRandom().randint(100, 200)
    base = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    with_profile = dict(base, FASTRTPS_DEFAULT_PROFILES_FILE=str(PROFILE))
    stock = dict(base, FASTRTPS_DEFAULT_PROFILES_FILE="")  # empty: the node keeps stock too
    peer_env = with_profile if profile == "all" else stock
    node_env = with_profile if profile in ("node", "all") else stock
    ns = f"/dds_bench_{random.SystemRandom().randint(0, 10**9)}"  # apart from other runs
    ready, result = tmp / f"ready{domain}", tmp / f"result{domain}.json"
    peers = str(REPO / "tests" / "dds_peers.py")
    log = tmp / f"node{domain}.log"
    node = subprocess.Popen(
        [sys.executable, "-m", "semarflow_ros.flow_node", "--ros-args", "-r", f"__ns:={ns}",
         "-p", f"checkpoint:={ck}",
         "-p", "device:=cpu", "-p", "input_height:=64", "-p", "input_width:=128",
         "-p", "engine:=torch"],
        env=node_env, cwd=REPO, stdout=log.open("w"), stderr=subprocess.STDOUT)
    consumer = subprocess.Popen([sys.executable, peers, "consumer", f"{ns}/flow", str(result),
                                 "240", str(ready)], env=peer_env, cwd=REPO)
    try:
        subprocess.run([sys.executable, peers, "camera", f"{ns}/image", str(frames), str(rate),
                        str(ready)], env=peer_env, cwd=REPO, check=True, timeout=300,
                       stdout=subprocess.DEVNULL)
        consumer.terminate()
        consumer.wait(timeout=30)
        got = len(set(json.loads(result.read_text())["stamps"]))
        if os.environ.get("SHOW_LOG"):
            print(log.read_text()[-2000:])
        return got
    finally:
        for p in (consumer, node):
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=30)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", choices=("none", "node", "all"), default="all")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--rate", type=float, default=3.0, help="camera rate, Hz")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        got = [one_run(args.profile, args.frames, args.rate, Path(tmp)) for _ in range(args.runs)]
    print(f"profile {args.profile}: flows received per run {got} of {args.frames - 1}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
