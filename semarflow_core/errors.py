"""The project's exception types: one base class, a few specific kinds.

Command-line entry points catch `SemarflowError` and print its message as one line
(exit code 2); anything else is a bug and keeps its traceback.
"""


class SemarflowError(Exception):
    """Base class of every error this project raises on purpose."""


class InputError(SemarflowError, ValueError):
    """An argument or input array/message has the wrong shape, dtype, size or value."""


class FlowIOError(SemarflowError):
    """A flow file cannot be read or written (missing, truncated, wrong format)."""


class CheckpointError(SemarflowError):
    """A checkpoint file is missing, corrupt, not ours, or does not match the model."""


class DatasetError(SemarflowError):
    """A dataset directory is missing or does not follow the expected layout."""


class TrainingError(SemarflowError):
    """Training cannot go on (e.g. the loss became NaN or infinite)."""
