"""What an experiment is made of: its arms, its sensors, the scene and the link, wired.

:func:`~visionsync.experiment.setup.build_experiment` builds these; the runner runs them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from visionsync.config import ArmConfig, ExperimentConfig
from visionsync.control.controller import ArmController
from visionsync.control.link import Link
from visionsync.dynamics.arm import PlanarKinematics
from visionsync.dynamics.regressor import RegressorModel
from visionsync.estimation.base import Estimator
from visionsync.kinds.base import SensorSetup
from visionsync.schedule import Schedule
from visionsync.sim.scene import ArmHandle, Scene
from visionsync.sim.view import SimView
from visionsync.trajectories import Trajectory

__all__ = ["ArmSetup", "SensorSetup", "Experiment"]


@dataclass
class ArmSetup:
    """One arm, wired: its plant handle, desired trajectory, estimator and controller."""

    config: ArmConfig
    handle: ArmHandle
    kinematics: PlanarKinematics
    trajectory: Trajectory
    sign_q2: float
    q0: NDArray[np.float64]
    q_dot0: NDArray[np.float64]
    estimator: Estimator
    controller: ArmController
    model: RegressorModel
    #: The base pose the arm's path was planned from (x0 [m], y0 [m], heading [rad], task frame).
    base_in_task: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class Experiment:
    """A ready-to-run experiment."""

    config: ExperimentConfig
    #: The MuJoCo scene the run happens in (what :class:`~visionsync.experiment.plant.MujocoPlant` steps).
    scene: Scene
    arms: list[ArmSetup]
    link: Link
    object_path: Trajectory | None
    view: SimView
    schedule: Schedule
    sensors: list[SensorSetup]
    #: Things to close after the run (renderers).
    resources: list[object] = field(default_factory=list)
    #: Called every control tick with the time (scene actors: an occluder on its path).
    actors: list[Callable[[float], None]] = field(default_factory=list)

    def close(self) -> None:
        """Free what the experiment holds (GL contexts of its cameras)."""
        for r in self.resources:
            close = getattr(r, "close", None)
            if close is not None:
                close()
        self.resources.clear()
