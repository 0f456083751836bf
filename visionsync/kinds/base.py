"""What the kinds are built from and what they build: the set-up's context, a kind's sensors on the
schedule, and what the estimators are told of the sensors.

:func:`~visionsync.experiment.setup.build_experiment` makes one :class:`BuildContext` once the
scene holds the arms at their start, asks every sensor kind to build its entries (a
:class:`SensorGroup`), takes the base poses from the groups that measure them, builds the arms,
and asks the estimator kind for each arm's estimator, telling it what the sensors measure
(:class:`Sources`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from visionsync.delay import DelayLine
from visionsync.measurements import Measurement

if TYPE_CHECKING:
    from visionsync.config import ExperimentConfig
    from visionsync.dynamics.arm import PlanarKinematics
    from visionsync.estimation.base import Estimator
    from visionsync.geometry.base_pose import BasePose
    from visionsync.sensors.joint import Sensor
    from visionsync.sim.scene import ArmHandle, Scene
    from visionsync.sim.view import SimView

__all__ = ["BuildContext", "Placed", "SensorSetup", "SensorGroup", "PointSource", "Sources", "ArmFacts",
           "stamp"]


def stamp(m: Measurement) -> float:
    """A measurement's capture time [s] (what a delay line orders by)."""
    return m.t


@dataclass(frozen=True)
class Placed:
    """An arm where the task puts it at the start (planned from its true base).

    Attributes:
        q0: joint angles [rad], shape (2,).
        kinematics: its link lengths.
    """

    q0: Any
    kinematics: PlanarKinematics


@dataclass
class BuildContext:
    """What a kind is built in.

    Attributes:
        config: the experiment's config.
        scene: the MuJoCo scene (the arms at their start); a sensor reads it only through ``view``.
        view: the scene's read-only view, what every sensor samples.
        arms: the arms' names, in the config's order.
        placed: each arm at its start, by name.
        measure_bases: whether the believed bases come from the sensors that measure them (the
            estimator's choice; else the hand-measured ones).
        resources: what the run must close (renderers); a group adds its own.
        actors: called every control tick with the time (scene actors: an occluder).
    """

    config: ExperimentConfig
    scene: Scene
    view: SimView
    arms: tuple[str, ...]
    placed: Mapping[str, Placed]
    measure_bases: bool
    resources: list[object] = field(default_factory=list)
    actors: list[Callable[[float], None]] = field(default_factory=list)


@dataclass
class SensorSetup:
    """A sensor of the loop, the delay line its measurements travel and who receives them.

    Attributes:
        key: the sensor's key on the run's schedule.
        sensor: the sensor.
        line: capture → arrival (the sensor's latency, jitter, drops).
        arms: indices of the arms whose estimators receive its measurements.
    """

    key: str
    sensor: Sensor
    line: DelayLine[Measurement]
    arms: tuple[int, ...]


@dataclass(frozen=True)
class PointSource:
    """A sensor of points, as an estimator is told of it.

    Attributes:
        name: the sensor's name (``PointMeasurement.sensor``).
        correlated: whether its measurements carry their error's correlated part (an error model).
    """

    name: str
    correlated: bool


@dataclass(frozen=True)
class Sources:
    """What the sensors measure, as the estimators are told of it.

    Attributes:
        joint: whether each arm's joint angles are measured (an encoder or the ideal sensor).
        resolution: the encoder's angle step 2π / counts [rad] (the default encoder's without one).
        points: the sensors of points, in the schedule's order.
    """

    joint: bool
    resolution: float
    points: tuple[PointSource, ...]


@dataclass(frozen=True)
class ArmFacts:
    """One arm as its estimator is built for it.

    Attributes:
        name: the arm's name.
        index: its place in the config's order.
        kinematics: its link lengths.
        q0: its joint angles at the start [rad], shape (2,).
        base: the base pose it believes, in the world.
    """

    name: str
    index: int
    kinematics: PlanarKinematics
    q0: Any
    base: BasePose
    handle: ArmHandle


class SensorGroup:
    """What a sensor kind built of its entries: its sensors on the schedule, and what it offers at
    start-up (nothing by default).

    Attributes:
        setups: its sensors on the run's schedule, in order.
        points: what the estimators are told of its sensors, where it measures points.
        resolution: the angle step of its joint sensors [rad], where it measures joint angles.
    """

    def __init__(self, setups: Sequence[SensorSetup] = (), points: Sequence[PointSource] = (),
                 resolution: float | None = None) -> None:
        self.setups = list(setups)
        self.points = tuple(points)
        self.resolution = resolution

    def base_poses(self, ctx: BuildContext) -> dict[str, BasePose] | None:
        """Each arm's base pose as these sensors measure it at start-up; None: they do not."""
        return None

    def seed(self, estimators: Sequence[Estimator], correlated: bool) -> None:
        """Feed the estimators what these sensors see before the run starts (``correlated``: the
        estimators know the common part of a still marker's errors)."""

    def close(self) -> None:
        """Free what the group holds."""
