"""The one exception type of the `bags` package.

Every problem with a bag (missing, not a bag, truncated, unknown message type, a message
that cannot be decoded, a topic that is not there) is raised as `BagError` with one line
naming the file and, where it applies, the topic and the message index. The command
line turns it into `semarflow <cmd>: error: <line>` and exit code 2.
"""

from __future__ import annotations

from semarflow_core.errors import SemarflowError


class BagError(SemarflowError):
    """A bag cannot be read or written, or does not hold what the command needs."""


def one_line(exc: BaseException) -> str:
    """`exc` as one line of at most 300 characters (for BagError messages)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."
