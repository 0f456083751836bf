"""Adaptation laws for the parameter estimate Θ̂ (eqs. 3.24, 4.6 with the sign corrected).

With s = q̇ − q̇_r and Θ̃ = Θ̂ − Θ, the Lyapunov analysis of (3.20)–(3.23) needs
Θ̂̇ = −Γ Yᵀ s. The laws are integrated at the control rate (forward Euler), as a digital
controller does.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visionsync.errors import ConfigError

__all__ = ["FixedParameters", "GradientAdaptation"]


class FixedParameters:
    """No adaptation: Θ̂ stays at its initial value (a computed-torque style controller)."""

    def __init__(self, theta: ArrayLike) -> None:
        self.theta_hat = [float(v) for v in np.asarray(theta, dtype=float)]

    def update(self, y1: tuple[float, ...], y2: tuple[float, ...], s1: float, s2: float, dt: float) -> None:
        """Nothing to do."""


class GradientAdaptation:
    """Gradient law Θ̂̇ = −Γ Yᵀ s, optionally with a dead zone and a box projection.

    Args:
        gamma: adaptation gain Γ, a diagonal (shape (p,)) or a symmetric positive definite
            matrix (shape (p, p)).
        theta_hat0: initial estimate, shape (p,).
        dead_zone: no adaptation while ‖s‖ <= dead_zone [rad/s] (robustness to measurement noise).
        lower, upper: projection bounds on Θ̂, shape (p,), or None; need a diagonal Γ.
    """

    def __init__(
        self,
        gamma: ArrayLike,
        theta_hat0: ArrayLike,
        dead_zone: float = 0.0,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
    ) -> None:
        theta0 = np.asarray(theta_hat0, dtype=float)
        p = theta0.size
        g = np.asarray(gamma, dtype=float)
        if g.shape == (p,):
            g = np.diag(g)
        if g.shape != (p, p):
            raise ConfigError(
                f"gamma must have {p} entries or be {p}x{p} for this model, got shape {g.shape}"
            )
        if not np.allclose(g, g.T) or not np.linalg.eigvalsh(g).min() > 0:
            raise ConfigError(f"gamma must be symmetric positive definite, got {g.tolist()}")
        if not dead_zone >= 0:
            raise ConfigError(f"dead_zone must be >= 0, got {dead_zone}")
        self.gamma: NDArray[np.float64] = g
        self._diag = bool(np.all(g == np.diag(np.diag(g))))
        self._g_diag = [float(v) for v in np.diag(g)]
        self._g_rows = [[float(v) for v in row] for row in g]
        self.theta_hat = [float(v) for v in theta0]
        self.dead_zone2 = float(dead_zone) ** 2
        self.lower = None if lower is None else [float(v) for v in np.asarray(lower, dtype=float)]
        self.upper = None if upper is None else [float(v) for v in np.asarray(upper, dtype=float)]
        for name, b in (("theta_min", self.lower), ("theta_max", self.upper)):
            if b is not None and len(b) != p:
                raise ConfigError(f"{name} must have {p} entries, got {len(b)}")
        if (self.lower is not None or self.upper is not None) and not self._diag:
            raise ConfigError("projection bounds need a diagonal gamma")
        if self.lower is not None and self.upper is not None:
            if any(lo > hi for lo, hi in zip(self.lower, self.upper)):
                raise ConfigError("theta_min must be <= theta_max entry by entry")
        self._diag3 = self._diag and p == 3 and self.lower is None and self.upper is None

    @property
    def gain_form(self) -> tuple[bool, bool, list[float], list[list[float]]]:
        """(the thesis's diagonal 3-parameter case unrolled, Γ diagonal, its diagonal, its rows)
        (the C loop packs it)."""
        return self._diag3, self._diag, self._g_diag, self._g_rows

    def update(self, y1: tuple[float, ...], y2: tuple[float, ...], s1: float, s2: float, dt: float) -> None:
        """One Euler step of Θ̂ with rows ``y1``, ``y2`` of Y and the surface s."""
        if s1 * s1 + s2 * s2 <= self.dead_zone2:
            return
        th = self.theta_hat
        if self._diag3:  # the thesis's case, unrolled (hot path)
            g0, g1, g2 = self._g_diag
            th[0] -= dt * g0 * (y1[0] * s1 + y2[0] * s2)
            th[1] -= dt * g1 * (y1[1] * s1 + y2[1] * s2)
            th[2] -= dt * g2 * (y1[2] * s1 + y2[2] * s2)
            return
        grad = [a * s1 + b * s2 for a, b in zip(y1, y2)]  # Yᵀ s
        if self._diag:
            for j, gj in enumerate(self._g_diag):
                th[j] -= dt * gj * grad[j]
        else:
            for j, row in enumerate(self._g_rows):
                th[j] -= dt * sum(r * gk for r, gk in zip(row, grad))
        if self.lower is not None:
            for j, lo in enumerate(self.lower):
                if th[j] < lo:
                    th[j] = lo
        if self.upper is not None:
            for j, hi in enumerate(self.upper):
                if th[j] > hi:
                    th[j] = hi
