"""Desired trajectories with analytic derivatives (eqs. 3.25, 3.30–3.32, 5.1–5.3).

Every trajectory maps time [s] to a planar signal and its first two derivatives. ``evaluate``
returns six plain floats ``(p1, p2, v1, v2, a1, a2)`` for the control hot path; ``sample``
returns arrays for checks and plots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from visionsync.dynamics.arm import Elbow, PlanarKinematics
from visionsync.errors import ConfigError, TrajectoryError

__all__ = [
    "Trajectory",
    "Sinusoid",
    "Cubic",
    "GraspPoint",
    "check_task_trajectory",
    "joint_trajectory_of",
]

Six = tuple[float, float, float, float, float, float]


class Trajectory(Protocol):
    """A planar desired signal with analytic first and second derivatives."""

    def evaluate(self, t: float) -> Six:
        """(p1, p2, v1, v2, a1, a2) at time ``t``."""
        ...


def sample(traj: Trajectory, t: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    """Positions, velocities and accelerations at times ``t``, each shape (N, 2).

    Uses the trajectory's vectorized ``sample`` when it has one (the built-in ones do; a test
    checks it against ``evaluate``), else evaluates point by point.
    """
    ts = np.atleast_1d(np.asarray(t, dtype=float))
    vectorized = getattr(traj, "sample", None)
    if vectorized is not None:
        return vectorized(ts)  # duck-typed: any trajectory object with a sample() method
    rows = np.array([traj.evaluate(float(ti)) for ti in ts]).reshape(-1, 6)
    return rows[:, 0:2], rows[:, 2:4], rows[:, 4:6]


@dataclass(frozen=True)
class Sinusoid:
    """p(t) = offset + amplitude * sin(omega t + phase) per axis (eq. 3.25: 30°, 45°, omega = pi).

    Attributes:
        amplitude: shape (2,), in the signal's unit ([rad] in joint space).
        omega: angular frequency [rad/s].
        phase: [rad].
        offset: shape (2,).
    """

    amplitude: tuple[float, float]
    omega: float
    phase: float = 0.0
    offset: tuple[float, float] = (0.0, 0.0)

    def evaluate(self, t: float) -> Six:
        w = self.omega
        s, c = math.sin(w * t + self.phase), math.cos(w * t + self.phase)
        (a1, a2), (o1, o2) = self.amplitude, self.offset
        return (o1 + a1 * s, o2 + a2 * s, a1 * w * c, a2 * w * c, -a1 * w * w * s, -a2 * w * w * s)

    def sample(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Vectorized :meth:`evaluate`: (p, v, a), each shape (N, 2)."""
        w = self.omega
        s = np.sin(w * t + self.phase)[:, None]
        c = np.cos(w * t + self.phase)[:, None]
        amp, off = np.asarray(self.amplitude), np.asarray(self.offset)
        return off + amp * s, amp * w * c, -amp * w * w * s


@dataclass(frozen=True)
class Cubic:
    """Cubic rest-to-rest move (eqs. 3.30–3.32 as corrected), held at ``end`` after ``t_f``.

    p(t) = A t³ + B t² + p(0) with A = -2Δ/t_f³, B = 3Δ/t_f², Δ = end - start: zero velocity at
    both ends (a cubic cannot also have zero end accelerations, as the source claims). The source
    writes the constant term as ``C t``; it is the start point ``p(0)``.
    """

    start: tuple[float, float]
    end: tuple[float, float]
    t_f: float

    def __post_init__(self) -> None:
        if not self.t_f > 0:
            raise ConfigError(f"cubic trajectory duration t_f must be > 0, got {self.t_f}")

    def coefficients(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(A, B, p0) of eq. (3.30)–(3.32), each shape (2,)."""
        d = np.subtract(self.end, self.start)
        return -2 * d / self.t_f**3, 3 * d / self.t_f**2, np.asarray(self.start, dtype=float)

    def evaluate(self, t: float) -> Six:
        s1, s2 = self.start
        if t >= self.t_f:
            return self.end[0], self.end[1], 0.0, 0.0, 0.0, 0.0
        d1, d2 = self.end[0] - s1, self.end[1] - s2
        T = self.t_f
        if t < 0.0:
            return s1, s2, 0.0, 0.0, 0.0, 0.0
        tau = t / T
        h = tau * tau * (3.0 - 2.0 * tau)
        hd = 6.0 * tau * (1.0 - tau) / T
        hdd = (6.0 - 12.0 * tau) / (T * T)
        return s1 + d1 * h, s2 + d2 * h, d1 * hd, d2 * hd, d1 * hdd, d2 * hdd

    def sample(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Vectorized :meth:`evaluate`: (p, v, a), each shape (N, 2)."""
        T = self.t_f
        tau = np.clip(t / T, 0.0, 1.0)[:, None]
        moving = ((t >= 0.0) & (t < T))[:, None]
        d = np.subtract(self.end, self.start)
        p = np.asarray(self.start, dtype=float) + d * tau * tau * (3.0 - 2.0 * tau)
        v = np.where(moving, d * 6.0 * tau * (1.0 - tau) / T, 0.0)
        a = np.where(moving, d * (6.0 - 12.0 * tau) / (T * T), 0.0)
        return p, v, a


@dataclass(frozen=True)
class GraspPoint:
    """An arm's end-effector path in its base frame from an object path (eqs. 5.1–5.3).

    The object translates along ``object_path`` (task frame O_0) without rotating; the arm holds
    it at ``grasp`` (offset from the object centre, [m]); its base O_i sits at ``base`` with
    ``heading`` [rad] in the task frame.
    """

    object_path: Trajectory
    grasp: tuple[float, float]
    base: tuple[float, float]
    heading: float = 0.0
    _c: float = field(init=False, repr=False, compare=False)
    _s: float = field(init=False, repr=False, compare=False)
    _dx: float = field(init=False, repr=False, compare=False)
    _dy: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Constants of the hot path: the base-frame offset and the rotation task -> base.
        object.__setattr__(self, "_c", math.cos(self.heading))
        object.__setattr__(self, "_s", math.sin(self.heading))
        object.__setattr__(self, "_dx", self.grasp[0] - self.base[0])
        object.__setattr__(self, "_dy", self.grasp[1] - self.base[1])

    @property
    def frame(self) -> tuple[float, float, float, float]:
        """(grasp − base offset dx, dy [m], cos, sin of the heading) (the C loop packs it)."""
        return self._dx, self._dy, self._c, self._s

    def evaluate(self, t: float) -> Six:
        p1, p2, v1, v2, a1, a2 = self.object_path.evaluate(t)
        dx, dy = p1 + self._dx, p2 + self._dy
        if self.heading == 0.0:
            return dx, dy, v1, v2, a1, a2
        c, s = self._c, self._s
        return (
            c * dx + s * dy,
            -s * dx + c * dy,
            c * v1 + s * v2,
            -s * v1 + c * v2,
            c * a1 + s * a2,
            -s * a1 + c * a2,
        )

    def sample(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Vectorized :meth:`evaluate`: (p, v, a), each shape (N, 2)."""
        p, v, a = sample(self.object_path, t)
        R = np.array([[self._c, self._s], [-self._s, self._c]])
        return (p + [self._dx, self._dy]) @ R.T, v @ R.T, a @ R.T


def check_task_trajectory(
    traj: Trajectory,
    kinematics: PlanarKinematics,
    *,
    arm: str,
    elbow: Elbow,
    duration: float,
    min_abs_sin_q2: float,
    n_samples: int = 2001,
) -> float:
    """Check that a task-space path is reachable and clear of singularities at every instant.

    The measure is g(t) = sin² q2 = 1 − c(t)², with c = cos q2 = (|x|² − l1² − l2²) / (2 l1 l2)
    by the law of cosines; g < 0 means out of reach, and the margin requires g ≥ m². g is
    sampled at ``n_samples`` instants, and every stretch where it may dip between two samples is
    refined by a bounded scalar minimisation: around each sampled local minimum, and in every
    interval where the analytic rate ġ = −2 c ċ, ċ = x·ẋ / (l1 l2), turns from falling to rising
    (a minimum inside the interval even when neither sample shows it). A periodic path whose
    closest approach falls between two samples is caught; only a path that passes a singularity
    and turns back more than once between two samples could slip through, which needs a
    frequency near the sampling rate (raise ``n_samples`` for such paths).

    The elbow branch is chosen at t = 0 from ``elbow`` and kept (q2 cannot change sign without
    passing a singularity). Returns the sign of q2 on that branch.

    Raises:
        TrajectoryError: naming the arm, the earliest offending time found and the configuration.
    """
    times = np.linspace(0.0, duration, n_samples)
    x, v, _ = sample(traj, times)
    sign = kinematics.elbow_sign(x[0], elbow)
    l1, l2 = kinematics.l1, kinematics.l2
    margin2 = min_abs_sin_q2 * min_abs_sin_q2

    def measure(t: float) -> float:
        p = traj.evaluate(t)
        c = (p[0] * p[0] + p[1] * p[1] - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        return 1.0 - c * c

    c = (np.einsum("ij,ij->i", x, x) - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    g = 1.0 - c * c
    g_dot = -2.0 * c * np.einsum("ij,ij->i", x, v) / (l1 * l2)
    bad = np.flatnonzero(g < margin2)
    first = times[bad[0]] if bad.size else math.inf
    for lo, hi in _dips(times, g, g_dot):
        if times[lo] >= first:
            break
        res = minimize_scalar(measure, bounds=(times[lo], times[hi]), method="bounded",
                              options={"xatol": 1e-9 * max(duration, 1.0)})
        t_min = float(res.x)
        if measure(t_min) < margin2 and t_min < first:
            first = t_min
    if math.isfinite(first):
        _raise_at(traj, kinematics, float(first), sign, arm, min_abs_sin_q2)
    return sign


def _dips(times: NDArray[np.float64], g: NDArray[np.float64], g_dot: NDArray[np.float64]
          ) -> list[tuple[int, int]]:
    """Sample index brackets, in time order, that may hold a minimum of g between samples."""
    n = g.size
    if n < 2:
        return []
    out: set[tuple[int, int]] = set()
    # Sampled local minima (an endpoint counts when g rises away from it), bracketed by their
    # neighbours; a flat stretch holds no minimum the samples miss.
    left = np.r_[True, g[1:-1] <= g[:-2], True] if n > 2 else np.array([True, True])
    right = np.r_[g[:-1] <= g[1:], True]
    flat = np.r_[False, (g[1:-1] == g[:-2]) & (g[1:-1] == g[2:]), False] if n > 2 else np.zeros(n, bool)
    for i in np.flatnonzero(left & right & ~flat):
        out.add((max(int(i) - 1, 0), min(int(i) + 1, n - 1)))
    # Intervals where the analytic rate turns from falling to rising.
    for i in np.flatnonzero((g_dot[:-1] < 0.0) & (g_dot[1:] > 0.0)):
        out.add((int(i), int(i) + 1))
    return sorted(out)


def _raise_at(traj: Trajectory, kinematics: PlanarKinematics, t: float, sign: float, arm: str,
              min_abs_sin_q2: float) -> None:
    p = traj.evaluate(t)
    xi = np.array(p[:2])
    try:
        q = kinematics.ik(xi, sign)
    except TrajectoryError as exc:
        raise TrajectoryError(f"arm {arm!r} at t = {t:.3f} s: {exc}") from None
    raise TrajectoryError(
        f"arm {arm!r} at t = {t:.3f} s: x_d = ({xi[0]:.4f}, {xi[1]:.4f}) m needs "
        f"q = ({math.degrees(q[0]):.2f}, {math.degrees(q[1]):.2f}) deg, "
        f"|sin q2| = {abs(math.sin(q[1])):.4f} < singularity margin {min_abs_sin_q2}"
    )


def joint_trajectory_of(
    traj: Trajectory, kinematics: PlanarKinematics, sign_q2: float, times: ArrayLike
) -> NDArray[np.float64]:
    """Desired joint angles of a task-space path by inverse kinematics, shape (N, 2), [rad]."""
    x, _, _ = sample(traj, times)
    q = np.array([kinematics.ik(xi, sign_q2) for xi in x])
    q[:, 0] = np.unwrap(q[:, 0])
    return q
