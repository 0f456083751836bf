"""What an arm estimator does once a tracked point is lost: the fallback policy, shared by the
point-filter estimator (:class:`~visionsync.estimation.arm.CameraArmEstimator`) and the dynamics
filter's (:class:`~visionsync.estimation.dynamics_arm.DynamicsArmEstimator`).

A point is lost once its filter has coasted longer than its ``max_coast``. The state then follows
the fallback: ``"encoder"`` (the encoders' joint state; x, x' left to the controller), ``"hold"``
(the last state given while tracking, x' = 0; without encoders q is held too, q' = 0) or
``"stop"`` (:class:`~visionsync.estimation.base.EstimatorLost`). Every loss is kept as a
:class:`LostPoint` (a run's ``info["lost_points"]``).
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple, Protocol

from visionsync.errors import ConfigError
from visionsync.estimation.base import EstimatorLost
from visionsync.estimation.replay import Counters, choice
from visionsync.measurements import ArmState

__all__ = ["LostPoint", "FALLBACKS", "Tracked", "CoastClock", "LostPolicy"]

log = logging.getLogger(__name__)

#: What the state becomes once a point is lost.
FALLBACKS = ("encoder", "hold", "stop")


class LostPoint(NamedTuple):
    """A tracked point lost: it coasted longer than its filter's ``max_coast``.

    Attributes:
        point: the point's name (``left/ee``).
        t_lost: when the estimator gave it up [s].
        t_regained: when tracking came back [s] (None: not before the run ended).
        fallback: what the state followed meanwhile (``encoder``, ``hold`` or ``stop``).
    """

    point: str
    t_lost: float
    t_regained: float | None
    fallback: str


class Tracked(Protocol):
    """What the policy reads of a tracked point's filter."""

    max_coast: float

    @property
    def t_last(self) -> float | None:
        """Capture time of the newest accepted measurement [s]; None before the first."""

    def coast_time(self, t: float) -> float:
        """``t`` minus the capture time of the newest accepted measurement [s] (inf before)."""


class CoastClock:
    """The bookkeeping of a point filter without covariance, the part the finite difference and
    the α-β tracker share: its counters (accepted, rejected, too late, missing), its newest
    accepted capture time ``_t`` [s] (None before the first, kept by the filter), its
    ``max_coast`` [s] and whether the newest measurement delivered saw the point."""

    _t: float | None
    max_coast: float

    @property
    def t_last(self) -> float | None:
        """Capture time of the newest accepted measurement [s]; None before the first."""
        return self._t

    def _start_clock(self) -> None:
        self._t_seen, self._seen_ok = -math.inf, False
        self._n = [0, 0, 0, 0]

    @property
    def counters(self) -> Counters:
        """accepted, rejected (always 0: no gate), too_late (older than the newest), missing."""
        return Counters(*self._n)

    def _missing(self, t: float) -> None:
        """A measurement captured at ``t`` [s] that did not see the point."""
        self._n[3] += 1
        if t >= self._t_seen:
            self._t_seen, self._seen_ok = t, False

    def _too_late(self) -> None:
        self._n[2] += 1

    def _accepted(self, t: float) -> None:
        """A measurement captured at ``t`` [s] folded in."""
        self._n[0] += 1
        if t >= self._t_seen:
            self._t_seen, self._seen_ok = t, True

    def coast_time(self, t: float) -> float:
        """``t`` minus the newest accepted capture time [s]; inf before the first."""
        return math.inf if self._t is None else t - self._t

    def lost(self, t: float) -> bool:
        """Coasted longer than ``max_coast`` (or never acquired)."""
        return self.coast_time(t) > self.max_coast

    def status(self, t: float) -> str:
        """``"lost"``, ``"coasting"`` (the newest delivered measurement was missing) or ``"tracking"``."""
        if self.lost(t):
            return "lost"
        return "tracking" if self._seen_ok else "coasting"


class LostPolicy:
    """One arm's fallback once a point is lost, and the record of every loss.

    Args:
        arm: the arm's name (in the log lines and the stop's message).
        fallback: ``"encoder"``, ``"hold"`` or ``"stop"``.
        encoders: whether the arm's estimator reads encoders (``"encoder"`` needs them).
    """

    def __init__(self, arm: str, fallback: str, encoders: bool) -> None:
        self.arm = arm
        self.fallback = choice("fallback", fallback, FALLBACKS)
        if not encoders and fallback == "encoder":
            raise ConfigError(
                "fallback 'encoder' needs encoders, which the arm's sensors have not; valid: hold, stop"
            )
        self._was_lost = False
        self._events: list[LostPoint] = []

    def tracking(self, t: float) -> None:
        """Every point is tracked at ``t`` [s]: a loss before ends here."""
        if self._was_lost:
            log.info("arm %r: tracking again at t = %.4f s", self.arm, t)
            self._was_lost = False
            self._events[-1] = self._events[-1]._replace(t_regained=t)

    def state(self, t: float, name: str, f: Tracked, q: tuple[float, float] | None,
              q_dot: tuple[float, float], last: ArmState | None) -> ArmState | None:
        """The state at ``t`` [s] with point ``name`` (its filter ``f``) lost: ``q``, ``q_dot`` the
        encoders' newest (``q`` None: none yet, or no encoders), ``last`` the last state given while
        tracking."""
        acquired = f.t_last is not None
        if acquired and not self._was_lost:
            log.warning("arm %r: point %r lost at t = %.4f s (fallback %s)", self.arm, name, t, self.fallback)
            self._was_lost = True
            self._events.append(LostPoint(name, t, None, self.fallback))
        if self.fallback == "encoder":
            return None if q is None else ArmState(t, q, q_dot)
        if not acquired:
            return None
        if self.fallback == "stop":
            raise EstimatorLost(
                f"arm {self.arm!r}: point {name!r} lost at t = {t:.4f} s "
                f"(coasted {f.coast_time(t):.4f} s > max_coast {f.max_coast:.4f} s)"
            )
        if last is None or last.x is None:
            return None
        if q is None:  # no encoders (or none read yet): the joint state is held too
            return ArmState(t, last.q, (0.0, 0.0), last.x, (0.0, 0.0))
        return ArmState(t, q, q_dot, last.x, (0.0, 0.0))

    @property
    def events(self) -> list[LostPoint]:
        """Every loss, in order (a copy)."""
        return list(self._events)
