"""Exceptions of visionsync.

Every error raised on purpose derives from :class:`VisionSyncError`; each subclass also derives
from the matching builtin so callers may catch either.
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
    "OutputExistsError",
]


class VisionSyncError(Exception):
    """Base class of every error raised by visionsync."""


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


class OutputExistsError(VisionSyncError, FileExistsError):
    """An output would overwrite existing results."""
