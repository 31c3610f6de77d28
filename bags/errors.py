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


def _bag_io_errors() -> tuple[type[BaseException], ...]:
    import sqlite3
    import struct

    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Rosbag1ReaderError
    from rosbags.rosbag1 import WriterError as Rosbag1WriterError
    from rosbags.rosbag2 import ReaderError as Rosbag2ReaderError
    from rosbags.rosbag2 import WriterError as Rosbag2WriterError
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError
    from zstandard import ZstdError

    return (AnyReaderError, Rosbag1ReaderError, Rosbag1WriterError, Rosbag2ReaderError,
            Rosbag2WriterError, SerdeError, TypesysError,
            # what reaches through rosbags from a damaged file: I/O, short reads and bad
            # lengths (struct, EOF, Value/Index/Key), sqlite3, zstd and lz4 (RuntimeError)
            OSError, EOFError, ValueError, IndexError, KeyError, RuntimeError,
            struct.error, sqlite3.Error, ZstdError)


# Exceptions that mean "this bag cannot be read or written", caught and re-raised as
# BagError with the cause kept; anything else (TypeError, AttributeError, ...) is a bug
# and surfaces as one.
BAG_IO_ERRORS: tuple[type[BaseException], ...] = _bag_io_errors()
