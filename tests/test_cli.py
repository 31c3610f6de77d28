import subprocess
import sys

from semarflow_ros.cli import COMMANDS, main


def test_help_lists_every_command():
    proc = subprocess.run([sys.executable, "-m", "semarflow_ros.cli", "--help"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    for name in COMMANDS:
        assert name in proc.stdout


def test_unknown_command_exits_2(capsys):
    assert main(["frobnicate"]) == 2
    assert "unknown command 'frobnicate'" in capsys.readouterr().err


def test_every_command_has_help():
    for name in COMMANDS:
        proc = subprocess.run([sys.executable, "-m", "semarflow_ros.cli", name, "--help"],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, f"semarflow {name} --help failed:\n{proc.stderr}"
        assert "usage: semarflow" in proc.stdout
