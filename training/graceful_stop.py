"""Stop training cleanly on SIGINT / SIGTERM: finish the iteration, save, then exit.

A job scheduler preempting a run (SLURM, Kubernetes, systemd: SIGTERM to the whole process
group), `kill PID` or Ctrl-C should cost no training and leave no traceback. While
`StopRequests` is active, the first such signal is recorded and acknowledged on stderr
(a long iteration would otherwise look like an ignored Ctrl-C); the trainer checks
`requested()` between iterations, saves its state and calls `reraise()`, which restores the
handlers that were there before and raises the signal again, so the process ends exactly
as it would have at that moment (`semarflow train`: one line, exit 143 or 130). A second
signal does not wait: the previous handlers take over at once (the last periodic
checkpoint stays). DataLoader workers ignore both signals (`ignore_in_worker`): they belong
to the trainer and end with it, instead of dying mid-batch under a group signal and taking
the trainer down with a worker traceback.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from types import FrameType
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequests:
    """Context manager deferring SIGINT / SIGTERM to the next `requested()` check.

    Only the main thread can own signal handlers; elsewhere (a trainer run from a worker
    thread) it does nothing and signals keep their usual meaning.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopRequests:
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                if signal.getsignal(sig) is signal.SIG_IGN:
                    continue  # ignored on purpose (`nohup`, a background job's SIGINT)
                self._previous[sig] = signal.signal(sig, self._record)
        return self

    def __exit__(self, *exc: object) -> None:
        self._restore()

    def _record(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is not None:  # asked twice: stop now, as without this class
            self._restore()
            signal.raise_signal(signum)
            return
        self.signum = signum
        # os.write, not print: the handler may interrupt a progress-bar write to stderr,
        # and a buffered stream refuses such a re-entrant call; a closed or piped-away
        # stderr (EPIPE) must not turn the graceful stop into an error
        name = signal.Signals(signum).name
        with contextlib.suppress(OSError):
            os.write(2, f"\n{name}: stopping after this iteration ({name} again to stop "
                        "now, without saving)\n".encode())

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        self._previous.clear()

    def requested(self) -> int | None:
        """The signal received since entering (None if none)."""
        return self.signum

    def reraise(self, signum: int) -> None:
        """Restore the earlier handlers and deliver `signum` (under torchrun: the signal
        the ranks agreed on, which this rank may not have received itself)."""
        self._restore()
        signal.raise_signal(signum)


def ignore_in_worker(worker_id: int) -> None:
    """`DataLoader(worker_init_fn=...)`: workers leave SIGINT / SIGTERM to the trainer."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
