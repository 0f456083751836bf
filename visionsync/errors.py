"""Exceptions of visionsync.

Every error raised on purpose derives from :class:`VisionSyncError`; each subclass also derives
from the matching builtin so callers may catch either. ``exit_status`` is the status the command
line exits with (README, "Exit statuses"): 2 for bad input or an unusable output found before the
work, 4 for a write that failed during the work.
"""

from __future__ import annotations

__all__ = [
    "VisionSyncError",
    "ConfigError",
    "SceneError",
    "TrajectoryError",
    "SingularityError",
    "DivergenceError",
    "RenderError",
    "CalibrationError",
    "OutputError",
    "OutputExistsError",
    "WriteError",
    "InputError",
]


class VisionSyncError(Exception):
    """Base class of every error raised by visionsync."""

    #: Exit status of the command line when this error ends a command.
    exit_status: int = 2


class ConfigError(VisionSyncError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


class SceneError(VisionSyncError, ValueError):
    """A scene file is missing, does not compile, or lacks a required named element."""


class TrajectoryError(VisionSyncError, ValueError):
    """A desired trajectory leaves the workspace or comes too close to a singularity."""


class SingularityError(VisionSyncError, ArithmeticError):
    """A Jacobian was inverted at (or too near) a singular configuration."""


class DivergenceError(VisionSyncError, RuntimeError):
    """A simulation produced a non-finite state or a runaway torque."""


class RenderError(VisionSyncError, RuntimeError):
    """No OpenGL backend could render offscreen, or a render request is invalid."""


class CalibrationError(VisionSyncError, ValueError):
    """A camera calibration could not be computed, read or applied."""


class InputError(VisionSyncError, OSError):
    """An input file is missing, is a folder, cannot be read or is not text in its encoding."""


class OutputError(VisionSyncError, OSError):
    """An output cannot be written where asked (checked before the work): a file where a folder
    must be or the reverse, a folder without write permission, a read-only file system."""


class OutputExistsError(OutputError, FileExistsError):
    """An output would overwrite existing results (and ``--force`` was not given)."""


class WriteError(VisionSyncError, OSError):
    """Writing an output failed during the work (disk full, permission changed); nothing
    half-written is left behind.

    Attributes:
        path: the output that could not be written.
        why: the cause (the ``OSError``'s text).
    """

    exit_status = 4

    def __init__(self, path: object, why: str) -> None:
        super().__init__(f"cannot write {str(path)!r}: {why}")
        self.path, self.why = path, why

    def __reduce__(self) -> tuple[type, tuple[object, str]]:  # raised in a worker process too
        return (type(self), (self.path, self.why))
