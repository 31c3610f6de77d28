"""`semarflow`: one command line with subcommands.

Each subcommand lives in its own module under `semarflow_ros.commands` and defines
`add_arguments(parser)` and `run(args) -> int`; its one-line help is in `COMMANDS`.
Modules are imported only when their subcommand runs, so `semarflow --help` and
`semarflow eval` start fast and never import ROS or torch unless they need them.

Exit codes: 0 success, 2 bad arguments, unreadable input or unwritable output (one
line on stderr, never a traceback), 130 interrupted (Ctrl-C), 143 terminated (SIGTERM,
cleaned up like Ctrl-C), 141 stdout closed early (`semarflow ... | head`, no message).
Expected errors are turned into that one line here, in one place (docs/data_safety.md).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import re
import signal
import sys
import threading
from collections.abc import Sequence

from semarflow_core.errors import SemarflowError

PROG = "semarflow"

# name -> (module under semarflow_ros.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "Run the demo: replay the bundled sample bag through the bundled model"),
    "node": ("node", "Run the ROS 2 flow node (same as `ros2 run semarflow_ros flow_node`)"),
    "infer": ("infer", "Estimate flow for one image pair (+ semantic maps) and write it"),
    "eval": ("eval_cmd", "Evaluate predicted flow against KITTI-format ground truth"),
    "eval-synth": ("eval_synth", "Score models and classical baselines on synth-val or KITTI"),
    "replay": ("replay", "Run the model over an MCAP/rosbag2 bag and write the results to a bag"),
    "play": ("play", "Publish a bag's messages to live ROS 2 topics with recorded timing"),
    "bag2dataset": ("bag2dataset", "Convert bags into the sequence layout training reads"),
    "synth": ("synth", "Render procedural driving scenes with exact ground-truth flow"),
    "train": ("train", "Train a SemARFlow model (unsupervised) from a YAML config"),
    "adapt": ("adapt", "Fine-tune the model on your own bags without labels"),
    "bench": ("bench", "Measure inference latency, frames per second and memory"),
    "export-onnx": ("export_onnx", "Export a checkpoint to an ONNX model"),
    "import-official": ("import_official", "Convert a released SemARFlow checkpoint"),
}


def _top_level_parser() -> argparse.ArgumentParser:
    lines = [f"  {name:<16} {help_}" for name, (_, help_) in COMMANDS.items()]
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="SemARFlow optical flow for ROS 2: node, bag tools, training, evaluation.",
        epilog="commands:\n" + "\n".join(lines) + f"\n\nRun `{PROG} COMMAND --help` for details.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage=f"{PROG} [-h] [--version] COMMAND [ARGS ...]",
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    parser.add_argument("command", nargs="?", help=argparse.SUPPRESS)
    return parser


def build_command_parser(name: str) -> tuple[argparse.ArgumentParser, object]:
    """Import the module of subcommand `name` and build its argument parser."""
    module_name, help_ = COMMANDS[name]
    module = importlib.import_module(f"semarflow_ros.commands.{module_name}")
    parser = argparse.ArgumentParser(
        prog=f"{PROG} {name}",
        description=getattr(module, "__doc__", None) or help_,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    module.add_arguments(parser)

    def one_line_error(message: str) -> None:  # argparse's own: usage + error, here one line
        parser.exit(2, f"{PROG} {name}: error: {message} (see `{PROG} {name} --help`)\n")

    parser.error = one_line_error  # type: ignore[method-assign]
    return parser, module


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `semarflow` console script."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in COMMANDS:
        parser = _top_level_parser()
        ns, _rest = parser.parse_known_args(args)
        if ns.version:
            from semarflow_core import __version__

            print(f"{PROG} {__version__}")
            return 0
        if ns.command is None and not _rest:
            parser.print_help()
            return 0
        if ns.command is None:
            print(f"{PROG}: error: unknown option {_rest[0]!r} (see `{PROG} --help`)",
                  file=sys.stderr)
            return 2
        print(f"{PROG}: error: unknown command {ns.command!r} (see `{PROG} --help`)",
              file=sys.stderr)
        return 2

    name, rest = args[0], args[1:]
    parser, module = build_command_parser(name)
    ns = parser.parse_args(rest)  # argparse exits 2 with a usage line on bad arguments
    previous = _handle_sigterm()
    try:
        rc = int(module.run(ns) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return rc
    except SemarflowError as exc:
        return _fail(name, str(exc))
    except BrokenPipeError:
        _silence_stdout()
        return 141
    except OSError as exc:  # unwritable output, full disk, unreadable path
        return _fail(name, os_error_line(exc))
    except Terminated:
        _fail(name, "terminated (SIGTERM)")
        return 143
    except KeyboardInterrupt:
        _fail(name, "interrupted")
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that it is cleaned up exactly like Ctrl-C
    (partial bags and staged folders removed, progress markers kept for resuming)."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


def _handle_sigterm() -> object | None:
    """Turn SIGTERM into `Terminated` while a command runs; returns the old handler."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_terminated)


def os_error_line(exc: OSError) -> str:
    """One line for an OSError: the path and the reason."""
    why = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is None:
        return why
    name = os.fspath(exc.filename)
    # a hidden staging folder (`.OUT.partial-xyz`, `.OUT.lock`) is reported as OUT itself
    staged = re.fullmatch(r"\.(.+)\.(?:partial-[^/]*|lock)", os.path.basename(name))
    if staged:
        name = os.path.join(os.path.dirname(name), staged.group(1))
    return f"{name}: {why}"


def _fail(name: str, line: str) -> int:
    line = "; ".join(part.strip() for part in line.splitlines() if part.strip()) or "failed"
    with contextlib.suppress(OSError):  # stderr closed too: nothing left to tell
        print(f"{PROG} {name}: error: {line}", file=sys.stderr, flush=True)
    return 2


def _silence_stdout() -> None:
    """After a closed pipe: point stdout at /dev/null so the exit flush stays quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
