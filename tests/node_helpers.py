"""Helpers for the flow node's integration tests: a node subprocess and a ROS harness.

The node runs as a real separate process (`python -m semarflow_ros.flow_node`) on an
isolated ROS_DOMAIN_ID; the harness is an rclpy node in the test process with its own
Context that publishes camera/semantic frames and records everything the node publishes.
"""

from __future__ import annotations

import array
import contextlib
import os
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from semarflow_core.labels import BUILDING, CAR, ROAD

REPO = Path(__file__).resolve().parents[1]
OUTPUTS = ("flow", "flow_color", "motion_boundary", "occlusion")


def pick_domain_id() -> int:
    """A random ROS domain id in 100..200 (keeps concurrent test runs apart)."""
    return random.SystemRandom().randint(100, 200)


def ros_env(domain_id: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")


def make_checkpoint(path: Path, variant: str = "final") -> Path:
    """A small random-init checkpoint of `variant` (final | baseline)."""
    import torch

    from semarflow_core.checkpoint import save_checkpoint
    from semarflow_core.model import ModelConfig, build_model

    torch.manual_seed(0)
    cfg = getattr(ModelConfig, variant)()
    save_checkpoint(path, cfg, build_model(cfg).state_dict(), {})
    return path


def start_node(domain_id: int, log: Path, ros_args: list[str],
               via_cli: bool = False, env: dict[str, str] | None = None) -> subprocess.Popen:
    """Start `flow_node --ros-args ...` (or `semarflow node --ros-args ...`) as a subprocess;
    stdout+stderr go to `log`."""
    fh = open(log, "w")  # noqa: SIM115 - closed by the caller via the process
    prog = ["semarflow_ros.cli", "node"] if via_cli else ["semarflow_ros.flow_node"]
    return subprocess.Popen([sys.executable, "-m", *prog, "--ros-args", *ros_args],
                            stdout=fh, stderr=subprocess.STDOUT, cwd=REPO,
                            env=dict(ros_env(domain_id), **(env or {})))


def stop(proc: subprocess.Popen, timeout: float = 20.0) -> None:
    """SIGTERM (a clean exit frees the process's Fast DDS shared-memory segment, which a
    SIGKILL leaves in /dev/shm), then SIGKILL if it does not exit in time."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def scene(k: int, h: int = 96, w: int = 160, dx: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Frame k of a textured scene translating right by `dx` px per frame with a car box.

    Returns (H x W x 3 uint8 RGB, H x W uint8 trainIds).
    """
    rng = np.random.default_rng(7)
    big = rng.integers(0, 256, (h // 4 + 2, (w + dx * 40) // 4 + 2, 3), dtype=np.uint8)
    import cv2

    tex = cv2.resize(big, (big.shape[1] * 4, big.shape[0] * 4), interpolation=cv2.INTER_CUBIC)
    x0 = dx * 40 - dx * k
    rgb = np.ascontiguousarray(tex[:h, x0:x0 + w])
    labels = np.full((h, w), BUILDING, np.uint8)
    labels[h // 2:] = ROAD
    cx = 40 + 2 * dx * k
    rgb[30:70, cx:cx + 40] = (200, 30, 30)
    labels[30:70, cx:cx + 40] = CAR
    return rgb, labels


def make_msg(fields: dict, stamp_ns: int, frame_id: str = "camera") -> Image:
    """An rclpy Image from `*_to_fields` output."""
    msg = Image(height=int(fields["height"]), width=int(fields["width"]),
                encoding=fields["encoding"], is_bigendian=int(fields["is_bigendian"]),
                step=int(fields["step"]))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    msg.data = array.array("B", fields["data"])
    return msg


class Harness:
    """Publishes frames to nodes and records their outputs (spins in a thread).

    Outputs are recorded per full topic name, e.g. "/front/flow".
    """

    def __init__(self, domain_id: int, namespaces: list[str]):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node("flow_node_test_harness", context=self.ctx)
        self.qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs: dict[str, object] = {}
        self.lock = threading.Condition()
        self.received: dict[str, list[tuple[float, Image]]] = {}
        self.diagnostics: list[tuple[float, DiagnosticArray]] = []
        for ns in namespaces:
            for topic in OUTPUTS:
                name = f"{ns}/{topic}"
                self.received[name] = []
                self.node.create_subscription(
                    Image, name, lambda m, t=name: self._store(t, m),
                    QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        with contextlib.suppress(Exception):  # the context is shut down at teardown
            self.executor.spin()

    def _store(self, topic: str, msg: Image) -> None:
        with self.lock:
            self.received[topic].append((time.perf_counter(), msg))
            self.lock.notify_all()

    def _on_diag(self, msg: DiagnosticArray) -> None:
        with self.lock:
            self.diagnostics.append((time.monotonic(), msg))
            self.lock.notify_all()

    # ------------------------------------------------------------------ publishing
    def pub(self, topic: str):
        if topic not in self.pubs:
            self.pubs[topic] = self.node.create_publisher(Image, topic, self.qos)
        return self.pubs[topic]

    def publish(self, topic: str, msg: Image) -> float:
        """Publish `msg` on `topic`; returns time.perf_counter() just before publishing."""
        t = time.perf_counter()
        self.pub(topic).publish(msg)
        return t

    # ------------------------------------------------------------------ waiting
    def wait(self, predicate, timeout: float = 10.0):
        """Wait until predicate() (called under the lock) returns a truthy value."""
        deadline = time.monotonic() + timeout
        with self.lock:
            while True:
                value = predicate()
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    return value
                self.lock.wait(min(left, 0.1))

    def wait_connected(self, inputs: list[str], output: str, timeout: float = 60.0) -> bool:
        """Wait until every input topic has a subscriber and `output` a publisher."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(self.pub(t).get_subscription_count() > 0 for t in inputs) and (
                    self.node.count_publishers(output) > 0):
                time.sleep(0.3)  # let the reverse (node -> harness) match settle
                return True
            time.sleep(0.1)
        return False

    def output(self, topic: str, stamp_ns: int, timeout: float = 30.0) -> Image | None:
        """The message of `topic` with header stamp `stamp_ns` (waits for it)."""
        def find():
            for _, m in self.received[topic]:
                if stamp_of(m) == stamp_ns:
                    return m
            return None
        return self.wait(find, timeout)

    def stamps(self, topic: str) -> list[int]:
        with self.lock:
            return [stamp_of(m) for _, m in self.received[topic]]

    def status(self, name: str, after: float = 0.0, timeout: float = 5.0, until=None):
        """(level, message, values) of the newest /diagnostics status whose name contains
        `name`, received after time.monotonic() `after` (and satisfying `until` if given)."""
        def find():
            for t, arr in reversed(self.diagnostics):
                if t < after:
                    return None
                for st in arr.status:
                    if name in st.name:
                        res = (st.level[0], st.message, {kv.key: kv.value for kv in st.values})
                        return res if until is None or until(res) else None
            return None
        return self.wait(find, timeout)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.thread.join(timeout=5.0)


def stamp_of(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def flow_of(msg: Image) -> np.ndarray:
    from semarflow_core.image_msg import image_to_flow

    return image_to_flow(msg)


class Clock:
    """Monotonic stamps (ns) shared by the tests of this module."""

    def __init__(self) -> None:
        self.t = 1_000 * 1_000_000_000

    def next(self, dt: float = 0.1) -> int:
        self.t += round(dt * 1e9)
        return self.t


def encode(rgb: np.ndarray, encoding: str) -> dict:
    arr = {"rgb8": rgb, "bgr8": rgb[:, :, ::-1],
           "rgba8": np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)]),
           "bgra8": np.dstack([rgb[:, :, ::-1], np.full(rgb.shape[:2], 255, np.uint8)]),
           "mono8": rgb[:, :, :1]}[encoding]
    arr = np.ascontiguousarray(arr)
    return dict(height=arr.shape[0], width=arr.shape[1], encoding=encoding, is_bigendian=0,
                step=arr.shape[1] * arr.shape[2], data=arr.tobytes())
