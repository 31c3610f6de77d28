"""Every command the README and docs show exists: each runs in its `--help` form.

Code blocks of README.md and docs/*.md are scanned for lines that start with
`semarflow`, `flow_node`, `python benchmarks/...` or `ros2 run semarflow_ros ...`; each
command is run with `--help` and must exit 0 and print a usage line. Options the docs
show must be options the command accepts.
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
            if in_block and re.match(r"^(semarflow|flow_node|ros2 run semarflow_ros|"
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


def test_docs_show_commands():
    assert len(_code_lines()) >= 5


def test_each_documented_command_runs_with_help():
    helps: dict[tuple[str, ...], str] = {}
    for doc, text in _code_lines():
        cmd, options = _argv(text)
        key = tuple(cmd)
        if key not in helps:
            proc = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=120,
                                  cwd=REPO)
            assert proc.returncode == 0, f"{doc}: `{text}` --help failed:\n{proc.stderr}"
            assert "usage" in proc.stdout.lower(), f"{doc}: `{text}` printed no usage"
            helps[key] = proc.stdout
        if "flow_node" in cmd[-1]:
            continue  # node options are ROS parameters (--ros-args -p), documented separately
        for opt in options:
            assert opt in helps[key], f"{doc}: `{text}` uses {opt}, which the command lacks"
