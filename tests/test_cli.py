import subprocess
import sys

import pytest

from semarflow_core.engines import ENGINES, PRECISIONS
from semarflow_core.labels import LABEL_FORMATS
from semarflow_core.refine import REFINERS
from semarflow_ros.cli import COMMANDS, build_command_parser, main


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



MODEL_COMMANDS = ("infer", "replay", "bench", "demo")
REQUIRED = {"infer": ["a.png", "b.png", "--out", "f.flo"], "replay": ["in", "out"]}


def _options(name):
    """dest -> argparse action of subcommand `name`."""
    parser, _module = build_command_parser(name)
    return {a.dest: a for a in parser._actions}


def _parse(name, extra):
    parser, _module = build_command_parser(name)
    return parser.parse_args([*REQUIRED.get(name, []), *extra])


def test_model_commands_share_one_device_and_option_list():
    """infer, replay, bench and demo take the same --device names (cuda:N too, like the
    node), the engine / precision lists of semarflow_core.engines and --refine."""
    for name in MODEL_COMMANDS:
        assert _parse(name, ["--device", "cuda:1"]).device == "cuda:1", name
        assert _parse(name, []).device == "auto", name
        options = _options(name)
        assert tuple(options["engine"].choices) == ENGINES, name
        assert tuple(options["precision"].choices) == PRECISIONS, name
        assert tuple(options["refine"].choices) == REFINERS, name
        assert options["refine"].default == "none", name
        assert options["checkpoint"].default is None, name
        for bad in ("gpu", "cuda:x", "cuda:", "CPU"):
            with pytest.raises(SystemExit) as exc:
                _parse(name, ["--device", bad])
            assert exc.value.code == 2, (name, bad)


def test_bad_device_is_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--device", "cuda:one"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "device must be auto, cpu, cuda or cuda:N, got 'cuda:one'" in err


def test_label_format_options_come_from_labels():
    for name, dest in (("infer", "label_format"), ("replay", "semantic_format"),
                       ("bag2dataset", "semantic_format"), ("eval", "semantic_format"),
                       ("adapt", "semantic_format")):
        action = _options(name)[dest]
        assert tuple(action.choices) == LABEL_FORMATS and action.default == "trainid", name
