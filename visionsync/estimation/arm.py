"""Arm estimators closed through cameras: the :class:`~visionsync.estimation.base.Estimator` of one arm.

A camera point (``f"{arm}/ee"``, ``f"{arm}/elbow"``) arrives in the world frame; it is mapped into
the arm's *believed* base frame, x_base = (R_world_base^T (p_world - p_world_base))[:2], filtered by
a point filter (:class:`~visionsync.estimation.kalman.PointKalman`, the baseline
:class:`~visionsync.estimation.baseline.FiniteDifferenceLowPass`, or, fused with the encoders,
:class:`~visionsync.estimation.fused.FusedKalman`) and predicted to the control time. The filter
of the arm's joint state that knows its dynamics and the torque applied is an estimator of its
own, :class:`~visionsync.estimation.dynamics_arm.DynamicsArmEstimator`; both share the fallback
policy of :mod:`visionsync.estimation.lost` and the :class:`~visionsync.geometry.base_pose.BasePose`.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.dynamics.arm import PlanarKinematics, ee_velocity_from_trig, fk, trig
from visionsync.errors import ConfigError
from visionsync.estimation.base import JOINT_CHANNELS, POINT_CHANNELS
from visionsync.estimation.fused import FusedKalman
from visionsync.estimation.kalman import PointFilter
from visionsync.estimation.lost import LostPoint, LostPolicy
from visionsync.estimation.replay import Counters, choice
from visionsync.geometry.base_pose import BasePose, base_pose_of
from visionsync.measurements import ArmState, Channel, JointMeasurement, Measurement, PointMeasurement

__all__ = ["CameraArmEstimator", "joints_from_points", "worst_status"]

_NAN2 = (math.nan, math.nan)


def _wrap(a: float) -> float:
    """Angle wrapped to (-pi, pi] [rad]."""
    w = math.atan2(math.sin(a), math.cos(a))
    return math.pi if w == -math.pi else w


_Vec2 = Sequence[float] | NDArray[np.float64]


def joints_from_points(
    elbow: _Vec2, ee: _Vec2, elbow_dot: _Vec2, ee_dot: _Vec2
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Joint angles and rates of a planar 2-link arm from its elbow and end effector (base frame).

    q1 = atan2(e_y, e_x), q2 = wrap(atan2(d_y, d_x) - q1) with d = ee - elbow, wrapped to (-pi, pi].
    With two points there is no elbow branch to choose: the sign of q2 is the side of the
    base-elbow line the end effector lies on. The rates differentiate those atan2 expressions,

        q1' = (e_x e_y' - e_y e_x') / |e|^2,   q2' = (d_x d_y' - d_y d_x') / |d|^2 - q1',

    which equals J^-1 x' for rigid-link velocities but, unlike J^-1, stays regular at q2 = 0
    (the stretched arm) and uses both points.

    Args:
        elbow, ee: positions, shape (2,), [m].
        elbow_dot, ee_dot: velocities, shape (2,), [m/s].

    Returns:
        (q1, q2) [rad] and (q1', q2') [rad/s].
    """
    ex, ey = float(elbow[0]), float(elbow[1])
    dx, dy = float(ee[0]) - ex, float(ee[1]) - ey
    evx, evy = float(elbow_dot[0]), float(elbow_dot[1])
    dvx, dvy = float(ee_dot[0]) - evx, float(ee_dot[1]) - evy
    q1 = math.atan2(ey, ex)
    q2 = _wrap(math.atan2(dy, dx) - q1)
    w1 = (ex * evy - ey * evx) / (ex * ex + ey * ey)
    w12 = (dx * dvy - dy * dvx) / (dx * dx + dy * dy)
    return (q1, q2), (w1, w12 - w1)


class CameraArmEstimator:
    """One arm's estimator closed through cameras by point filters, predicted to the control time.

    What the arm state is made of, by what it reads (``encoders``) and estimates (``bias``):

    * encoders: q, q' pass through from the newest JointMeasurement (encoders); x, x' from the
      end-effector point filter (``f"{arm}/ee"``) in the believed base frame.
    * no encoders: also q, q' from the elbow and end-effector filters (:func:`joints_from_points`).
    * encoders and ``bias``: a :class:`~visionsync.estimation.fused.FusedKalman` of [x, v, b] fed the
      encoder kinematics FK(q_enc) (every JointMeasurement) and the camera; x = estimated x and
      x' = estimated v, both in the believed base frame at the control time (J q'_enc would be the
      encoders' frame and needs encoder rates; the filter's v is fed by FK(q_enc) at the encoder
      rate, so it carries no camera lag), q, q' from the encoders.

    Once a point is lost (coasted longer than its filter's ``max_coast``) the state follows
    ``fallback`` (:class:`~visionsync.estimation.lost.LostPolicy`): ``"encoder"`` (x, x' None:
    the controller computes them from q), ``"hold"`` (the last state given while tracking, x' = 0;
    without encoders q is held too, q' = 0) or ``"stop"``
    (:class:`~visionsync.estimation.base.EstimatorLost`). Before a point is first seen the state is
    None (``"encoder"``: the encoder state).

    Args:
        arm: the arm's name (prefix of its point names, ``JointMeasurement.arm``).
        base_pose: believed base pose (a :class:`BasePose` or a pair (R_world_base, p_world_base)).
        point_filter_factory: builds one point filter per tracked point (no arguments), e.g.
            ``lambda: PointKalman("cv", q=2.0)``; ``bias`` needs one that builds FusedKalman.
        encoders: whether the arm reads its encoders' joint angles (else q from the points).
        bias: whether the hand-measured base's bias is a state of the filter (needs ``encoders``).
        fallback: ``"encoder"``, ``"hold"`` or ``"stop"``.
        kinematics: link lengths (needed by ``bias`` for FK(q_enc), and by ``velocity``
            ``"encoder"``).
        velocity: how an arm with encoders and no bias carries the camera to the control time:
            ``"filter"`` (the point filter's own prediction and velocity) or ``"encoder"`` (the
            camera gives the position at its capture time t_c, the encoder kinematics the motion since:
            x(t) = x̂(t_c) + FK(q(t)) − FK(q(t_c)), and x' = J(q) q').
    """

    #: The point filters ignore the torque (the tick never calls :meth:`command`).
    takes_input = False
    #: :meth:`predict` does nothing (each posterior is predicted to ``t`` by :meth:`state`).
    predicts = False

    def __init__(
        self,
        arm: str,
        base_pose: BasePose | tuple[ArrayLike, ArrayLike],
        point_filter_factory: Callable[[], PointFilter],
        *,
        encoders: bool = True,
        bias: bool = False,
        fallback: str = "encoder",
        kinematics: PlanarKinematics | None = None,
        velocity: str = "filter",
    ) -> None:
        if not isinstance(arm, str) or not arm:
            raise ConfigError(f"arm must be a non-empty name, got {arm!r}")
        self.arm = arm
        self.encoders, self.bias = bool(encoders), bool(bias)
        if self.bias and not self.encoders:
            raise ConfigError("bias (the hand-measured base's bias a state) needs the encoders' q: "
                              "encoders=True")
        self._lost = LostPolicy(arm, fallback, encoders=self.encoders)
        self.fallback = self._lost.fallback
        if self.bias and kinematics is None:
            raise ConfigError("bias (the hand-measured base's bias a state) needs the arm's kinematics (link "
                              "lengths) for FK(q_enc)")
        self.velocity = choice("velocity", velocity, ("filter", "encoder"))
        if velocity == "encoder" and (not self.encoders or self.bias or kinematics is None):
            raise ConfigError(
                "velocity 'encoder' needs the encoders, no bias state, the arm's kinematics and point filters"
            )
        if not callable(point_filter_factory):
            raise ConfigError(f"point_filter_factory must be callable, got {point_filter_factory!r}")
        self._base = base_pose_of(base_pose)
        self._kin = kinematics
        names = [f"{arm}/ee"] if self.encoders else [f"{arm}/elbow", f"{arm}/ee"]
        self._filters: dict[str, PointFilter] = {n: point_filter_factory() for n in names}
        self._ee = self._filters[f"{arm}/ee"]
        self._elbow = self._filters.get(f"{arm}/elbow")
        if self.bias and not isinstance(self._ee, FusedKalman):
            raise ConfigError(
                "bias (the hand-measured base's bias a state) needs a point_filter_factory that builds "
                "FusedKalman, "
                f"got {type(self._ee).__name__}"
            )
        self._fk_hist: list[tuple[float, float, float]] = []  # (t, FK(q_enc)) for velocity 'encoder'
        self._t_q: float | None = None
        self._q: tuple[float, float] | None = None
        self._q_dot: tuple[float, float] = (0.0, 0.0)
        self._last: ArmState | None = None  # the last state given while tracking

    # -- the Estimator protocol
    def predict(self, t: float) -> None:
        """Nothing to advance: :meth:`state` predicts each posterior to ``t``."""

    def update(self, m: Measurement) -> None:
        """Fold in a delivered measurement of this arm (others are ignored)."""
        if isinstance(m, JointMeasurement):
            if m.arm != self.arm or m.q is None or not self.encoders:
                return
            if self._t_q is None or m.t >= self._t_q:
                self._t_q, self._q = m.t, (float(m.q[0]), float(m.q[1]))
                if m.q_dot is not None:
                    self._q_dot = (float(m.q_dot[0]), float(m.q_dot[1]))
            if self.velocity == "encoder":
                kin = self._kin
                assert kin is not None
                fx, fy = fk(kin.l1, kin.l2, float(m.q[0]), float(m.q[1]))
                hist = self._fk_hist
                hist.append((m.t, fx, fy))
                if len(hist) > 4096:  # a few seconds at 1 kHz: far more than any latency
                    del hist[:2048]
            if self.bias:
                kin = self._kin
                assert kin is not None and isinstance(self._ee, FusedKalman)
                self._ee.update_encoder(m.t, fk(kin.l1, kin.l2, float(m.q[0]), float(m.q[1])))
        elif isinstance(m, PointMeasurement):
            f = self._filters.get(m.point)
            if f is None:
                return
            f.update(m.t, None if m.p is None else self._base.to_base(m.p), m.sigma)

    def state(self, t: float) -> ArmState | None:
        """The arm's state at the control time ``t`` [s] (see the class docstring)."""
        for name, f in self._filters.items():
            if f.lost(t):
                return self._lost.state(t, name, f, self._q, self._q_dot, self._last)
        self._lost.tracking(t)
        ee = self._ee.predict_to(t)
        assert ee is not None
        x, x_dot = (float(ee.p[0]), float(ee.p[1])), (float(ee.v[0]), float(ee.v[1]))
        if self.velocity == "encoder" and self._fk_hist:
            x = self._carried(t) or x
        if self._elbow is not None:
            el = self._elbow.predict_to(t)
            assert el is not None
            q, q_dot = joints_from_points(el.p, ee.p, el.v, ee.v)
        elif self._q is None:
            return None
        else:
            q, q_dot = self._q, self._q_dot
            if self.velocity == "encoder":  # x' = J(q) q' (eq. 3.5) in the base frame
                kin = self._kin
                assert kin is not None
                x_dot = ee_velocity_from_trig(kin.l1, kin.l2, *trig(q[0], q[1]), q_dot[0], q_dot[1])
        self._last = ArmState(t, q, q_dot, x, x_dot)
        return self._last

    # -- what is recorded of the estimator: the state it gave
    def channels(self) -> tuple[Channel, ...]:
        """The state it gave (q, q', x, x'; x, x' NaN where left to the controller)."""
        return JOINT_CHANNELS + POINT_CHANNELS

    def record(self, state: ArmState, out: list[float]) -> None:
        """Append ``state`` (what :meth:`state` gave this tick)."""
        out.extend(state[1])
        out.extend(state[2])
        out.extend(state[3] or _NAN2)
        out.extend(state[4] or _NAN2)

    def _carried(self, t: float) -> tuple[float, float] | None:
        """x̂(t_c) + FK(q(t)) − FK(q(t_c)): the camera's position carried to ``t`` by the encoders."""
        t_c = getattr(self._ee, "t_posterior", None)
        if t_c is None:
            return None
        hist = self._fk_hist
        times = [h[0] for h in hist[-256:]]
        i = bisect.bisect_right(times, t_c + 1e-12) - 1
        if i < 0:
            return None
        base = hist[len(hist) - len(times) + i]
        now = hist[-1]
        at = self._ee.predict_to(t_c)
        assert at is not None
        return float(at.p[0]) + now[1] - base[1], float(at.p[1]) + now[2] - base[2]

    # -- status
    def status(self, t: float) -> str:
        """``"lost"`` if a point is lost at ``t``, else ``"coasting"`` if one coasts, else ``"tracking"``."""
        return worst_status(f.status(t) for f in self._filters.values())

    @property
    def counters(self) -> dict[str, Counters]:
        """Each tracked point's counters (accepted, rejected, too_late, missing), by point name."""
        return {n: f.counters for n, f in self._filters.items()}

    @property
    def lost_points(self) -> list[LostPoint]:
        """Every time a point was lost (coasted past its ``max_coast``), in order: when, and when
        tracking came back (None: it did not before the run ended)."""
        return self._lost.events

    @property
    def filters(self) -> dict[str, PointFilter]:
        """The point filters, by point name (read them; feed them through :meth:`update`)."""
        return dict(self._filters)


def worst_status(states: Iterable[str]) -> str:
    """``"lost"`` if any of ``states`` is, else ``"coasting"`` if any is, else ``"tracking"``."""
    seen = set(states)
    for s in ("lost", "coasting"):
        if s in seen:
            return s
    return "tracking"
