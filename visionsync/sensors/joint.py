"""Joint feedback: the true state (ideal) or quantized encoders with a filtered derivative.

A feedback object turns the plant's joint state at capture time ``t`` into the
:class:`~visionsync.messages.Observation` a controller sees.
"""

from __future__ import annotations

import math

from visionsync.errors import ConfigError
from visionsync.messages import Observation

__all__ = ["IdealFeedback", "EncoderFeedback"]


class IdealFeedback:
    """The true joint angles and rates."""

    def measure(self, t: float, q1: float, q2: float, q1_dot: float, q2_dot: float) -> Observation:
        return Observation(t, q1, q2, q1_dot, q2_dot)


class EncoderFeedback:
    """Incremental encoders: angle quantized to 2π/counts, rate by a filtered backward difference.

    q_meas = Δ · round(q / Δ), Δ = 2π / counts_per_rev. The rate is the backward difference of
    q_meas over the sampling period, passed through a first-order low-pass filter of cut-off
    ``velocity_cutoff_hz`` (discretized exactly: α = 1 − exp(−2π f_c T)). The first sample
    reports zero rate.

    Args:
        counts_per_rev: encoder counts per revolution (after quadrature), >= 1.
        velocity_cutoff_hz: cut-off of the rate filter [Hz], > 0.
        period: sampling period [s] (the control period), > 0.
    """

    def __init__(self, counts_per_rev: int, velocity_cutoff_hz: float, period: float) -> None:
        if not (isinstance(counts_per_rev, int) and counts_per_rev >= 1):
            raise ConfigError(f"counts_per_rev must be an integer >= 1, got {counts_per_rev!r}")
        if not velocity_cutoff_hz > 0 or not period > 0:
            raise ConfigError("velocity_cutoff_hz and the sampling period must be > 0")
        self.resolution = 2.0 * math.pi / counts_per_rev
        self.period = period
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * velocity_cutoff_hz * period)
        self._prev: tuple[float, float] | None = None
        self._rate = (0.0, 0.0)

    def measure(self, t: float, q1: float, q2: float, q1_dot: float, q2_dot: float) -> Observation:
        """Observation from the true angles (the true rates are not used)."""
        res = self.resolution
        m1, m2 = res * round(q1 / res), res * round(q2 / res)
        prev = self._prev
        if prev is None:
            r1 = r2 = 0.0
        else:
            a, T = self.alpha, self.period
            r1 = self._rate[0] + a * ((m1 - prev[0]) / T - self._rate[0])
            r2 = self._rate[1] + a * ((m2 - prev[1]) / T - self._rate[1])
        self._prev = (m1, m2)
        self._rate = (r1, r2)
        return Observation(t, m1, m2, r1, r2)
