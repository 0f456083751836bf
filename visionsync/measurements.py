"""What sensors measure and what an estimator knows: timestamped values, one name each.

A value that was not seen is ``None`` (filterpy's convention: ``update(None)`` keeps the prior),
never a NaN. Every measurement carries its capture time ``t`` and the name of the sensor that made
it; it reaches an estimator through a :class:`~visionsync.delay.DelayLine`, later than ``t``.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["JointMeasurement", "PointMeasurement", "ArmState", "Measurement"]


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


class PointMeasurement(NamedTuple):
    """A tracked point's position in the world frame at capture time ``t``.

    Attributes:
        t: capture time [s].
        sensor: name of the sensor (a camera, or ``"fused"`` over several).
        point: the tracked point's name, e.g. ``"left/ee"``.
        p: position in the world frame, shape (3,), [m]; None when not seen.
        sigma: expected 1-sigma error of ``p`` per axis [m] (inf when not seen).
    """

    t: float
    sensor: str
    point: str
    p: tuple[float, float, float] | None
    sigma: float = float("inf")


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
