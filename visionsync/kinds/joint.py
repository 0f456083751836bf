"""The joint sensors' kinds: ``ideal`` (the true joint state, the reference) and ``encoder``
(quantized angles, a filtered difference for the rates): one sensor per arm each, measuring
``"joint"``."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

from visionsync.config.kinds import kind_of, register_sensor_kind
from visionsync.config.sensors import EncoderConfig, IdealSensorConfig, SensorEntry
from visionsync.config.taught import ANY, zero
from visionsync.delay import DelayLine, DelayModel
from visionsync.errors import ConfigError
from visionsync.kinds.base import BuildContext, SensorGroup, SensorSetup, stamp

if TYPE_CHECKING:
    from visionsync.config import ExperimentConfig

__all__ = ["IDEAL", "ENCODER", "JointKind", "resolution"]


def resolution(counts_per_rev: int) -> float:
    """An encoder's angle step 2π / counts [rad]."""
    return 2.0 * math.pi / counts_per_rev


class JointKind:
    """Each arm's joint sensor: one sensor per arm, named ``KIND/ARM``, sampling on its ticks of the
    schedule (every ``period`` s, 0: the control period, from ``phase``), its measurements late by
    ``latency`` through a delay line to that arm's estimator."""

    measures = "joint"
    #: What the C loop was taught of an entry (``hotloop.c``'s sensor: the true angles, or an
    #: encoder's quantizer and filtered difference, sampled on the control ticks' grid); a
    #: measurement late by a latency travels a delay line, which runs in Python.
    compiled = {"kind": ("ideal", "encoder"), "name": ANY, "period": ANY, "phase": ANY,
                "latency": zero("its delay line runs in Python"), "counts_per_rev": ANY,
                "velocity_cutoff_hz": ANY}

    def __init__(self, name: str, order: int, config: type, what: str) -> None:
        self.name, self.order, self.config, self._what = name, order, config, what

    def ticks(self, entry: SensorEntry, control_dt: float) -> Mapping[str, tuple[float, float]]:
        """Its entries on the schedule: key -> (period, phase) [s]."""
        return {entry.key: (entry.period or control_dt, entry.phase)}

    def delays(self, entry: SensorEntry) -> list[tuple[str, float]]:
        """What delays its first measurement: its phase and latency [s]."""
        return [("phase", entry.phase), ("latency", entry.latency)]

    def check_sampling(self, entry: SensorEntry, duration: float) -> None:
        """It samples more than once in the run."""
        if entry.period >= duration:
            raise ConfigError(f"{entry.key}.period = {entry.period:g} s is not shorter than the run "
                              f"({duration:g} s): the sensor would sample once at most; shorten the "
                              "period (0: the control period)")

    def validate(self, entries: Sequence[SensorEntry], cfg: ExperimentConfig) -> None:
        """The ideal sensor is no part of a loop of points: that loop reads its angles from encoders."""
        if self.name == "ideal" and entries:
            points = [s for s in cfg.sensors if kind_of(s).measures == "points"]
            if points:
                raise ConfigError(f"sensors: the cameras' loop reads its joint angles from an encoder; "
                                  f"{entries[0].name!r} is kind 'ideal' (use kind 'encoder', or no joint "
                                  "sensor)")

    def describe(self, entry: SensorEntry, cfg: ExperimentConfig) -> str:
        return self._what if not isinstance(entry, EncoderConfig) else (
            f"{self._what} ({entry.counts_per_rev:,} counts per revolution, rates by a filtered "
            f"difference of {entry.velocity_cutoff_hz:g} Hz)")

    def resolution(self, entry: SensorEntry) -> float:
        """Its angle step [rad] (the default encoder's for the ideal sensor, which has none)."""
        counts = entry.counts_per_rev if isinstance(entry, EncoderConfig) else EncoderConfig().counts_per_rev
        return resolution(counts)

    def build(self, entries: Sequence[SensorEntry], ctx: BuildContext) -> SensorGroup:
        from visionsync.sensors.joint import EncoderSensor, IdealSensor, Sensor

        out = []
        for e in entries:
            period = e.period or ctx.config.timing.control_dt
            for i, arm in enumerate(ctx.arms):
                name = f"{e.kind}/{arm}"
                sensor: Sensor = (
                    EncoderSensor(name, arm, ctx.view, e.counts_per_rev, e.velocity_cutoff_hz, period,
                                  e.phase, e.latency)
                    if isinstance(e, EncoderConfig)
                    else IdealSensor(name, arm, ctx.view, period, e.phase, e.latency)
                )
                out.append(SensorSetup(e.key, sensor, DelayLine(DelayModel(e.latency), stamp), (i,)))
        return SensorGroup(out, resolution=self.resolution(entries[0]))


IDEAL = register_sensor_kind(JointKind("ideal", 1, IdealSensorConfig, "the true joint state"))
ENCODER = register_sensor_kind(JointKind("encoder", 0, EncoderConfig, "encoders"))
