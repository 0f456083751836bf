"""The run's clock: physics steps, control ticks and every sensor's ticks, on one integer grid.

Every period (and phase) is an integer multiple of the physics step, checked when the config
loads; the runner counts physics steps as integers, so a 60 Hz camera over a 1 kHz controller
never drifts. A rate that does not fit is refused with the nearest valid ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from visionsync.errors import ConfigError

__all__ = ["Schedule", "steps_of"]


def steps_of(value: float, physics_dt: float, name: str, allow_zero: bool = False) -> int:
    """``value`` [s] as a whole number of physics steps, or a ConfigError naming the nearest valid.

    Args:
        value: a period or phase [s].
        physics_dt: the physics step [s].
        name: dotted config key, for the message.
        allow_zero: a phase may be 0; a period may not.
    """
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{name} must be {'>= 0' if allow_zero else '> 0'} s, got {value!r}")
    ratio = value / physics_dt
    n = round(ratio)
    if abs(ratio - n) > 1e-9 * max(1.0, ratio) or (n < 1 and not allow_zero):
        lo, hi = max(1, math.floor(ratio)), max(1, math.ceil(ratio))
        near = sorted({lo, hi})
        options = " or ".join(f"{k * physics_dt:.6g} s ({1.0 / (k * physics_dt):.6g} Hz)" for k in near)
        raise ConfigError(
            f"{name} = {value:.6g} s ({1.0 / value:.6g} Hz) is not an integer multiple of the physics "
            f"step {physics_dt:g} s; nearest valid: {options}"
        )
    return n


@dataclass(frozen=True)
class Schedule:
    """Physics step, control period and the sensors' periods, in physics steps.

    Attributes:
        physics_dt: the physics step [s].
        control_steps: physics steps per control tick.
        sensors: per sensor name, (period, phase) in physics steps.
    """

    physics_dt: float
    control_steps: int
    sensors: dict[str, tuple[int, int]] = field(default_factory=dict)

    @classmethod
    def build(
        cls, physics_dt: float, control_dt: float, sensors: dict[str, tuple[float, float]] | None = None
    ) -> Schedule:
        """Check every rate against the physics step.

        Args:
            physics_dt: physics step [s].
            control_dt: control period [s].
            sensors: per sensor name (or dotted config key), (period, phase) [s].

        Raises:
            ConfigError: a period or phase that is not a whole number of physics steps.
        """
        control = steps_of(control_dt, physics_dt, "timing.control_dt")
        out = {
            name: (steps_of(p, physics_dt, f"{name}.period"), steps_of(ph, physics_dt, f"{name}.phase", True))
            for name, (p, ph) in (sensors or {}).items()
        }
        return cls(physics_dt, control, out)

    def is_sensor_tick(self, name: str, step: int) -> bool:
        """Whether sensor ``name`` samples at physics step ``step``."""
        period, phase = self.sensors[name]
        return step >= phase and (step - phase) % period == 0

    def next_event(self, step: int) -> int:
        """The first physics step after ``step`` at which the controller or a sensor acts."""
        c = self.control_steps
        nxt = (step // c + 1) * c
        for period, phase in self.sensors.values():
            k = phase if step < phase else phase + ((step - phase) // period + 1) * period
            nxt = min(nxt, k)
        return nxt

    @property
    def aligned(self) -> bool:
        """Every sensor samples only at control ticks (the physics advances tick by tick)."""
        c = self.control_steps
        return all(p % c == 0 and ph % c == 0 for p, ph in self.sensors.values())
