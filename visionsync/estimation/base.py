"""The estimator protocol and the pass-through estimator of joint sensors.

An estimator is fed every measurement that has *arrived* (through the sensor's delay line,
ordered by capture time) and is asked, once per control tick, for the arm's state at the control
time::

    est.update(m)           # fold in each measurement that arrived by t (capture time m.t <= t)
    est.predict(t)          # advance to the control time t [s]
    state = est.state(t)    # ArmState for the controller
    est.command(t, tau)     # only a TakesInput whose takes_input: the torque the arm received from t on
    est.record(state, out)  # every recorded tick: what est.channels() declares, from the state it gave

``command`` is the controller → estimator arrow: a model-based estimator
(:class:`~visionsync.estimation.dynamics.DynamicsKalman` in a
:class:`~visionsync.estimation.arm.CameraArmEstimator`) is driven by the torque applied; those
that ignore it (:class:`PassThrough`, the point filters) are never called.
"""

from __future__ import annotations

from collections.abc import Mapping
from math import isfinite
from typing import NamedTuple, Protocol, runtime_checkable

from visionsync.errors import DivergenceError
from visionsync.measurements import ArmState, Channel, JointMeasurement, Measurement

__all__ = ["Estimator", "TakesInput", "Counted", "LosesPoints", "PassThrough", "EstimatorLost",
           "JOINT_CHANNELS", "POINT_CHANNELS"]

#: The joint state an estimator gave the controller (``ArmState.q``, ``q_dot``), recorded as
#: ``P/q_meas``, ``P/q_dot_meas``.
JOINT_CHANNELS = (Channel("q_meas", (2,), "rad"), Channel("q_dot_meas", (2,), "rad/s"))
#: The end effector it gave (``ArmState.x``, ``x_dot``; NaN where it left them to the controller).
POINT_CHANNELS = (Channel("x_est", (2,), "m"), Channel("x_dot_est", (2,), "m/s"))


class EstimatorLost(DivergenceError):
    """An estimator lost its arm (every point coasted too long) and its fallback is ``stop``."""


class Estimator(Protocol):
    """What the runner asks of an arm's estimator (and, of a :class:`TakesInput` whose
    ``takes_input`` is true, ``command(t, tau)`` every control tick).

    Attributes:
        predicts: False when :meth:`predict` does nothing (the tick then skips it).
    """

    predicts: bool

    def channels(self) -> tuple[Channel, ...]:
        """What :meth:`record` gives every recorded tick (names after the arm's prefix)."""
        ...

    def record(self, state: ArmState, out: list[float]) -> None:
        """Append the recorded values of this tick to ``out``, laid out as :meth:`channels`;
        ``state`` is what :meth:`state` gave this tick."""
        ...

    def predict(self, t: float) -> None:
        """Advance the estimate to time ``t`` [s] (no-op for a pass-through)."""

    def update(self, m: Measurement) -> None:
        """Fold in one delivered measurement (``m.q`` or ``m.p`` None: not seen)."""

    def state(self, t: float) -> ArmState | None:
        """The arm's state for the controller at ``t``; None before the first measurement."""


@runtime_checkable
class TakesInput(Protocol):
    """An estimator driven by its arm's input: the runner hands it the torque every tick."""

    #: True when :meth:`command` is wanted (a class may define it and not want it).
    takes_input: bool

    def command(self, t: float, tau: tuple[float, float]) -> None:
        """The torque ``tau`` [N m] the arm received from the control tick ``t`` [s] on."""


@runtime_checkable
class Counted(Protocol):
    """An estimator that counts, per tracked point, what it did with each measurement (a
    run's ``info["estimators"]``)."""

    @property
    def counters(self) -> Mapping[str, NamedTuple]:
        """Each tracked point's counters, by point name."""
        ...


@runtime_checkable
class LosesPoints(Protocol):
    """An estimator that may lose a tracked point (a run's ``info["lost_points"]``)."""

    @property
    def lost_points(self) -> list[NamedTuple]:
        """Every time a point was lost, in order."""
        ...


#: ``tuple.__new__`` builds a NamedTuple without its Python-level ``__new__`` (half the cost on
#: the 1 kHz path; the fields are positional, in declaration order).
_new = tuple.__new__


class PassThrough:
    """The newest joint measurement, as it is: what the controllers saw before estimators.

    The state's time is the capture time of that measurement; a measurement without a value
    (``q`` None or not finite) keeps the previous state (hold last), and a measurement without
    finite rates keeps the previous rates. ``x``/``x_dot`` are left to the controller (computed from ``q``).
    """

    #: ``predict`` is a no-op (the tick skips it); no ``x``/``x_dot`` is ever given.
    predicts = False

    def __init__(self) -> None:
        self._state: ArmState | None = None

    def hold(self, state: ArmState | None) -> None:
        """Hold ``state`` as the newest measurement's (the C loop writes its state back)."""
        self._state = state

    def channels(self) -> tuple[Channel, ...]:
        """The joint state it gave (:data:`JOINT_CHANNELS`)."""
        return JOINT_CHANNELS

    def record(self, state: ArmState, out: list[float]) -> None:
        out.extend(state[1])
        out.extend(state[2])

    def predict(self, t: float) -> None:
        return None

    def update(self, m: Measurement) -> None:
        if type(m) is not JointMeasurement or m[3] is None:
            return
        q1, q2 = m[3]
        if not (isfinite(q1) and isfinite(q2)):  # a NaN is a missing value, never a state
            return
        q_dot = m[4]
        if q_dot is None or not (isfinite(q_dot[0]) and isfinite(q_dot[1])):
            prev = self._state
            q_dot = prev.q_dot if prev is not None else (0.0, 0.0)
        self._state = _new(ArmState, (m[0], m[3], q_dot, None, None))

    def state(self, t: float) -> ArmState | None:
        return self._state
