"""What sensors measure and what an estimator knows: timestamped values, one name each.

A value that was not seen is ``None`` (filterpy's convention: ``update(None)`` keeps the prior),
never a NaN. Every measurement carries its capture time ``t`` and the name of the sensor that made
it; it reaches an estimator through a :class:`~visionsync.delay.DelayLine`, later than ``t``.

What a part of the loop records is declared by the part itself, as a :class:`Channel` (name,
shape, unit, stream), the way dm_control's observables declare an array spec: the recorder lays
out and preallocates its streams from the declarations and never counts columns by hand. A part
that logs events of its own (a camera's frames, a filter's innovations) is a :class:`Logs`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

__all__ = ["JointMeasurement", "PointMeasurement", "PointError", "ArmState", "Measurement", "Channel", "Logs",
           "width"]


@dataclass(frozen=True)
class Channel:
    """One recorded signal, declared by the part that produces it.

    Attributes:
        name: its name, e.g. ``"tau"`` (the recorder prefixes an arm's channels: ``"left/tau"``).
        shape: shape of one sample, e.g. ``(2,)``; ``()`` for a scalar.
        unit: SI unit, e.g. ``"N m"``; ``""`` for dimensionless.
        stream: the stream (rate) it is recorded in: ``"control"`` (every recorded control tick),
            or an event stream (``"frames"``, ``"link"``, ``"nis"``, ``"estimates"``).
    """

    name: str
    shape: tuple[int, ...]
    unit: str = ""
    stream: str = "control"

    @property
    def width(self) -> int:
        """Floats per sample."""
        return math.prod(self.shape)


def width(channels: tuple[Channel, ...] | list[Channel]) -> int:
    """Floats per row of ``channels``."""
    return sum(c.width for c in channels)


@runtime_checkable
class Logs(Protocol):
    """A part that appends rows of its own to event streams (one row per frame, message or
    measurement), laid out as it declares them."""

    def log_channels(self) -> tuple[Channel, ...]:
        """Every channel it logs, in row order; each names its stream."""
        ...

    def attach_log(self, buffers: Mapping[str, list[float]]) -> None:
        """Append from now on to ``buffers[stream]`` (flat rows of Python floats)."""
        ...


class JointMeasurement(NamedTuple):
    """One arm's joint angles (and rates, where the sensor gives them) at capture time ``t``.

    Attributes:
        t: capture time [s].
        sensor: name of the sensor that measured it.
        arm: the arm's name.
        q: relative joint angles (q1, q2) [rad]; None when not measured.
        q_dot: joint rates [rad/s]; None when the sensor gives none.
    """

    t: float
    sensor: str
    arm: str
    q: tuple[float, float] | None
    q_dot: tuple[float, float] | None = None


class PointError(NamedTuple):
    """What a camera's measured error model says of one measurement: its error is a part
    correlated between frames by the marker's image motion, and a white part.

    Attributes:
        u, v: where the marker's centre is in the image [px].
        corr_sigma: 1-sigma per axis of the correlated part [m] (bias map and pose part).
        white_sigma: 1-sigma per axis of the white part [m] (the pixel noise's).
        corr_px: the correlated part's correlation length in image motion [px]: two successive
            frames of the point d pixels apart have errors correlated by exp(-(d / corr_px)^2).
        tail_p: probability that the white part comes from its tail (the pixel noise's outliers).
        tail_sigma: 1-sigma per axis of that tail [m].
    """

    u: float
    v: float
    corr_sigma: float
    white_sigma: float
    corr_px: float
    tail_p: float = 0.0
    tail_sigma: float = 0.0


class PointMeasurement(NamedTuple):
    """A tracked point's position in the world frame at capture time ``t``.

    Attributes:
        t: capture time [s].
        sensor: name of the sensor (a camera, or ``"fused"`` over several).
        point: the tracked point's name, e.g. ``"left/ee"``.
        p: position in the world frame, shape (3,), [m]; None when not seen.
        sigma: expected 1-sigma error of ``p`` per axis [m] (inf when not seen).
        error: how that error is made, where the camera has a measured error model (its total is
            ``sigma``); None otherwise.
    """

    t: float
    sensor: str
    point: str
    p: tuple[float, float, float] | None
    sigma: float = float("inf")
    error: PointError | None = None


#: Any measurement a sensor produces.
Measurement = JointMeasurement | PointMeasurement


class ArmState(NamedTuple):
    """What a controller knows of its own arm at time ``t`` (the estimator's output).

    Attributes:
        t: time the state refers to [s] (a pass-through estimator: the capture time of the
            newest measurement; a predicting one: the control time).
        q: relative joint angles (q1, q2) [rad].
        q_dot: joint rates [rad/s].
        x: end-effector position in the arm's base frame [m]; None: the controller computes it
            from ``q`` (eq. 3.4).
        x_dot: end-effector velocity in the base frame [m/s]; None: J(q) q̇ (eq. 3.5).
    """

    t: float
    q: tuple[float, float]
    q_dot: tuple[float, float]
    x: tuple[float, float] | None = None
    x_dot: tuple[float, float] | None = None
