"""The dynamics filter as an arm's estimator: every point and the encoders into one filter of the
joint state that knows the arm's dynamics and the torque applied.

A camera point (``f"{arm}/ee"``, ``f"{arm}/elbow"``) arrives in the world frame and is mapped into
the arm's *believed* base frame, as for the point filters
(:class:`~visionsync.estimation.arm.CameraArmEstimator`); the encoders' angles are folded in as
they are; the torque the controller applied drives the prediction (:meth:`command`, the
controller → estimator arrow). The state is the filter's estimate at the control time: q, q'
and x = FK(q) (+ b, the camera's bias from a hand-measured base), x' = J(q) q'.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from numpy.typing import ArrayLike

from visionsync.errors import ConfigError
from visionsync.estimation.base import JOINT_CHANNELS, POINT_CHANNELS
from visionsync.estimation.dynamics import NIS_CHANNELS, DynamicsKalman, estimate_channels
from visionsync.estimation.lost import LostPoint, LostPolicy
from visionsync.estimation.replay import Counters
from visionsync.geometry.base_pose import BasePose, base_pose_of
from visionsync.measurements import ArmState, Channel, JointMeasurement, Measurement, PointMeasurement

__all__ = ["DynamicsArmEstimator", "POINTS"]

#: The camera points the filter measures, by name, with its index of them (0 elbow, 1 end effector).
POINTS = {"elbow": 0, "ee": 1}

_NAN2 = (math.nan, math.nan)
_new = tuple.__new__  # _new(ArmState, (t, q, q_dot, x, x_dot)): an ArmState without its __new__'s frame


class DynamicsArmEstimator:
    """One arm's :class:`~visionsync.estimation.dynamics.DynamicsKalman`, fed the camera points
    ``points`` and, with ``encoders``, the encoders' angles, driven by the torque applied.

    The filter is registered as the end effector's (:attr:`filters`, :attr:`counters`); the
    fallback once it is lost is :class:`~visionsync.estimation.lost.LostPolicy`'s.

    Args:
        arm: the arm's name (prefix of its point names, ``JointMeasurement.arm``).
        base_pose: believed base pose (a :class:`BasePose` or a pair (R_world_base, p_world_base)).
        joint_filter: the arm's filter; one with the bias state needs ``encoders`` (the bias is
            between the encoders' kinematics and the cameras).
        points: the camera points it folds in (``"ee"``, and ``"elbow"`` without encoders).
        encoders: whether the encoders' angles are folded in (and followed by ``"encoder"``).
        fallback: ``"encoder"``, ``"hold"`` or ``"stop"``.
    """

    #: :meth:`command` is wanted every control tick: the torque drives the filter.
    takes_input = True
    #: :meth:`predict` keeps the filter's prior at every control tick.
    predicts = True

    def __init__(self, arm: str, base_pose: BasePose | tuple[ArrayLike, ArrayLike],
                 joint_filter: DynamicsKalman, *, points: Sequence[str] = ("ee",), encoders: bool = True,
                 fallback: str = "encoder") -> None:
        if not isinstance(arm, str) or not arm:
            raise ConfigError(f"arm must be a non-empty name, got {arm!r}")
        if not isinstance(joint_filter, DynamicsKalman):
            raise ConfigError(f"joint_filter must be a DynamicsKalman, got {type(joint_filter).__name__}")
        unknown = [p for p in points if p not in POINTS]
        if unknown or "ee" not in points:
            raise ConfigError(f"points must name the end effector and may name the elbow "
                              f"({', '.join(POINTS)}), got {', '.join(points)}")
        if joint_filter.bias and not encoders:
            raise ConfigError("a joint filter with the bias state needs encoders (the bias is between "
                              "their kinematics and the cameras)")
        self.arm = arm
        self._lost = LostPolicy(arm, fallback, encoders=encoders)
        self.fallback = self._lost.fallback
        self.encoders = encoders
        self._base = base_pose_of(base_pose)
        self._joint = joint_filter
        # the filter's own methods, called every control tick: one call less each
        self.predict = joint_filter.predict  # type: ignore[method-assign]
        self.command = joint_filter.command  # type: ignore[method-assign,assignment]
        self._points = {f"{arm}/{p}": POINTS[p] for p in points}
        self._filters = {f"{arm}/ee": joint_filter}
        self._t_q: float | None = None
        # the newest encoder angles and rates as delivered, made floats when the fallback reads them
        # (:meth:`state` once lost): a reading arrives every control tick
        self._q_in: tuple[float, float] | None = None
        self._q_dot_in: tuple[float, float] | None = None
        self._last: ArmState | None = None  # the last state given while tracking

    # -- the Estimator protocol
    def predict(self, t: float) -> None:
        """The filter keeps its prior at the control tick ``t`` [s]."""
        self._joint.predict(t)

    def command(self, t: float, tau: tuple[float, float]) -> None:
        """The torque ``tau`` [N m] applied from the control tick ``t`` [s] on: the filter's input."""
        self._joint.command(t, tau)

    def update(self, m: Measurement) -> None:
        """Fold in a delivered measurement of this arm (others are ignored)."""
        if isinstance(m, JointMeasurement):
            q = m.q
            if m.arm != self.arm or q is None or not self.encoders:
                return
            t, t_q = m.t, self._t_q
            if t_q is None or t >= t_q:  # kept as given where immutable (a tuple), else copied
                self._t_q, self._q_in = t, q if type(q) is tuple else (float(q[0]), float(q[1]))
                q_dot = m.q_dot
                if q_dot is not None:
                    self._q_dot_in = q_dot if type(q_dot) is tuple else (float(q_dot[0]), float(q_dot[1]))
            self._joint.update_encoder(t, q)
        elif isinstance(m, PointMeasurement):
            which = self._points.get(m.point)
            if which is not None:
                self._joint.update_point(m.t, which, None if m.p is None else self._base.to_base(m.p),
                                         m.sigma, m.sensor, m.error)

    def state(self, t: float) -> ArmState | None:
        """q, q' of the filter at ``t`` [s]; x = FK(q) (+ b), x' = J(q) q' in the believed base
        frame (the fallback's state once the filter is lost)."""
        f = self._joint
        if f.lost(t):
            q, q_dot = self._q_in, self._q_dot_in
            return self._lost.state(t, f"{self.arm}/ee", f, None if q is None else (float(q[0]), float(q[1])),
                                    (0.0, 0.0) if q_dot is None else (float(q_dot[0]), float(q_dot[1])),
                                    self._last)
        self._lost.tracking(t)
        est = f.end_effector(t)
        assert est is not None
        self._last = _new(ArmState, (t, *est))
        return self._last

    @property
    def joint_filter(self) -> DynamicsKalman:
        """The arm's joint-state filter."""
        return self._joint

    # -- what is recorded: the state it gave, then the filter's disturbance (and bias) estimate
    def channels(self) -> tuple[Channel, ...]:
        """The state it gave (q, q', x, x'), then the filter's disturbance (and bias) estimate."""
        own = JOINT_CHANNELS + POINT_CHANNELS
        return own + tuple(Channel(n, sh, u) for n, sh, u in self._joint.record_channels())

    def record(self, state: ArmState, out: list[float]) -> None:
        """Append ``state`` (what :meth:`state` gave this tick) and the filter's newest entry."""
        out.extend(state[1])
        out.extend(state[2])
        out.extend(state[3] or _NAN2)
        out.extend(state[4] or _NAN2)
        out.extend(self._joint.record_row())

    # -- what the filter logs: each measurement's NIS, its estimate every estimate_every ticks
    def log_channels(self) -> tuple[Channel, ...]:
        """The ``nis`` and ``estimates`` streams of the filter."""
        return (tuple(Channel(n, (), u, "nis") for n, u in NIS_CHANNELS)
                + tuple(Channel(n, sh, u, "estimates") for n, sh, u in estimate_channels(self._joint.bias)))

    def attach_log(self, buffers: Mapping[str, list[float]]) -> None:
        """The filter logs into ``buffers["nis"]`` and ``buffers["estimates"]``."""
        self._joint.nis_log, self._joint.estimate_log = buffers["nis"], buffers["estimates"]

    # -- status
    def status(self, t: float) -> str:
        """``"lost"``, ``"coasting"`` or ``"tracking"`` at ``t`` (the filter's)."""
        return self._joint.status(t)

    @property
    def counters(self) -> dict[str, Counters]:
        """The filter's counters, as the end effector's."""
        return {n: f.counters for n, f in self._filters.items()}

    @property
    def lost_points(self) -> list[LostPoint]:
        """Every time the filter was lost, in order (see :class:`LostPoint`)."""
        return self._lost.events

    @property
    def filters(self) -> dict[str, DynamicsKalman]:
        """The filter, as the end effector's (read it; feed it through :meth:`update`)."""
        return dict(self._filters)
