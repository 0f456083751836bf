"""The estimator protocol and the pass-through estimator of joint sensors.

An estimator is fed every measurement that has *arrived* (through the sensor's delay line,
ordered by capture time) and is asked, once per control tick, for the arm's state at the control
time::

    est.update(m)           # fold in each measurement that arrived by t (capture time m.t <= t)
    est.predict(t)          # advance to the control time t [s]
    state = est.state(t)    # ArmState for the controller
    est.command(t, tau)     # only where est.takes_input: the torque the arm received from t on

The last is the controller → estimator arrow: a model-based estimator
(:class:`~visionsync.estimation.dynamics.DynamicsKalman` in a
:class:`~visionsync.estimation.arm.CameraArmEstimator`) is driven by the torque applied; those
that ignore it (:class:`PassThrough`, the point filters) are never called.
"""

from __future__ import annotations

from math import isfinite
from typing import Protocol

from visionsync.errors import DivergenceError
from visionsync.measurements import ArmState, JointMeasurement, Measurement

__all__ = ["Estimator", "TakesInput", "PassThrough", "EstimatorLost"]


class EstimatorLost(DivergenceError):
    """An estimator lost its arm (every point coasted too long) and its fallback is ``stop``."""


class Estimator(Protocol):
    """What the runner asks of an arm's estimator (and, where its ``takes_input`` is true,
    ``command(t, tau)`` every control tick: :class:`TakesInput`)."""

    def predict(self, t: float) -> None:
        """Advance the estimate to time ``t`` [s] (no-op for a pass-through)."""

    def update(self, m: Measurement) -> None:
        """Fold in one delivered measurement (``m.q`` or ``m.p`` None: not seen)."""

    def state(self, t: float) -> ArmState | None:
        """The arm's state for the controller at ``t``; None before the first measurement."""


class TakesInput(Protocol):
    """An estimator driven by its arm's input: the runner hands it the torque every tick."""

    #: True when :meth:`command` is wanted (a class may define it and not want it).
    takes_input: bool

    def command(self, t: float, tau: tuple[float, float]) -> None:
        """The torque ``tau`` [N m] the arm received from the control tick ``t`` [s] on."""


#: ``tuple.__new__`` builds a NamedTuple without its Python-level ``__new__`` (half the cost on
#: the 1 kHz path; the fields are positional, in declaration order).
_new = tuple.__new__


class PassThrough:
    """The newest joint measurement, as it is: what the controllers saw before estimators.

    The state's time is the capture time of that measurement; a measurement without a value
    (``q`` None or not finite) keeps the previous state (hold last), and a measurement without
    finite rates keeps the previous rates. ``x``/``x_dot`` are left to the controller (computed from ``q``).
    """

    #: ``predict`` is a no-op (the runner skips it); no ``x``/``x_dot`` is ever given.
    predicts = False
    gives_x = False

    def __init__(self) -> None:
        self._state: ArmState | None = None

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
