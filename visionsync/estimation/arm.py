"""Arm estimators closed through cameras: the :class:`~visionsync.estimation.base.Estimator` of one arm.

A camera point (``f"{arm}/ee"``, ``f"{arm}/elbow"``) arrives in the world frame; it is mapped into
the arm's *believed* base frame, x_base = (R_world_base^T (p_world - p_world_base))[:2], filtered by
a point filter (:class:`~visionsync.estimation.kalman.PointKalman`, the baseline
:class:`~visionsync.estimation.baseline.FiniteDifferenceLowPass`, or, fused with the encoders,
:class:`~visionsync.estimation.fused.FusedKalman`) and predicted to the control time; or every
point and the encoders feed one filter of the arm's joint state that knows its dynamics and the
torque applied (:class:`~visionsync.estimation.dynamics.DynamicsKalman`).
"""

from __future__ import annotations

import bisect
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.dynamics.arm import PlanarKinematics, ee_velocity_from_trig, fk, trig
from visionsync.dynamics.transition import point, point_jacobian
from visionsync.errors import ConfigError
from visionsync.estimation.base import JOINT_CHANNELS, POINT_CHANNELS, EstimatorLost
from visionsync.estimation.dynamics import NIS_CHANNELS, DynamicsKalman, estimate_channels
from visionsync.estimation.fused import FusedKalman
from visionsync.estimation.kalman import Counters, PointFilter, _choice
from visionsync.measurements import ArmState, Channel, JointMeasurement, Measurement, PointMeasurement

__all__ = ["BasePose", "CameraArmEstimator", "LostPoint", "joints_from_points", "MODES", "FALLBACKS"]

log = logging.getLogger(__name__)

#: What the camera gives the arm state (see :class:`CameraArmEstimator`).
MODES = ("vision", "vision_only", "fused")
#: What the state becomes once a point is lost.
FALLBACKS = ("encoder", "hold", "stop")


_NAN2 = (math.nan, math.nan)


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


@dataclass(frozen=True, eq=False)
class BasePose:
    """The believed pose of an arm's base in the world.

    Attributes:
        R_world_base: orientation, shape (3, 3), a rotation (checked to 1e-6).
        p_world_base: origin, shape (3,), [m].
        cov: covariance of its planar pose (x, y along the first two axes of R_world_base [m], the
            heading about its z [rad]), shape (3, 3); None where unknown (hand-measured).
    """

    R_world_base: NDArray[np.float64]
    p_world_base: NDArray[np.float64]
    cov: NDArray[np.float64] | None = None
    _Rt: NDArray[np.float64] = field(init=False, repr=False)  # first two rows of R^T, (2, 3)

    def __post_init__(self) -> None:
        R = np.array(self.R_world_base, dtype=float)
        p = np.array(self.p_world_base, dtype=float)
        if R.shape != (3, 3) or p.shape != (3,):
            raise ConfigError(f"base pose needs R (3, 3) and p (3,), got {R.shape} and {p.shape}")
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        if not (err < 1e-6 and np.linalg.det(R) > 0):
            raise ConfigError(
                f"R_world_base is not a rotation (|R^T R - I| = {err:.3g}, det {np.linalg.det(R):.3g})"
            )
        R.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "R_world_base", R)
        object.__setattr__(self, "p_world_base", p)
        object.__setattr__(self, "_Rt", np.ascontiguousarray(R.T[:2]))

    def to_base(self, p_world: ArrayLike) -> NDArray[np.float64]:
        """The planar base-frame coordinates of a world point, shape (2,), [m]."""
        return self._Rt @ (np.asarray(p_world, dtype=float) - self.p_world_base)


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
    """One arm's estimator closed through cameras, predicted to the control time.

    Modes:

    * ``"vision"``: q, q' pass through from the newest JointMeasurement (encoders); x, x' from the
      end-effector point filter (``f"{arm}/ee"``) in the believed base frame.
    * ``"vision_only"``: also q, q' from the elbow and end-effector filters
      (:func:`joints_from_points`); no encoders.
    * ``"fused"``: a :class:`~visionsync.estimation.fused.FusedKalman` of [x, v, b] fed the encoder
      kinematics FK(q_enc) (every JointMeasurement) and the camera; x = estimated x and
      x' = estimated v, both in the believed base frame at the control time (J q'_enc would be the
      encoders' frame and needs encoder rates; the filter's v is fed by FK(q_enc) at the encoder
      rate, so it carries no camera lag), q, q' from the encoders.

    With a ``joint_filter`` (:class:`~visionsync.estimation.dynamics.DynamicsKalman`) every mode
    feeds that one filter: the camera points (the end effector; ``vision_only`` the elbow too), the
    encoders' angles where the mode has encoders, and the torque applied every control tick
    (:meth:`command`); q, q' are its estimate at the control time, x = FK(q) (+ b, the camera
    bias of ``fused``) and x' = J(q) q'. The filter is registered as the end effector's
    (:attr:`filters`, :attr:`counters`).

    Once a point is lost (coasted longer than its filter's ``max_coast``) the state follows
    ``fallback``: ``"encoder"`` (x, x' None: the controller computes them from q), ``"hold"``
    (the last state given while tracking, x' = 0; vision_only also holds q with q' = 0) or
    ``"stop"`` (:class:`~visionsync.estimation.base.EstimatorLost`). Before a point is first seen
    the state is None (``"encoder"``: the encoder state).

    Args:
        arm: the arm's name (prefix of its point names, ``JointMeasurement.arm``).
        base_pose: believed base pose (a :class:`BasePose` or a pair (R_world_base, p_world_base)).
        point_filter_factory: builds one point filter per tracked point (no arguments), e.g.
            ``lambda: PointKalman("cv", q=2.0)``; ``"fused"`` needs one that builds FusedKalman.
        mode: ``"vision"``, ``"vision_only"`` or ``"fused"``.
        fallback: ``"encoder"``, ``"hold"`` or ``"stop"``.
        kinematics: link lengths (needed by ``"fused"`` for FK(q_enc), and by ``velocity``
            ``"encoder"``).
        velocity: how ``"vision"`` carries the camera to the control time: ``"filter"`` (the point
            filter's own prediction and velocity) or ``"encoder"`` (the camera gives the position at
            its capture time t_c, the encoder kinematics the motion since:
            x(t) = x̂(t_c) + FK(q(t)) − FK(q(t_c)), and x' = J(q) q').
        joint_filter: the arm's joint-state filter, in place of the point filters (the factory is
            then not called); ``"fused"`` needs one with the bias state.
    """

    #: Whether :meth:`command` is wanted every control tick (a joint filter is driven by the torque).
    takes_input = False
    #: :meth:`predict` advances the joint filter (the tick calls it every control tick).
    predicts = True

    def __init__(
        self,
        arm: str,
        base_pose: BasePose | tuple[ArrayLike, ArrayLike],
        point_filter_factory: Callable[[], PointFilter],
        mode: str = "vision",
        *,
        fallback: str = "encoder",
        kinematics: PlanarKinematics | None = None,
        velocity: str = "filter",
        joint_filter: DynamicsKalman | None = None,
    ) -> None:
        if not isinstance(arm, str) or not arm:
            raise ConfigError(f"arm must be a non-empty name, got {arm!r}")
        self.arm = arm
        self.mode = _choice("mode", mode, MODES)
        self.fallback = _choice("fallback", fallback, FALLBACKS)
        if mode == "vision_only" and fallback == "encoder":
            raise ConfigError(
                "fallback 'encoder' needs encoders, which mode 'vision_only' has not; valid: hold, stop"
            )
        if mode == "fused" and kinematics is None and joint_filter is None:
            raise ConfigError("mode 'fused' needs the arm's kinematics (link lengths) for FK(q_enc)")
        self.velocity = _choice("velocity", velocity, ("filter", "encoder"))
        if velocity == "encoder" and (mode != "vision" or kinematics is None or joint_filter is not None):
            raise ConfigError(
                "velocity 'encoder' needs mode 'vision', the arm's kinematics and point filters"
            )
        if not callable(point_filter_factory):
            raise ConfigError(f"point_filter_factory must be callable, got {point_filter_factory!r}")
        if isinstance(base_pose, BasePose):
            self._base = base_pose
        else:
            R, p = base_pose
            self._base = BasePose(np.asarray(R, dtype=float), np.asarray(p, dtype=float))
        self._kin = kinematics
        names = [f"{arm}/elbow", f"{arm}/ee"] if mode == "vision_only" else [f"{arm}/ee"]
        self._joint = joint_filter
        if joint_filter is not None:
            if not isinstance(joint_filter, DynamicsKalman):
                raise ConfigError(f"joint_filter must be a DynamicsKalman, got {type(joint_filter).__name__}")
            if (mode == "fused") != joint_filter.bias:
                raise ConfigError("mode 'fused' needs a joint filter with the bias state, and only it")
            self.takes_input = True
            self._points = {n: (0 if n.endswith("/elbow") else 1) for n in names}
            self._filters: dict[str, PointFilter] = {f"{arm}/ee": joint_filter}
        else:
            self._filters = {n: point_filter_factory() for n in names}
        self._ee = self._filters[f"{arm}/ee"]
        self._elbow = self._filters.get(f"{arm}/elbow")
        if mode == "fused" and joint_filter is None and not isinstance(self._ee, FusedKalman):
            raise ConfigError(
                "mode 'fused' needs a point_filter_factory that builds FusedKalman, "
                f"got {type(self._ee).__name__}"
            )
        self._fk_hist: list[tuple[float, float, float]] = []  # (t, FK(q_enc)) for velocity 'encoder'
        self._t_q: float | None = None
        self._q: tuple[float, float] | None = None
        self._q_dot: tuple[float, float] = (0.0, 0.0)
        self._last: ArmState | None = None  # the last state given while tracking
        self._was_lost = False
        self._lost_events: list[LostPoint] = []

    # -- the Estimator protocol
    def predict(self, t: float) -> None:
        """The joint filter keeps its prior at the control tick ``t`` [s]; point filters have
        nothing to advance (:meth:`state` predicts each posterior to ``t``)."""
        if self._joint is not None:
            self._joint.predict(t)

    def command(self, t: float, tau: tuple[float, float]) -> None:
        """The torque ``tau`` [N m] applied from the control tick ``t`` [s] on: the joint filter's
        input (point filters ignore it)."""
        if self._joint is not None:
            self._joint.command(t, tau)

    def update(self, m: Measurement) -> None:
        """Fold in a delivered measurement of this arm (others are ignored)."""
        if isinstance(m, JointMeasurement):
            if m.arm != self.arm or m.q is None or self.mode == "vision_only":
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
            if self._joint is not None:
                self._joint.update_encoder(m.t, m.q)
            elif self.mode == "fused":
                kin = self._kin
                assert kin is not None and isinstance(self._ee, FusedKalman)
                self._ee.update_encoder(m.t, fk(kin.l1, kin.l2, float(m.q[0]), float(m.q[1])))
        elif isinstance(m, PointMeasurement):
            if self._joint is not None:
                which = self._points.get(m.point)
                if which is not None:
                    self._joint.update_point(m.t, which, None if m.p is None else self._base.to_base(m.p),
                                             m.sigma, m.sensor, m.error)
                return
            f = self._filters.get(m.point)
            if f is None:
                return
            f.update(m.t, None if m.p is None else self._base.to_base(m.p), m.sigma)

    def state(self, t: float) -> ArmState | None:
        """The arm's state at the control time ``t`` [s] (see the class docstring)."""
        for name, f in self._filters.items():
            if f.lost(t):
                return self._fallback_state(t, name, f)
        if self._was_lost:
            log.info("arm %r: tracking again at t = %.4f s", self.arm, t)
            self._was_lost = False
            self._lost_events[-1] = self._lost_events[-1]._replace(t_regained=t)
        if self._joint is not None:
            self._last = self._joint_state(self._joint, t)
            return self._last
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

    def _joint_state(self, f: DynamicsKalman, t: float) -> ArmState:
        """q, q' of the joint filter at ``t``; x = FK(q) (+ b), x' = J(q) q' in the believed base
        frame."""
        est = f.estimate(t)
        assert est is not None
        (q1, q2), (w1, w2) = est.q, est.q_dot
        m = f.model
        px, py = point(m, 1, q1, q2)
        if est.b is not None:
            px, py = px + est.b[0], py + est.b[1]
        j11, j12, j21, j22 = point_jacobian(m, 1, q1, q2)
        return ArmState(t, est.q, est.q_dot, (px, py), (j11 * w1 + j12 * w2, j21 * w1 + j22 * w2))

    @property
    def joint_filter(self) -> DynamicsKalman | None:
        """The arm's joint-state filter (None: point filters)."""
        return self._joint

    # -- what is recorded of the estimator: its state, and the joint filter's disturbance and bias
    def channels(self) -> tuple[Channel, ...]:
        """The state it gave (q, q', x, x'; x, x' NaN where left to the controller), then the joint
        filter's disturbance (and bias) estimate; none of that for point filters."""
        own = JOINT_CHANNELS + POINT_CHANNELS
        if self._joint is None:
            return own
        return own + tuple(Channel(n, sh, u) for n, sh, u in self._joint.record_channels())

    def record(self, state: ArmState, out: list[float]) -> None:
        """Append ``state`` (what :meth:`state` gave this tick) and the joint filter's newest entry."""
        out.extend(state[1])
        out.extend(state[2])
        out.extend(state[3] or _NAN2)
        out.extend(state[4] or _NAN2)
        if self._joint is not None:
            out.extend(self._joint.record_row())

    # -- what the joint filter logs: each measurement's NIS, its estimate every estimate_every ticks
    def log_channels(self) -> tuple[Channel, ...]:
        """The ``nis`` and ``estimates`` streams of the joint filter (none for point filters)."""
        if self._joint is None:
            return ()
        return (tuple(Channel(n, (), u, "nis") for n, u in NIS_CHANNELS)
                + tuple(Channel(n, sh, u, "estimates") for n, sh, u in estimate_channels(self._joint.bias)))

    def attach_log(self, buffers: Mapping[str, list[float]]) -> None:
        """The joint filter logs into ``buffers["nis"]`` and ``buffers["estimates"]``."""
        if self._joint is not None:
            self._joint.nis_log, self._joint.estimate_log = buffers["nis"], buffers["estimates"]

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
        states = [f.status(t) for f in self._filters.values()]
        for s in ("lost", "coasting"):
            if s in states:
                return s
        return "tracking"

    @property
    def counters(self) -> dict[str, Counters]:
        """Each tracked point's counters (accepted, rejected, too_late, missing), by point name."""
        return {n: f.counters for n, f in self._filters.items()}

    @property
    def lost_points(self) -> list[LostPoint]:
        """Every time a point was lost (coasted past its ``max_coast``), in order: when, and when
        tracking came back (None: it did not before the run ended)."""
        return list(self._lost_events)

    @property
    def filters(self) -> dict[str, PointFilter]:
        """The point filters, by point name (read them; feed them through :meth:`update`)."""
        return dict(self._filters)

    def _fallback_state(self, t: float, name: str, f: PointFilter) -> ArmState | None:
        acquired = f.t_last is not None
        if acquired and not self._was_lost:
            log.warning("arm %r: point %r lost at t = %.4f s (fallback %s)", self.arm, name, t, self.fallback)
            self._was_lost = True
            self._lost_events.append(LostPoint(name, t, None, self.fallback))
        if self.fallback == "encoder":
            return None if self._q is None else ArmState(t, self._q, self._q_dot)
        if not acquired:
            return None
        if self.fallback == "stop":
            raise EstimatorLost(
                f"arm {self.arm!r}: point {name!r} lost at t = {t:.4f} s "
                f"(coasted {f.coast_time(t):.4f} s > max_coast {f.max_coast:.4f} s)"
            )
        last = self._last
        if last is None or last.x is None:
            return None
        if self.mode == "vision_only" or self._q is None:
            return ArmState(t, last.q, (0.0, 0.0), last.x, (0.0, 0.0))
        return ArmState(t, self._q, self._q_dot, last.x, (0.0, 0.0))
