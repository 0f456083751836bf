"""Sliding surfaces: where the tracking error lives (joint space, eq. 3.1; task space, eq. 3.29).

A surface turns the arm's state (:class:`~visionsync.measurements.ArmState`) into the tracking
error of its space at the current control time (the desired trajectory is evaluated then, not at
the state's capture time) and maps a reference velocity/acceleration of that space to joint
space; the controller adds Λ, the synchronization terms and the torque law on top (see
:mod:`visionsync.control.controller`).

Sign convention throughout: x̃ = x − x_d and q̃ = q − q_d (ch. 3), s = q̇ − q̇_r.
"""

from __future__ import annotations

import math

from visionsync.dynamics.arm import jacobian_inverse_entries
from visionsync.measurements import ArmState
from visionsync.trajectories import Trajectory

__all__ = ["JointSurface", "TaskSurface"]

Error = tuple[float, float, float, float, float, float, float, float]


class JointSurface:
    """Joint-space surface (eqs. 3.1–3.2): error q̃ = q − q_d, reference mapped as is."""

    space = "joint"

    def __init__(self, trajectory: Trajectory) -> None:
        self.trajectory = trajectory

    def error(self, state: ArmState, now: float) -> Error:
        """(ẽ1, ẽ2, ẽ̇1, ẽ̇2, v_d1, v_d2, a_d1, a_d2) in joint space [rad, rad/s, rad/s²] at ``now``."""
        p1, p2, v1, v2, a1, a2 = self.trajectory.evaluate(now)
        q1, q2 = state.q
        w1, w2 = state.q_dot
        return q1 - p1, q2 - p2, w1 - v1, w2 - v2, v1, v2, a1, a2

    def reference(
        self, state: ArmState, vr1: float, vr2: float, ar1: float, ar2: float
    ) -> tuple[float, float, float, float]:
        """(q̇_r1, q̇_r2, q̈_r1, q̈_r2): identity in joint space."""
        return vr1, vr2, ar1, ar2

    def to_torque(self, state: ArmState, f1: float, f2: float) -> tuple[float, float]:
        """Joint torque of a joint-space generalized force: identity."""
        return f1, f2


class TaskSurface:
    """Task-space surface (eqs. 3.27–3.29, 4.8–4.9): error x̃ = x − x_d of the end effector.

    ``error`` evaluates the trigonometry of the state's joint angles once; ``reference`` and
    ``to_torque`` of the same tick reuse it (J, J⁻¹ and J̇ of eqs. 3.5–3.7, corrected). The
    end-effector position and velocity are the state's ``x``, ``x_dot`` where an estimator
    gives them (a camera), else fk(q) (eq. 3.4) and J q̇ (eq. 3.5); J, J⁻¹, J̇ always come from
    the joint angles.

    The formulas are :mod:`visionsync.dynamics.arm`'s kernels (``fk_from_trig``,
    ``ee_velocity_from_trig``, ``jacobian_inverse_from_trig``, ``jacobian_dot_from_trig``,
    ``jacobian_from_trig``) written out on the cached sines, where the code departs from calling
    them: a Python call per kernel costs the 1 kHz loop about 5 %. ``tests/test_dynamics.py`` pins
    them to the kernels bit for bit.

    Args:
        trajectory: desired end-effector path in the arm's base frame.
        l1, l2: link lengths known to the controller [m].
        min_abs_sin_q2: singularity guard of J⁻¹.
    """

    space = "task"

    def __init__(self, trajectory: Trajectory, l1: float, l2: float, min_abs_sin_q2: float) -> None:
        self.trajectory = trajectory
        self.l1, self.l2 = l1, l2
        self.min_abs_sin_q2 = min_abs_sin_q2
        self._trig = (1.0, 0.0, 1.0, 0.0, 0.0)  # c1, s1, c12, s12, s2 of the last error()

    @property
    def trig(self) -> tuple[float, float, float, float, float]:
        """cos q1, sin q1, cos q12, sin q12, sin q2 of the last :meth:`error` (the C loop packs it)."""
        return self._trig

    @trig.setter
    def trig(self, value: tuple[float, float, float, float, float]) -> None:
        self._trig = value

    def error(self, state: ArmState, now: float) -> Error:
        """(x̃1, x̃2, x̃̇1, x̃̇2, ẋ_d1, ẋ_d2, ẍ_d1, ẍ_d2) in the base frame [m, m/s, m/s²] at ``now``."""
        p1, p2, v1, v2, a1, a2 = self.trajectory.evaluate(now)
        l1, l2 = self.l1, self.l2
        q1, q2 = state.q
        q12 = q1 + q2
        c1, s1, c12, s12 = math.cos(q1), math.sin(q1), math.cos(q12), math.sin(q12)
        self._trig = (c1, s1, c12, s12, math.sin(q2))
        x, x_dot = state.x, state.x_dot
        if x is None:  # x = fk(q) (eq. 3.4)
            x1 = l1 * c1 + l2 * c12
            x2 = l1 * s1 + l2 * s12
        else:
            x1, x2 = x
        if x_dot is None:  # x_dot = J q_dot (eq. 3.5)
            w1, w2 = state.q_dot
            w12 = w1 + w2
            xd1 = -l1 * s1 * w1 - l2 * s12 * w12
            xd2 = l1 * c1 * w1 + l2 * c12 * w12
        else:
            xd1, xd2 = x_dot
        return x1 - p1, x2 - p2, xd1 - v1, xd2 - v2, v1, v2, a1, a2

    def reference(
        self, state: ArmState, vr1: float, vr2: float, ar1: float, ar2: float
    ) -> tuple[float, float, float, float]:
        """q̇_r = J⁻¹ ẋ_r (4.9), q̈_r = J⁻¹ (ẍ_r − J̇ q̇_r) (4.8)."""
        c1, s1, c12, s12, s2 = self._trig
        if not abs(s2) > self.min_abs_sin_q2:
            jacobian_inverse_entries(self.l1, self.l2, state.q[0], state.q[1], self.min_abs_sin_q2)  # raises
        l1, l2 = self.l1, self.l2
        inv = 1.0 / (l1 * l2 * s2)
        A0, A1 = l2 * c12 * inv, l2 * s12 * inv
        A2, A3 = (-l1 * c1 - l2 * c12) * inv, (-l1 * s1 - l2 * s12) * inv
        qr1 = A0 * vr1 + A1 * vr2
        qr2 = A2 * vr1 + A3 * vr2
        w1, w2 = state.q_dot
        w12 = w1 + w2
        # J_dot q_r_dot, J_dot of eq. (3.6) with l2 in place of lc2
        jd1 = -(l1 * c1 * w1 + l2 * c12 * w12) * qr1 - l2 * c12 * w12 * qr2
        jd2 = -(l1 * s1 * w1 + l2 * s12 * w12) * qr1 - l2 * s12 * w12 * qr2
        b1, b2 = ar1 - jd1, ar2 - jd2
        return qr1, qr2, A0 * b1 + A1 * b2, A2 * b1 + A3 * b2

    def to_torque(self, state: ArmState, f1: float, f2: float) -> tuple[float, float]:
        """τ = Jᵀ f for an end-effector force f [N] (J of the last ``error`` call)."""
        c1, s1, c12, s12, _ = self._trig
        l1, l2 = self.l1, self.l2
        j11, j12 = -l1 * s1 - l2 * s12, -l2 * s12
        j21, j22 = l1 * c1 + l2 * c12, l2 * c12
        return j11 * f1 + j21 * f2, j12 * f1 + j22 * f2
