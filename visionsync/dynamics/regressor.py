"""Linear parameterisation of the planar arm (Remark 3, eqs. 3.3, 3.10–3.13).

``Y(q, q_dot, q_r_dot, q_r_ddot) @ theta == D(q) q_r_ddot + C(q, q_dot) q_r_dot + g(q)``.

Two models share the layout of Θ:

* ``planar3`` — the source's three parameters (eq. 3.10), no gravity (horizontal plane)::

      Θ1 = I1 + m1 lc1² + I2 + m2 lc2² + m2 l1²   [kg m²]
      Θ2 = I2 + m2 lc2²                          [kg m²]
      Θ3 = m2 l1 lc2                             [kg m²]

* ``planar5`` — gravity-extended (vertical plane): adds the first mass moments::

      Θ4 = m1 lc1 + m2 l1                        [kg m]
      Θ5 = m2 lc2                                [kg m]

  with g(q) = [Θ4 a1 + Θ5 a12, Θ5 a12], a1 = gx sin q1 − gy cos q1, a12 likewise with q1 + q2,
  for the gravity vector (gx, gy) [m/s²] in the base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.dynamics.arm import ArmParams
from visionsync.errors import ConfigError

__all__ = ["RegressorModel", "PLANAR3", "PLANAR5", "regressor_model", "MODEL_NAMES"]

ModelName = Literal["planar3", "planar5"]
MODEL_NAMES: tuple[str, ...] = ("planar3", "planar5")


@dataclass(frozen=True)
class RegressorModel:
    """A parameterisation Y(·) Θ of the planar arm dynamics.

    Attributes:
        name: ``"planar3"`` or ``"planar5"``.
        n_params: length of Θ.
        gravity: in-plane gravity vector of the base frame, shape (2,), [m/s²] (planar5 only).
    """

    name: str
    n_params: int
    gravity: tuple[float, float] = (0.0, 0.0)

    def theta(self, p: ArmParams) -> NDArray[np.float64]:
        """True parameter vector Θ(params), shape (n_params,) (eq. 3.10, extended)."""
        base = [
            p.I1 + p.m1 * p.lc1**2 + p.I2 + p.m2 * p.lc2**2 + p.m2 * p.l1**2,
            p.I2 + p.m2 * p.lc2**2,
            p.m2 * p.l1 * p.lc2,
        ]
        if self.n_params == 5:
            base += [p.m1 * p.lc1 + p.m2 * p.l1, p.m2 * p.lc2]
        return np.array(base)

    def rows(
        self,
        q1: float,
        q2: float,
        dq1: float,
        dq2: float,
        vr1: float,
        vr2: float,
        ar1: float,
        ar2: float,
    ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Scalar kernel of Y: the two rows as tuples (hot path; eq. 3.13 extended)."""
        s2, c2 = math.sin(q2), math.cos(q2)
        y13 = (2.0 * ar1 + ar2) * c2 - s2 * (dq2 * vr1 + (dq1 + dq2) * vr2)
        y23 = ar1 * c2 + s2 * dq1 * vr1
        if self.n_params == 3:
            return (ar1, ar2, y13), (0.0, ar1 + ar2, y23)
        gx, gy = self.gravity
        a1 = gx * math.sin(q1) - gy * math.cos(q1)
        a12 = gx * math.sin(q1 + q2) - gy * math.cos(q1 + q2)
        return (ar1, ar2, y13, a1, a12), (0.0, ar1 + ar2, y23, 0.0, a12)

    def Y(
        self, q: ArrayLike, q_dot: ArrayLike, q_r_dot: ArrayLike, q_r_ddot: ArrayLike
    ) -> NDArray[np.float64]:
        """Regressor Y(q, q_dot, q_r_dot, q_r_ddot), shape (2, n_params)."""
        q, qd, vr, ar = (np.asarray(v, dtype=float) for v in (q, q_dot, q_r_dot, q_r_ddot))
        r1, r2 = self.rows(q[0], q[1], qd[0], qd[1], vr[0], vr[1], ar[0], ar[1])
        return np.array([r1, r2])


PLANAR3 = RegressorModel("planar3", 3)


def PLANAR5(gravity: ArrayLike = (0.0, -9.81)) -> RegressorModel:  # noqa: N802 - model constructor
    """Gravity-extended model for the in-plane gravity vector ``gravity`` [m/s²]."""
    g = np.asarray(gravity, dtype=float)
    return RegressorModel("planar5", 5, (float(g[0]), float(g[1])))


def regressor_model(name: str, gravity: ArrayLike = (0.0, 0.0)) -> RegressorModel:
    """Model by name; ``gravity`` is used by ``planar5`` only."""
    if name == "planar3":
        return PLANAR3
    if name == "planar5":
        return PLANAR5(gravity)
    raise ConfigError(f"unknown regressor model {name!r}; valid: {', '.join(MODEL_NAMES)}")
