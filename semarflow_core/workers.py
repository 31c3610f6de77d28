"""Worker processes that never outlive the command that started them.

A `semarflow` command killed with SIGKILL cannot stop its workers; left alone they run on
for minutes, holding the terminal's stdout and writing into the output. `worker_pool`
starts workers that the kernel kills when their parent dies (Linux `PR_SET_PDEATHSIG`),
that leave Ctrl-C and SIGTERM to the parent, and that are terminated as soon as the
parent stops for any reason (error, Ctrl-C, SIGTERM). See docs/data_safety.md.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
from collections.abc import Iterator
from multiprocessing.pool import Pool

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def die_with_parent(parent_pid: int) -> None:
    """Pool initializer: SIGKILL this process when its parent dies; Ctrl-C goes to the
    parent only (which then terminates the pool)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked child inherits the parent's
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


@contextlib.contextmanager
def worker_pool(processes: int) -> Iterator[Pool]:
    """A `multiprocessing.Pool` of `processes` workers that die with this process.

    The pool is terminated (workers killed) when the block ends, normally or not, so use
    it for work whose results are all collected inside the block (`imap`, `map`).

    Workers are spawned (a fresh interpreter), never forked: a fork copies the parent's
    memory but not its threads, so a worker forked after OpenVINO or torch started their
    thread pools can wait forever on a lock one of those threads held."""
    ctx = multiprocessing.get_context("spawn")
    pool = ctx.Pool(processes, initializer=die_with_parent, initargs=(os.getpid(),))
    try:
        yield pool
    finally:
        pool.terminate()
        pool.join()
