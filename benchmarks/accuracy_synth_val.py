"""Accuracy report on a flow benchmark: kept for older commands, now `semarflow eval-synth`.

    python benchmarks/accuracy_synth_val.py ARGS ...   # = semarflow eval-synth ARGS ...

The other accuracy benchmarks import the benchmark readers and the paired bootstrap from
here (one copy, `semarflow_core.accuracy`); as scripts they end with one `error:` line on a
bad benchmark folder or file, not a traceback.
"""

from __future__ import annotations

import functools
import sys

from semarflow_core import accuracy
from semarflow_core.accuracy import (  # noqa: F401  (re-exported for the other benchmarks)
    dis_method,
    evaluate,
    paired_difference,
)
from semarflow_core.errors import SemarflowError


def _script_error(fn):
    """`fn` with its SemarflowError turned into the scripts' one-line exit."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SemarflowError as exc:
            raise SystemExit(f"error: {exc}") from None
    return wrapper


open_benchmark = _script_error(accuracy.open_benchmark)
_read_rgb = _script_error(accuracy.read_rgb)
_read_mono = _script_error(accuracy.read_mono)
_read_gt = _script_error(accuracy.read_gt)
_read_labels_or_blank = _script_error(accuracy.read_labels_or_blank)


def main(argv: list[str] | None = None) -> int:
    from semarflow_ros.cli import main as cli_main

    return cli_main(["eval-synth", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
