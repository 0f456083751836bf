"""Robust terms added to the torque (eq. 3.17 and the boundary layer of sec. 5.1).

Each returns the joint torque to add for a surface value s = q̇ − q̇_r:

* :class:`NoRobust` — nothing (eq. 3.22 relies on K_d s alone);
* :class:`SignRobust` — −k ⊙ sgn(s) (eq. 3.17), which chatters in a digital loop;
* :class:`SaturationRobust` — −k ⊙ sat(s / Φ), the boundary layer of thickness Φ [7].
"""

from __future__ import annotations

import math

from visionsync.errors import ConfigError

__all__ = ["NoRobust", "SignRobust", "SaturationRobust"]


def _positive_pair(value: tuple[float, float], name: str, allow_zero: bool) -> tuple[float, float]:
    if len(value) != 2:
        raise ConfigError(f"{name} must have 2 entries, got {len(value)}")
    a, b = float(value[0]), float(value[1])
    ok = (lambda v: v >= 0) if allow_zero else (lambda v: v > 0)
    if not (ok(a) and ok(b) and math.isfinite(a) and math.isfinite(b)):
        raise ConfigError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {list(value)}")
    return a, b


class NoRobust:
    """No robust term."""

    def __call__(self, s1: float, s2: float) -> tuple[float, float]:
        return 0.0, 0.0


class SignRobust:
    """−k ⊙ sgn(s) (eq. 3.17); k [N m] >= 0."""

    def __init__(self, k: tuple[float, float]) -> None:
        self.k = _positive_pair(k, "robust.k", allow_zero=True)

    def __call__(self, s1: float, s2: float) -> tuple[float, float]:
        k1, k2 = self.k
        return -math.copysign(k1, s1) if s1 else 0.0, -math.copysign(k2, s2) if s2 else 0.0


class SaturationRobust:
    """−k ⊙ sat(s / Φ): linear inside the boundary layer |s| < Φ, sign outside."""

    def __init__(self, k: tuple[float, float], phi: tuple[float, float]) -> None:
        self.k = _positive_pair(k, "robust.k", allow_zero=True)
        self.phi = _positive_pair(phi, "robust.phi", allow_zero=False)

    def __call__(self, s1: float, s2: float) -> tuple[float, float]:
        (k1, k2), (p1, p2) = self.k, self.phi
        r1, r2 = s1 / p1, s2 / p2
        return -k1 * max(-1.0, min(1.0, r1)), -k2 * max(-1.0, min(1.0, r2))
