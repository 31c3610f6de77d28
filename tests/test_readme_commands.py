"""Every command the README and docs show exists: each runs in its `--help` form.

Code blocks of README.md and docs/*.md are scanned for lines that start with
`semarflow`, `flow_node`, `python benchmarks/...` or `ros2 run semarflow_ros ...`; each
command is run with `--help` and must exit 0 and print its own usage line. Options the
docs show must be options the command accepts, every `semarflow` subcommand must be shown
at least once, and a subcommand the docs show must exist.
"""

import re
import shlex
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def _code_lines() -> list[tuple[str, str]]:
    found = []
    for doc in DOCS:
        in_block = False
        for line in doc.read_text().splitlines():
            if line.startswith("```"):
                in_block = not in_block
                continue
            text = line.split("#", 1)[0].strip().rstrip("\\").strip()
            if in_block and re.match(r"^(semarflow(?=\s|$)|flow_node|ros2 run semarflow_ros|"
                                     r"python benchmarks/)", text):
                found.append((doc.name, text))
    return found


def _argv(text: str) -> tuple[list[str], list[str]]:
    """The command to run with --help, and the long options the docs use with it."""
    words = shlex.split(text.replace("[", " ").replace("]", " ").replace("...", " "))
    if words[:3] == ["ros2", "run", "semarflow_ros"]:
        words = words[3:]
    if words[0] == "python":
        cmd = [sys.executable, str(REPO / words[1])]
        rest = words[2:]
    elif words[0] == "flow_node":
        cmd = [sys.executable, "-m", "semarflow_ros.flow_node"]
        rest = words[1:]
    else:
        cmd = [sys.executable, "-m", "semarflow_ros.cli"]
        if len(words) > 1 and not words[1].startswith("-"):
            cmd.append(words[1])
        rest = words[2:]
    options = [w.split("=", 1)[0] for w in rest if w.startswith("--") and w != "--ros-args"]
    return cmd, options


def _subcommand(text: str) -> str | None:
    """The `semarflow` subcommand a documented line runs (None for other programs)."""
    words = shlex.split(text)
    if words[:3] == ["ros2", "run", "semarflow_ros"]:
        words = words[3:]
    return words[1] if words[0] == "semarflow" and len(words) > 1 else None


def test_docs_show_every_subcommand_and_only_real_ones():
    from semarflow_ros.cli import COMMANDS

    shown = {_subcommand(text): doc for doc, text in _code_lines()}
    shown.pop(None, None)
    unknown = {name: doc for name, doc in shown.items() if name not in COMMANDS}
    assert not unknown, f"docs show subcommands that do not exist: {unknown}"
    assert set(COMMANDS) <= set(shown), f"never shown: {sorted(set(COMMANDS) - set(shown))}"
    readme = [text for doc, text in _code_lines() if doc == "README.md"]
    assert any(text.startswith("semarflow infer ") for text in readme)


def test_each_documented_command_runs_with_help():
    helps: dict[tuple[str, ...], str] = {}
    for doc, text in _code_lines():
        cmd, options = _argv(text)
        key = tuple(cmd)
        if key not in helps:
            proc = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=120,
                                  cwd=REPO)
            assert proc.returncode == 0, f"{doc}: `{text}` --help failed:\n{proc.stderr}"
            usage = proc.stdout.lower()
            assert "usage" in usage, f"{doc}: `{text}` printed no usage"
            sub = _subcommand(text)
            if sub is not None:  # its own usage, not the top-level help
                assert f"usage: semarflow {sub}" in usage, f"{doc}: `{text}`: not a subcommand"
            helps[key] = proc.stdout
        if "flow_node" in cmd[-1]:
            continue  # node options are ROS parameters (--ros-args -p), documented separately
        for opt in options:
            assert opt in helps[key], f"{doc}: `{text}` uses {opt}, which the command lacks"
