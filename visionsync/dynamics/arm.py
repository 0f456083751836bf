"""Planar two-link arm: kinematics (eqs. 3.4–3.8) and rigid-body dynamics (eq. 3.9).

Angles are relative (DH): ``q1`` is link 1 from the base x axis, ``q2`` is link 2 from link 1.
Eq. (3.4) of the source writes the forward kinematics with absolute angles while (3.5)–(3.9)
use relative ones; here every formula uses relative angles (see docs/reproduction.md).

The module has three levels, and every formula of the planar kinematics is written here once:

* kernels on the sines and cosines (``fk_from_trig``, ``jacobian_from_trig`` …): pure arithmetic,
  so one formula serves plain floats (the control hot path) and NumPy arrays (a recorded run) with
  the same operations in the same order — results agree bit for bit wherever the sines agree;
  :func:`trig` (``math``) and :func:`trig_array` (NumPy) evaluate those;
* scalar kernels (``fk``, ``jacobian_entries`` …) on plain floats, where small-matrix NumPy would
  be dominated by call overhead;
* :class:`PlanarKinematics` and :class:`PlanarArm`, a NumPy API built on those kernels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.errors import ConfigError, SingularityError, TrajectoryError

__all__ = [
    "trig",
    "trig_array",
    "fk_from_trig",
    "elbow_from_trig",
    "elbow_jacobian_from_trig",
    "jacobian_from_trig",
    "ee_velocity_from_trig",
    "jacobian_dot_from_trig",
    "jacobian_inverse_from_trig",
    "ArmParams",
    "PlanarKinematics",
    "PlanarArm",
    "fk",
    "jacobian_entries",
    "jacobian_dot_entries",
    "jacobian_inverse_entries",
    "TABLE_3_1",
    "TABLE_4_1_ARM2",
    "TABLE_5_2",
]

Elbow = Literal["up", "down"]


@dataclass(frozen=True)
class ArmParams:
    """Physical parameters of a planar two-link arm, laid out as Table 3.1.

    Lengths in [m], masses in [kg], moments of inertia about the link's centre of mass and the
    joint axis in [kg m^2] (the source's unit "kg/m^2" is a typo).
    """

    l1: float
    lc1: float
    m1: float
    I1: float
    l2: float
    lc2: float
    m2: float
    I2: float

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not (
                isinstance(value, (int, float)) and math.isfinite(value) and value > 0
            ):
                raise ConfigError(f"arm parameter {f.name} must be a positive number, got {value!r}")


#: Table 3.1 (single arm of ch. 3; manipulator 1 of Table 4.1).
TABLE_3_1 = ArmParams(l1=1.0, lc1=0.5, m1=1.0, I1=0.12, l2=1.2, lc2=0.6, m2=2.0, I2=0.25)
#: Table 4.1, manipulator 2, as resolved in docs/reproduction.md: m2 = 4 kg and l2 = 1.2 m are
#: the only values consistent with the stated Θ2 = [6.31, 1.94, 2.4] and with the reachability
#: of the start point of eq. (4.18); the table's l2 = 2.4 m cannot reach it.
TABLE_4_1_ARM2 = ArmParams(l1=1.0, lc1=0.5, m1=1.0, I1=0.12, l2=1.2, lc2=0.6, m2=4.0, I2=0.50)
#: Table 5.2 (Panda-like arm, joints 2 and 4, half of the 6 kg pot lumped into link 2).
TABLE_5_2 = ArmParams(l1=0.316, lc1=0.158, m1=3.28, I1=0.014, l2=0.384, lc2=0.192, m2=6.6, I2=0.035)


# --------------------------------------------------------------------------- kernels on the sines
# Each works on floats and on NumPy arrays alike (``F`` stands for either).
F = TypeVar("F", float, NDArray[np.float64])


def trig(q1: float, q2: float) -> tuple[float, float, float, float]:
    """(sin q1, cos q1, sin q12, cos q12) with q12 = q1 + q2, by ``math``."""
    q12 = q1 + q2
    return math.sin(q1), math.cos(q1), math.sin(q12), math.cos(q12)


def trig_array(q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                                      NDArray[np.float64]]:
    """(sin q1, cos q1, sin q12, cos q12) of joint angles ``q``, shape (..., 2), by NumPy."""
    q = np.asarray(q, dtype=float)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    return np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)


def fk_from_trig(l1: float, l2: float, s1: F, c1: F, s12: F, c12: F) -> tuple[F, F]:
    """End-effector position (eq. 3.4, relative angles): x = l1 c1 + l2 c12, y = l1 s1 + l2 s12."""
    return l1 * c1 + l2 * c12, l1 * s1 + l2 * s12


def elbow_from_trig(l1: float, s1: F, c1: F) -> tuple[F, F]:
    """Elbow (joint 2) position: (l1 c1, l1 s1)."""
    return l1 * c1, l1 * s1


def elbow_jacobian_from_trig(l1: float, s1: F, c1: F) -> tuple[F, float, F, float]:
    """∂elbow/∂q as (H11, H12, H21, H22) = (−l1 s1, 0, l1 c1, 0)."""
    return -l1 * s1, 0.0, l1 * c1, 0.0


def jacobian_from_trig(l1: float, l2: float, s1: F, c1: F, s12: F, c12: F) -> tuple[F, F, F, F]:
    """J = dx/dq (eq. 3.5) as (J11, J12, J21, J22)."""
    return -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12


def ee_velocity_from_trig(
    l1: float, l2: float, s1: F, c1: F, s12: F, c12: F, w1: F, w2: F
) -> tuple[F, F]:
    """ẋ = J q̇ (eq. 3.5) as −l1 s1 q̇1 − l2 s12 q̇12, l1 c1 q̇1 + l2 c12 q̇12 (q̇12 = q̇1 + q̇2)."""
    w12 = w1 + w2
    return -l1 * s1 * w1 - l2 * s12 * w12, l1 * c1 * w1 + l2 * c12 * w12


def jacobian_dot_from_trig(
    l1: float, l2: float, s1: F, c1: F, s12: F, c12: F, w1: F, w2: F
) -> tuple[F, F, F, F]:
    """dJ/dt (eq. 3.6 with l2 in place of the source's lc2) as (J11, J12, J21, J22)."""
    w12 = w1 + w2
    return (
        -l1 * c1 * w1 - l2 * c12 * w12,
        -l2 * c12 * w12,
        -l1 * s1 * w1 - l2 * s12 * w12,
        -l2 * s12 * w12,
    )


def jacobian_inverse_from_trig(
    l1: float, l2: float, s1: F, c1: F, s12: F, c12: F, s2: F
) -> tuple[F, F, F, F]:
    """J^-1 (eq. 3.7 corrected) as (A11, A12, A21, A22), det J = l1 l2 sin q2 (eq. 3.8 corrected);
    no guard (:func:`jacobian_inverse_entries` has it)."""
    inv_det = 1.0 / (l1 * l2 * s2)
    return (
        l2 * c12 * inv_det,
        l2 * s12 * inv_det,
        (-l1 * c1 - l2 * c12) * inv_det,
        (-l1 * s1 - l2 * s12) * inv_det,
    )


# --------------------------------------------------------------------------- scalar kernels
def fk(l1: float, l2: float, q1: float, q2: float) -> tuple[float, float]:
    """End-effector position (eq. 3.4, relative angles): x = l1 c1 + l2 c12, y = l1 s1 + l2 s12."""
    return fk_from_trig(l1, l2, *trig(q1, q2))


def jacobian_entries(l1: float, l2: float, q1: float, q2: float) -> tuple[float, float, float, float]:
    """J = dx/dq (eq. 3.5) as (J11, J12, J21, J22)."""
    return jacobian_from_trig(l1, l2, *trig(q1, q2))


def jacobian_dot_entries(
    l1: float, l2: float, q1: float, q2: float, dq1: float, dq2: float
) -> tuple[float, float, float, float]:
    """dJ/dt (eq. 3.6 with l2 in place of the source's lc2) as (J11, J12, J21, J22)."""
    return jacobian_dot_from_trig(l1, l2, *trig(q1, q2), dq1, dq2)


def jacobian_inverse_entries(
    l1: float, l2: float, q1: float, q2: float, min_abs_sin_q2: float = 0.0
) -> tuple[float, float, float, float]:
    """J^-1 (eq. 3.7 corrected) as (A11, A12, A21, A22); det J = l1 l2 sin q2 (eq. 3.8 corrected).

    Raises:
        SingularityError: if |sin q2| <= ``min_abs_sin_q2`` (singular at q2 = k*pi).
    """
    s2 = math.sin(q2)
    if not abs(s2) > min_abs_sin_q2:
        raise SingularityError(
            f"Jacobian is singular: |sin q2| = {abs(s2):.3g} <= {min_abs_sin_q2:.3g} "
            f"at q = ({q1:.4f}, {q2:.4f}) rad"
        )
    return jacobian_inverse_from_trig(l1, l2, *trig(q1, q2), s2)


# --------------------------------------------------------------------------- NumPy API
def _vec2(v: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=float)
    if a.shape != (2,):
        raise ValueError(f"{name} must have shape (2,), got {a.shape}")
    return a


@dataclass(frozen=True)
class PlanarKinematics:
    """What a controller knows of its arm: the two link lengths [m]."""

    l1: float
    l2: float

    def fk(self, q: ArrayLike) -> NDArray[np.float64]:
        """End-effector position in the base frame, shape (2,), [m] (eq. 3.4)."""
        q = _vec2(q, "q")
        return np.array(fk(self.l1, self.l2, q[0], q[1]))

    def elbow(self, q: ArrayLike) -> NDArray[np.float64]:
        """Elbow (joint 2) position in the base frame, shape (2,), [m]."""
        q = _vec2(q, "q")
        return np.array(elbow_from_trig(self.l1, math.sin(q[0]), math.cos(q[0])))

    def fk_array(self, q: ArrayLike) -> NDArray[np.float64]:
        """End-effector positions of joint angles ``q``, shape (..., 2) -> (..., 2), [m] (eq. 3.4)."""
        return np.stack(fk_from_trig(self.l1, self.l2, *trig_array(q)), axis=-1)

    def ee_velocity_array(self, q: ArrayLike, q_dot: ArrayLike) -> NDArray[np.float64]:
        """ẋ = J(q) q̇ for ``q``, ``q_dot`` of shape (..., 2) -> (..., 2), [m/s] (eq. 3.5)."""
        w = np.asarray(q_dot, dtype=float)
        v = ee_velocity_from_trig(self.l1, self.l2, *trig_array(q), w[..., 0], w[..., 1])
        return np.stack(v, axis=-1)

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """J = dx/dq, shape (2, 2), [m/rad] (eq. 3.5)."""
        q = _vec2(q, "q")
        return np.array(jacobian_entries(self.l1, self.l2, q[0], q[1])).reshape(2, 2)

    def jacobian_dot(self, q: ArrayLike, q_dot: ArrayLike) -> NDArray[np.float64]:
        """dJ/dt, shape (2, 2), [m/(rad s)] (eq. 3.6, corrected)."""
        q, q_dot = _vec2(q, "q"), _vec2(q_dot, "q_dot")
        return np.array(jacobian_dot_entries(self.l1, self.l2, q[0], q[1], q_dot[0], q_dot[1])).reshape(2, 2)

    def jacobian_inv(self, q: ArrayLike, min_abs_sin_q2: float = 0.0) -> NDArray[np.float64]:
        """J^-1, shape (2, 2) (eq. 3.7, corrected); raises SingularityError near q2 = k*pi."""
        q = _vec2(q, "q")
        entries = jacobian_inverse_entries(self.l1, self.l2, q[0], q[1], min_abs_sin_q2)
        return np.array(entries).reshape(2, 2)

    def det_jacobian(self, q: ArrayLike) -> float:
        """det J = l1 l2 sin q2 [m^2] (eq. 3.8, corrected)."""
        return self.l1 * self.l2 * math.sin(_vec2(q, "q")[1])

    def elbow_sign(self, x: ArrayLike, elbow: Elbow) -> float:
        """Sign of q2 that puts the elbow above ("up") or below ("down") the base-to-EE line.

        "Above" means on the side of larger base-frame y; for a target straight above or below the
        base (no side is higher) "up" means q2 < 0, the branch continuous with targets to the right.
        """
        if elbow not in ("up", "down"):
            raise ConfigError(f"elbow must be 'up' or 'down', got {elbow!r}")
        x = _vec2(x, "x")
        # The elbow lies on the clockwise side of the base->EE line when q2 > 0.
        # That side is the higher one when the target has x > 0.
        clockwise_is_up = x[0] < 0.0
        up_sign = 1.0 if clockwise_is_up else -1.0
        return up_sign if elbow == "up" else -up_sign

    def ik(self, x: ArrayLike, sign_q2: float) -> NDArray[np.float64]:
        """Inverse kinematics on the branch with sign(q2) = ``sign_q2``; shape (2,), [rad].

        Raises:
            TrajectoryError: if ``x`` is outside the annulus |l1 - l2| <= |x| <= l1 + l2.
        """
        x = _vec2(x, "x")
        r2 = float(x @ x)
        c2 = (r2 - self.l1**2 - self.l2**2) / (2.0 * self.l1 * self.l2)
        if not -1.0 <= c2 <= 1.0:
            raise TrajectoryError(
                f"point ({x[0]:.4f}, {x[1]:.4f}) m is out of reach (|x| = {math.sqrt(r2):.4f} m, "
                f"reach {abs(self.l1 - self.l2):.4f}..{self.l1 + self.l2:.4f} m)"
            )
        q2 = math.copysign(math.acos(c2), sign_q2)
        q1 = math.atan2(x[1], x[0]) - math.atan2(self.l2 * math.sin(q2), self.l1 + self.l2 * math.cos(q2))
        return np.array([q1, q2])


class PlanarArm:
    """Rigid-body model of a planar two-link arm: D(q), C(q, q_dot), g(q) of eq. (2.17)/(3.9).

    Args:
        params: physical parameters.
        gravity: gravity vector in the arm's base frame, shape (2,), [m/s^2]: (0, 0) for an arm
            in the horizontal plane, (0, -9.81) for a vertical plane with base y up.
    """

    def __init__(self, params: ArmParams, gravity: ArrayLike = (0.0, 0.0)) -> None:
        self.params = params
        self.gravity = _vec2(gravity, "gravity").copy()
        self.kinematics = PlanarKinematics(params.l1, params.l2)

    def mass_matrix(self, q: ArrayLike) -> NDArray[np.float64]:
        """D(q), shape (2, 2), [kg m^2] (eq. 3.9)."""
        p = self.params
        c2 = math.cos(_vec2(q, "q")[1])
        d22 = p.m2 * p.lc2**2 + p.I2
        d12 = p.m2 * (p.lc2**2 + p.l1 * p.lc2 * c2) + p.I2
        d11 = p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2 + 2 * p.l1 * p.lc2 * c2) + p.I1 + p.I2
        return np.array([[d11, d12], [d12, d22]])

    def mass_matrix_dot(self, q: ArrayLike, q_dot: ArrayLike) -> NDArray[np.float64]:
        """dD/dt, shape (2, 2), [kg m^2/s]."""
        p = self.params
        q, q_dot = _vec2(q, "q"), _vec2(q_dot, "q_dot")
        h = -p.m2 * p.l1 * p.lc2 * math.sin(q[1]) * q_dot[1]
        return np.array([[2 * h, h], [h, 0.0]])

    def coriolis(self, q: ArrayLike, q_dot: ArrayLike) -> NDArray[np.float64]:
        """C(q, q_dot) from Christoffel symbols (eq. 2.14/3.9), shape (2, 2), [kg m^2/s].

        With this choice D_dot - 2C is skew-symmetric (Remark 1).
        """
        p = self.params
        q, q_dot = _vec2(q, "q"), _vec2(q_dot, "q_dot")
        h = p.m2 * p.l1 * p.lc2 * math.sin(q[1])
        return np.array([[-h * q_dot[1], -h * (q_dot[0] + q_dot[1])], [h * q_dot[0], 0.0]])

    def gravity_torque(self, q: ArrayLike) -> NDArray[np.float64]:
        """g(q) = dP/dq, shape (2,), [N m] for the in-plane gravity vector of the base frame."""
        p = self.params
        q = _vec2(q, "q")
        gx, gy = self.gravity
        a1 = gx * math.sin(q[0]) - gy * math.cos(q[0])
        a12 = gx * math.sin(q[0] + q[1]) - gy * math.cos(q[0] + q[1])
        t5 = p.m2 * p.lc2 * a12
        return np.array([(p.m1 * p.lc1 + p.m2 * p.l1) * a1 + t5, t5])

    def forward_dynamics(self, q: ArrayLike, q_dot: ArrayLike, tau: ArrayLike) -> NDArray[np.float64]:
        """q_ddot = D^-1 (tau - C q_dot - g), shape (2,), [rad/s^2]."""
        rhs = _vec2(tau, "tau") - self.coriolis(q, q_dot) @ _vec2(q_dot, "q_dot") - self.gravity_torque(q)
        return np.asarray(np.linalg.solve(self.mass_matrix(q), rhs), dtype=np.float64)
