"""Run this package's ROS 2 launch files where ROS's `launch` is not installed.

    python -m semarflow_ros.launch_lite launch/perception_graph.launch.py bag:=out/sample_drive
    python -m semarflow_ros.launch_lite launch/flow_node.launch.py --print

A pip install of the package (rclpy from PyPI wheels) has no `launch`/`launch_ros`, so
`ros2 launch` cannot run there. This runner executes the same launch file with a small
stand-in for the part of the launch API the package's files use (LaunchDescription,
DeclareLaunchArgument, SetEnvironmentVariable, ExecuteProcess, launch_ros Node,
LaunchConfiguration) and starts the same processes with the same parameters, remappings
and environment as `ros2 launch` would; anything else in a file is refused by name.
`--print` shows the commands and environment without starting anything. Processes get
SIGINT on Ctrl-C or SIGTERM (then SIGTERM, then SIGKILL), as `ros2 launch` does; their
output is prefixed with `[name]`. The runner ends when every process has ended (exit 1
if one failed) or on a signal (exit 0). docs/node.md, "A perception graph", says more.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import runpy
import shutil
import signal
import subprocess
import sys
import threading
import time
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from semarflow_core.errors import InputError

PACKAGE = "semarflow_ros"
MODULES = {"flow_node": "semarflow_ros.flow_node",  # `python -m` when not on PATH
           "flow_lifecycle_node": "semarflow_ros.flow_lifecycle_node",
           "semarflow": "semarflow_ros.cli"}
STOP_WAIT_S = 10.0


# ------------------------------------------------------------------ the launch stand-in
@dataclass
class LaunchConfiguration:
    """The value of a launch argument, resolved when the processes start."""

    name: str


@dataclass
class DeclareLaunchArgument:
    name: str
    default_value: Any = None
    description: str = ""
    choices: Any = None


@dataclass
class SetEnvironmentVariable:
    name: Any
    value: Any


@dataclass
class ExecuteProcess:
    cmd: list[Any]
    name: Any = None
    output: str = "screen"
    additional_env: dict | None = None
    emulate_tty: bool = False


@dataclass
class Node:
    """launch_ros.actions.Node: `executable` of `package` with its ROS arguments."""

    executable: Any
    package: Any = None
    name: Any = None
    namespace: Any = None
    parameters: list[Any] = field(default_factory=list)
    remappings: list[tuple[Any, Any]] = field(default_factory=list)
    arguments: list[Any] = field(default_factory=list)
    ros_arguments: list[Any] = field(default_factory=list)
    output: str = "screen"
    emulate_tty: bool = False
    additional_env: dict | None = None


@dataclass
class LaunchDescription:
    entities: list[Any] = field(default_factory=list)


def _stub_modules() -> dict[str, types.ModuleType]:
    """`launch`, `launch.actions`, `launch.substitutions`, `launch_ros.actions`."""
    mods = {name: types.ModuleType(name) for name in (
        "launch", "launch.actions", "launch.substitutions", "launch_ros", "launch_ros.actions")}
    mods["launch"].LaunchDescription = LaunchDescription
    mods["launch"].actions = mods["launch.actions"]
    mods["launch"].substitutions = mods["launch.substitutions"]
    for cls in (DeclareLaunchArgument, SetEnvironmentVariable, ExecuteProcess):
        setattr(mods["launch.actions"], cls.__name__, cls)
    mods["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    mods["launch_ros"].actions = mods["launch_ros.actions"]
    mods["launch_ros.actions"].Node = Node
    return mods


def package_share() -> Path:
    """This package's share directory: the ament index's, a pip prefix's, or the source
    tree (which has the same launch/ and config/ layout)."""
    with contextlib.suppress(Exception):
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(PACKAGE))
    prefix_share = Path(sys.prefix) / "share" / PACKAGE
    if (prefix_share / "launch").is_dir():
        return prefix_share
    return Path(__file__).resolve().parents[1]


def _ament_stub(share_dir: Path) -> types.ModuleType:
    """ament_index_python.packages whose lookups of this package give `share_dir` (and
    the Python prefix); other packages are looked up in the real index."""
    from ament_index_python import packages as real

    mod = types.ModuleType("ament_index_python.packages")

    def share(name: str) -> str:
        return str(share_dir) if name == PACKAGE else real.get_package_share_directory(name)

    def prefix(name: str) -> str:
        try:
            return real.get_package_prefix(name)
        except Exception:
            if name == PACKAGE:
                return sys.prefix
            raise

    mod.get_package_share_directory = share
    mod.get_package_prefix = prefix
    return mod


def load(path: Path) -> LaunchDescription:
    """Run `path`'s generate_launch_description() against the stand-in modules."""
    stubs = {**_stub_modules(), "ament_index_python.packages": _ament_stub(package_share())}
    saved = {name: sys.modules.get(name) for name in stubs}
    sys.modules.update(stubs)
    try:
        namespace = runpy.run_path(str(path))
        return namespace["generate_launch_description"]()
    finally:
        for name, mod in saved.items():
            if mod is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = mod


# ------------------------------------------------------------------ resolving
@dataclass
class Process:
    """One process to start: its name, command line and extra environment."""

    name: str
    cmd: list[str]
    env: dict[str, str]


def _text(value: Any, args: dict[str, str]) -> str:
    """A string, a LaunchConfiguration or a list of them (concatenated), resolved."""
    if isinstance(value, LaunchConfiguration):
        if value.name not in args:
            raise InputError(f"launch argument {value.name!r} is not declared")
        return args[value.name]
    if isinstance(value, (list, tuple)):
        return "".join(_text(v, args) for v in value)
    if isinstance(value, (str, int, float, os.PathLike)):
        return str(value)
    raise InputError(f"launch_lite cannot resolve {type(value).__name__} (supported: text "
                     "and LaunchConfiguration)")


def _executable(name: str) -> list[str]:
    """The command that runs `name`: on PATH (next to this Python first), else
    `python -m` of the package module."""
    path = shutil.which(name, path=os.pathsep.join(
        [str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
    if path is not None:
        return [path]
    if name in MODULES:
        return [sys.executable, "-m", MODULES[name]]
    raise InputError(f"executable {name!r} not found on PATH")


def _node_cmd(node: Node, args: dict[str, str]) -> list[str]:
    """The command line launch_ros builds for `node`: arguments, then --ros-args."""
    cmd = [*_executable(_text(node.executable, args)),
           *(_text(a, args) for a in node.arguments), "--ros-args"]
    if node.name is not None:
        cmd += ["-r", f"__node:={_text(node.name, args)}"]
    ns = _text(node.namespace, args) if node.namespace is not None else ""
    if ns:
        cmd += ["-r", f"__ns:={ns if ns.startswith('/') else '/' + ns}"]
    for params in node.parameters:
        if isinstance(params, dict):
            cmd += [x for k, v in params.items() for x in ("-p", f"{k}:={_text(v, args)}")]
        else:
            cmd += ["--params-file", _text(params, args)]
    for src, dst in node.remappings:
        cmd += ["-r", f"{_text(src, args)}:={_text(dst, args)}"]
    cmd += [_text(a, args) for a in node.ros_arguments]
    return cmd


def resolve(desc: LaunchDescription, given: dict[str, str]) -> list[Process]:
    """The processes of `desc` in order, launch arguments from `given` or defaults."""
    args: dict[str, str] = {}
    env: dict[str, str] = {}
    procs: list[Process] = []
    declared = {e.name for e in desc.entities if isinstance(e, DeclareLaunchArgument)}
    unknown = sorted(set(given) - declared)
    if unknown:
        raise InputError(f"unknown launch arguments: {', '.join(unknown)} (declared: "
                         f"{', '.join(sorted(declared))})")
    for e in desc.entities:
        if isinstance(e, DeclareLaunchArgument):
            if e.name in given:
                args[e.name] = given[e.name]
            elif e.default_value is not None:
                args[e.name] = _text(e.default_value, args)
            else:
                raise InputError(f"launch argument {e.name!r} is required ({e.description})")
        elif isinstance(e, SetEnvironmentVariable):
            env[_text(e.name, args)] = _text(e.value, args)
        elif isinstance(e, (ExecuteProcess, Node)):
            extra = {k: _text(v, args) for k, v in (e.additional_env or {}).items()}
            if isinstance(e, Node):
                cmd = _node_cmd(e, args)
                name = _text(e.name if e.name is not None else e.executable, args)
            else:
                cmd = [_text(c, args) for c in e.cmd]
                cmd = [*_executable(cmd[0]), *cmd[1:]] if "/" not in cmd[0] else cmd
                name = _text(e.name, args) if e.name is not None else Path(cmd[0]).name
            procs.append(Process(name, cmd, {**env, **extra}))
        else:
            raise InputError(f"launch_lite does not support {type(e).__name__}")
    return procs


# ------------------------------------------------------------------ running
def _forward(name: str, stream: Any, lock: threading.Lock) -> None:
    """Copy a process's output to ours, each line prefixed with `[name]`."""
    for line in iter(stream.readline, ""):
        with lock:
            sys.stdout.write(f"[{name}] {line}")
            sys.stdout.flush()
    stream.close()


def _stop(running: list[subprocess.Popen]) -> None:
    """SIGINT, then SIGTERM, then SIGKILL, STOP_WAIT_S apart (what ros2 launch does)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in running if p.poll() is None]
        for p in alive:
            p.send_signal(sig)
        deadline = time.monotonic() + STOP_WAIT_S
        while any(p.poll() is None for p in alive) and time.monotonic() < deadline:
            time.sleep(0.05)


def run(procs: list[Process]) -> int:
    """Start every process, wait until all end or a signal comes; returns the exit code."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    lock = threading.Lock()
    running: list[subprocess.Popen] = []
    threads = []
    try:
        for proc in procs:
            p = subprocess.Popen(proc.cmd, env={**os.environ, **proc.env}, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, bufsize=1,
                                 start_new_session=True)  # our Ctrl-C reaches them via _stop
            running.append(p)
            print(f"[launch_lite] started {proc.name} (pid {p.pid})", flush=True)
            t = threading.Thread(target=_forward, args=(proc.name, p.stdout, lock),
                                 daemon=True)
            t.start()
            threads.append(t)
        while not stop.is_set() and any(p.poll() is None for p in running):
            stop.wait(0.1)
    finally:
        _stop(running)
        for t in threads:
            t.join(timeout=2.0)
    if stop.is_set():
        return 0
    failed = [f"{proc.name} ({p.returncode})" for proc, p in zip(procs, running)
              if p.returncode]
    if failed:
        print(f"[launch_lite] failed: {', '.join(failed)}", flush=True)
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    """`python -m semarflow_ros.launch_lite FILE [name:=value ...] [--print]`."""
    parser = argparse.ArgumentParser(
        prog="launch_lite", description="Run this package's launch files without ROS's "
        "launch packages (the same processes, parameters, remappings, environment).")
    parser.add_argument("launch_file", type=Path)
    parser.add_argument("arguments", nargs="*", metavar="NAME:=VALUE")
    parser.add_argument("--print", action="store_true", dest="dry_run",
                        help="print the commands and environment, start nothing")
    ns = parser.parse_args(argv)
    try:
        given = {}
        for item in ns.arguments:
            name, sep, value = item.partition(":=")
            if not sep or not name:
                raise InputError(f"launch arguments are NAME:=VALUE, got {item!r}")
            given[name] = value
        if not ns.launch_file.is_file():
            raise InputError(f"no launch file {ns.launch_file}")
        procs = resolve(load(ns.launch_file), given)
    except InputError as exc:
        print(f"launch_lite: error: {exc}", file=sys.stderr)
        return 2
    if ns.dry_run:
        for proc in procs:
            env = " ".join(f"{k}={v}" for k, v in proc.env.items())
            print(f"{proc.name}: {env + ' ' if env else ''}{' '.join(proc.cmd)}")
        return 0
    return run(procs)


if __name__ == "__main__":
    sys.exit(main())
