"""Sliding surfaces: where the tracking error lives (joint space, eq. 3.1; task space, eq. 3.29).

A surface turns an observation into the tracking error of its space and maps a reference
velocity/acceleration of that space to joint space; the controller adds Λ, the synchronization
terms and the torque law on top (see :mod:`visionsync.control.controller`).

Sign convention throughout: x̃ = x − x_d and q̃ = q − q_d (ch. 3), s = q̇ − q̇_r.
"""

from __future__ import annotations

import math

from visionsync.dynamics.arm import (
    fk,
    jacobian_dot_entries,
    jacobian_entries,
    jacobian_inverse_entries,
)
from visionsync.messages import Observation
from visionsync.trajectories import Trajectory

__all__ = ["JointSurface", "TaskSurface"]

Error = tuple[float, float, float, float, float, float, float, float]


class JointSurface:
    """Joint-space surface (eqs. 3.1–3.2): error q̃ = q − q_d, reference mapped as is."""

    space = "joint"

    def __init__(self, trajectory: Trajectory) -> None:
        self.trajectory = trajectory

    def error(self, obs: Observation) -> Error:
        """(ẽ1, ẽ2, ẽ̇1, ẽ̇2, v_d1, v_d2, a_d1, a_d2) in joint space [rad, rad/s, rad/s²]."""
        p1, p2, v1, v2, a1, a2 = self.trajectory.evaluate(obs.t)
        return obs.q1 - p1, obs.q2 - p2, obs.q1_dot - v1, obs.q2_dot - v2, v1, v2, a1, a2

    def reference(
        self, obs: Observation, vr1: float, vr2: float, ar1: float, ar2: float
    ) -> tuple[float, float, float, float]:
        """(q̇_r1, q̇_r2, q̈_r1, q̈_r2): identity in joint space."""
        return vr1, vr2, ar1, ar2

    def to_torque(self, obs: Observation, f1: float, f2: float) -> tuple[float, float]:
        """Joint torque of a joint-space generalized force: identity."""
        return f1, f2


class TaskSurface:
    """Task-space surface (eqs. 3.27–3.29, 4.8–4.9): error x̃ = x − x_d of the end effector.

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
        self._J: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def error(self, obs: Observation) -> Error:
        """(x̃1, x̃2, x̃̇1, x̃̇2, ẋ_d1, ẋ_d2, ẍ_d1, ẍ_d2) in the base frame [m, m/s, m/s²]."""
        p1, p2, v1, v2, a1, a2 = self.trajectory.evaluate(obs.t)
        x1, x2 = fk(self.l1, self.l2, obs.q1, obs.q2)
        J = self._J = jacobian_entries(self.l1, self.l2, obs.q1, obs.q2)
        xd1 = J[0] * obs.q1_dot + J[1] * obs.q2_dot
        xd2 = J[2] * obs.q1_dot + J[3] * obs.q2_dot
        return x1 - p1, x2 - p2, xd1 - v1, xd2 - v2, v1, v2, a1, a2

    def reference(
        self, obs: Observation, vr1: float, vr2: float, ar1: float, ar2: float
    ) -> tuple[float, float, float, float]:
        """q̇_r = J⁻¹ ẋ_r (4.9), q̈_r = J⁻¹ (ẍ_r − J̇ q̇_r) (4.8)."""
        A = jacobian_inverse_entries(self.l1, self.l2, obs.q1, obs.q2, self.min_abs_sin_q2)
        qr1 = A[0] * vr1 + A[1] * vr2
        qr2 = A[2] * vr1 + A[3] * vr2
        Jd = jacobian_dot_entries(self.l1, self.l2, obs.q1, obs.q2, obs.q1_dot, obs.q2_dot)
        b1 = ar1 - (Jd[0] * qr1 + Jd[1] * qr2)
        b2 = ar2 - (Jd[2] * qr1 + Jd[3] * qr2)
        return qr1, qr2, A[0] * b1 + A[1] * b2, A[2] * b1 + A[3] * b2

    def to_torque(self, obs: Observation, f1: float, f2: float) -> tuple[float, float]:
        """τ = Jᵀ f for an end-effector force f [N] (J of the last ``error`` call)."""
        J = self._J
        return J[0] * f1 + J[2] * f2, J[1] * f1 + J[3] * f2


def rotation(heading: float) -> tuple[float, float]:
    """(cos, sin) of a base heading [rad]."""
    return math.cos(heading), math.sin(heading)
