"""Joint sensors: the true state (ideal) or quantized encoders with a filtered derivative.

A sensor samples at its own ticks (``period``, ``phase`` on the run's :class:`~visionsync.schedule.Schedule`)
and returns :class:`~visionsync.measurements.JointMeasurement` values stamped with the capture
time; they reach the arm's estimator ``latency`` seconds later through a delay line.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

from visionsync.errors import ConfigError
from visionsync.measurements import JointMeasurement, Measurement
from visionsync.sim.view import PlantView

__all__ = ["Sensor", "Sensing", "IdealSensor", "EncoderSensor", "SENSOR_KINDS"]

#: Kinds of joint sensor a config may name.
SENSOR_KINDS = ("ideal", "encoder")


#: NamedTuple construction without its Python-level ``__new__`` (the encoder runs every tick).
_new = tuple.__new__


class Sensor(Protocol):
    """What the runner asks of every sensor.

    Attributes:
        name: the sensor's name (stamped on its measurements).
        period: sampling period [s] (an integer multiple of the physics step).
        phase: time of the first sample [s].
        latency: processing delay from capture to sending [s].
    """

    name: str
    period: float
    phase: float
    latency: float

    def sample(self, t: float, view: PlantView) -> Sequence[Measurement]:
        """Measure at capture time ``t`` [s] from the simulator's current state."""
        ...


@runtime_checkable
class Sensing(Protocol):
    """A sensor that names how its measurements are made (a camera: ``"rendered"`` or ``"fast"``),
    named in a run's ``info["sensors"]``."""

    sensing: str


class _JointSensor:
    def __init__(self, name: str, arm: str, view: PlantView, period: float, phase: float, latency: float):
        if not period > 0:
            raise ConfigError(f"sensor {name!r}: period must be > 0 s, got {period!r}")
        self.name, self.arm = name, arm
        self.period, self.phase, self.latency = float(period), float(phase), float(latency)
        self._idx = view.joint_index(arm)  # raises SceneError naming the arms that exist


class IdealSensor(_JointSensor):
    """The true joint angles and rates."""

    def sample(self, t: float, view: PlantView) -> tuple[JointMeasurement]:
        i1, i2, j1, j2 = self._idx
        ql, vl = view.qpos, view.qvel
        return (JointMeasurement(t, self.name, self.arm, (ql[i1], ql[i2]), (vl[j1], vl[j2])),)


class EncoderSensor(_JointSensor):
    """Incremental encoders: angle quantized to 2π/counts, rate by a filtered backward difference.

    q_meas = Δ · round(q / Δ), Δ = 2π / counts_per_rev. The rate is the backward difference of
    q_meas over the sampling period, passed through a first-order low-pass filter of cut-off
    ``velocity_cutoff_hz`` (discretized exactly: α = 1 − exp(−2π f_c T)). The first sample
    reports zero rate. The true rates are never read.

    Args:
        counts_per_rev: encoder counts per revolution (after quadrature), >= 1.
        velocity_cutoff_hz: cut-off of the rate filter [Hz], > 0.
    """

    def __init__(
        self,
        name: str,
        arm: str,
        view: PlantView,
        counts_per_rev: int,
        velocity_cutoff_hz: float,
        period: float,
        phase: float = 0.0,
        latency: float = 0.0,
    ) -> None:
        super().__init__(name, arm, view, period, phase, latency)
        if not (isinstance(counts_per_rev, int) and counts_per_rev >= 1):
            raise ConfigError(f"counts_per_rev must be an integer >= 1, got {counts_per_rev!r}")
        if not velocity_cutoff_hz > 0:
            raise ConfigError(f"velocity_cutoff_hz must be > 0, got {velocity_cutoff_hz!r}")
        self.resolution = 2.0 * math.pi / counts_per_rev
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * velocity_cutoff_hz * self.period)
        self._prev: tuple[float, float] | None = None
        self._rate = (0.0, 0.0)

    @property
    def filter_state(self) -> tuple[tuple[float, float] | None, tuple[float, float]]:
        """(the last quantized angles [rad] or None before the first sample, the filtered rates
        [rad/s]) (the C loop packs it)."""
        return self._prev, self._rate

    @filter_state.setter
    def filter_state(self, value: tuple[tuple[float, float] | None, tuple[float, float]]) -> None:
        self._prev, self._rate = value

    def sample(self, t: float, view: PlantView) -> tuple[JointMeasurement]:
        i1, i2, _, _ = self._idx
        ql = view.qpos
        res = self.resolution
        m1, m2 = res * round(ql[i1] / res), res * round(ql[i2] / res)
        prev = self._prev
        if prev is None:
            r1 = r2 = 0.0
        else:
            a, T = self.alpha, self.period
            r1 = self._rate[0] + a * ((m1 - prev[0]) / T - self._rate[0])
            r2 = self._rate[1] + a * ((m2 - prev[1]) / T - self._rate[1])
        self._prev = (m1, m2)
        self._rate = (r1, r2)
        return (_new(JointMeasurement, (t, self.name, self.arm, (m1, m2), (r1, r2))),)
