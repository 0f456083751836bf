"""What a sensor may read of the plant: one read-only view, refreshed by the plant.

Sensors never hold the plant or ``MjData``; they are handed a :class:`PlantView` — the joint state
as Python floats (one list conversion per physics event, shared by every sensor) and, for a
camera, a render of the scene through :meth:`PlantView.render_into` — perception code downstream
sees only pixels. :class:`SimView` is the view of a MuJoCo scene, whether its physics steps
(:class:`~visionsync.experiment.plant.MujocoPlant`) or a recorded run is played back into it
(:class:`~visionsync.experiment.plant.ReplayPlant`).
"""

from __future__ import annotations

import copy
from typing import Protocol

import mujoco

from visionsync.errors import SceneError
from visionsync.sim.scene import Scene

__all__ = ["PlantView", "SimView", "FrameSource", "SegmentSource"]


class FrameSource(Protocol):
    """Anything that renders the scene's state to an image (a camera's renderer)."""

    def render(self, data: mujoco.MjData) -> object: ...


class SegmentSource(Protocol):
    """Anything that renders which geom each pixel shows (a camera's renderer)."""

    def segmentation(self, data: mujoco.MjData) -> object: ...


class PlantView(Protocol):
    """What a sensor sees of the plant (read-only; the plant refreshes it after every advance).

    Attributes:
        t: time of the current values [s].
        qpos, qvel: the whole joint state as Python floats (lists; do not modify).
        model: the compiled scene (its description: names, sizes, cameras).
    """

    t: float
    qpos: list[float]
    qvel: list[float]
    model: mujoco.MjModel

    def joint_index(self, arm: str) -> tuple[int, int, int, int]:
        """(qpos shoulder, qpos elbow, dof shoulder, dof elbow) of ``arm``."""
        ...

    def render_into(self, source: FrameSource) -> object:
        """Render the current state with ``source``."""
        ...

    def segment_into(self, source: SegmentSource) -> object:
        """Segmentation render of the current state with ``source``."""
        ...

    def kinematics_copy(self) -> mujoco.MjData:
        """A copy of the current state with positions computed (fixed parts at start-up)."""
        ...

    @property
    def scene(self) -> str:
        """The scene's name."""
        ...

    @property
    def arms(self) -> tuple[str, ...]:
        """Names of the arms in the run."""
        ...


class SimView:
    """A read-only window on a MuJoCo scene (a :class:`PlantView`).

    Attributes:
        t: simulation time of the current values [s].
        qpos, qvel: the whole joint state as Python floats (lists; do not modify).
        model: the compiled scene (its description: names, sizes, cameras).
    """

    def __init__(self, plant: Scene) -> None:
        self._plant = plant
        self._data = plant.data
        self._qpos_array, self._qvel_array = plant.data.qpos, plant.data.qvel
        self.model = plant.model
        self.t = 0.0
        self.qpos: list[float] = []
        self.qvel: list[float] = []
        self.refresh()

    def refresh(self) -> None:
        """Read the scene's current state (the plant calls this; a sensor never does)."""
        self.t = self._data.time
        self.qpos = self._qpos_array.tolist()
        self.qvel = self._qvel_array.tolist()

    def joint_index(self, arm: str) -> tuple[int, int, int, int]:
        """(qpos shoulder, qpos elbow, dof shoulder, dof elbow) of ``arm``.

        Raises:
            SceneError: ``arm`` is not an arm of the run (the arms that are, listed).
        """
        h = self._plant.arms.get(arm)
        if h is None:
            raise SceneError(f"no arm {arm!r} in the run; arms: {', '.join(self._plant.arms) or 'none'}")
        return h.qpos[0], h.qpos[1], h.dof[0], h.dof[1]

    def render_into(self, source: FrameSource) -> object:
        """Render the current state with ``source`` (the only way a sensor sees ``MjData``)."""
        mujoco.mj_kinematics(self.model, self._plant.data)
        return source.render(self._plant.data)

    def segment_into(self, source: SegmentSource) -> object:
        """Segmentation render of the current state with ``source`` (ground-truth visibility)."""
        mujoco.mj_kinematics(self.model, self._plant.data)
        return source.segmentation(self._plant.data)

    def kinematics_copy(self) -> mujoco.MjData:
        """A copy of the current state with positions computed: what a cell knows of its fixed
        parts at start-up (camera poses, marker planes). Changing it changes nothing in the run."""
        data = copy.copy(self._plant.data)
        mujoco.mj_kinematics(self.model, data)
        return data

    @property
    def scene(self) -> str:
        """The scene's name (its file name without ``.xml``), e.g. ``"pot_carry_vertical"``."""
        return self._plant.path.stem

    @property
    def arms(self) -> tuple[str, ...]:
        """Names of the arms in the run."""
        return tuple(self._plant.arms)
