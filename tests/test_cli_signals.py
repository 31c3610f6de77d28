"""Processes and leftovers (issue 14, docs/data_safety.md): bag2dataset's workers die with
a SIGKILLed parent, SIGTERM during replay cleans up like Ctrl-C, a closed stdout pipe
ends quietly. Each runs the real command line in a child process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil

from bags.synthetic import write_translation_bag

SIZE = (32, 48)
REPO = Path(__file__).resolve().parents[1]


def _start(script: str, **kw) -> subprocess.Popen:
    """Run `script` (Python, with `main` = the semarflow entry point) in a child."""
    code = "from semarflow_ros.cli import main\nimport sys\n" + textwrap.dedent(script)
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=env, text=True,
                            stderr=subprocess.PIPE, **kw)


def _wait_for(cond, timeout: float = 60.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def test_bag2dataset_workers_exit_when_the_parent_is_killed(tmp_path):
    bags = [write_translation_bag(tmp_path / f"b{i}", n=3, size=SIZE) for i in range(2)]
    # each conversion takes a minute (a slow disk, a long bag): the parent is killed meanwhile
    proc = _start(f"""
        import time, bags.to_dataset as t
        convert = t.convert_bag
        t.convert_bag = lambda *a: (time.sleep(60), convert(*a))[1]
        sys.exit(main(["bag2dataset", {str(bags[0])!r}, {str(bags[1])!r},
                       {str(tmp_path / "ds")!r}, "--jobs", "2", "--no-progress"]))
    """, stdout=subprocess.DEVNULL)
    parent = psutil.Process(proc.pid)
    workers: list[psutil.Process] = []
    try:
        _wait_for(lambda: len(parent.children()) >= 2, what="two workers")
        workers = parent.children()
        time.sleep(0.5)  # both are inside the (slow) conversion now
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        _, alive = psutil.wait_procs(workers, timeout=10)
        assert not alive, f"workers outlived their parent: {[p.pid for p in alive]}"
    finally:
        for p in workers:  # ours: never leave them running if the test fails
            if p.is_running():
                p.kill()
        proc.stderr.close()


def test_sigterm_during_replay_leaves_no_partial_bag(tmp_path):
    src = write_translation_bag(tmp_path / "in", n=40, size=SIZE)
    out = tmp_path / "out"
    proc = _start(f"""
        import time
        import numpy as np
        import bags.replay as r

        class Slow:  # a model that takes a while per frame pair
            uses_semantics, device, precision = True, "cpu", "fp32"
            def estimate(self, a, b, la=None, lb=None, backward=False):
                time.sleep(0.2)
                return type("R", (), {{"forward": np.zeros((*a.shape[:2], 2), np.float32),
                                       "backward": None}})()

        r._build_estimator = lambda *a: Slow()
        sys.exit(main(["replay", {str(src)!r}, {str(out)!r}, "--no-progress"]))
    """, stdout=subprocess.DEVNULL)
    try:
        _wait_for(lambda: any(p.name.startswith(".out.partial-") for p in tmp_path.iterdir()),
                  what="the partial output bag")
        time.sleep(0.5)  # a few pairs written
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert "Traceback" not in err and "terminated" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]  # no partial, no lock, no out


def test_closed_stdout_pipe_ends_quietly(tmp_path):
    bag = write_translation_bag(tmp_path / "bag", n=3, size=SIZE)
    proc = _start(f"""
        sys.exit(main(["bag2dataset", {str(bag)!r}, {str(tmp_path / "ds")!r},
                       "--no-progress"]))
    """, stdout=subprocess.PIPE)
    proc.stdout.close()  # `| head -0`: the reader is gone before anything is printed
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 141, err
    assert err == ""  # no traceback, no "Exception ignored ... BrokenPipeError"
    assert (tmp_path / "ds" / "meta.json").exists()  # the work itself was finished
