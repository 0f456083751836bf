"""What a sensor may read of the plant: one read-only view, refreshed by the plant.

Sensors never hold the plant or ``MjData``; they are handed a :class:`PlantView` — the joint state
as Python floats (one list conversion per physics event, shared by every sensor) and, for a
camera, a render of the scene through :meth:`PlantView.render_into` — perception code downstream
sees only pixels. What it offers is what a hardware plant could offer too (time, joint state,
named sites' positions); the compiled scene a simulated camera is built from is
:class:`SimulatedPlantView`'s, taken by the cameras' constructors alone. :class:`SimView` is the
view of a MuJoCo scene, whether its physics steps
(:class:`~visionsync.experiment.plant.MujocoPlant`) or a recorded run is played back into it
(:class:`~visionsync.experiment.plant.ReplayPlant`).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.errors import SceneError
from visionsync.sim.scene import Scene

__all__ = ["PlantView", "SimulatedPlantView", "SimView", "FrameSource", "SegmentSource"]


class FrameSource(Protocol):
    """Anything that renders the scene's state to an image (a camera's renderer)."""

    def render(self, data: mujoco.MjData) -> object: ...


class SegmentSource(Protocol):
    """Anything that renders which geom each pixel shows (a camera's renderer)."""

    def segmentation(self, data: mujoco.MjData) -> object: ...


class PlantView(Protocol):
    """What a sensor sees of the plant (read-only; the plant refreshes it after every advance):
    what a hardware plant offers too — time, joint state, the named sites' positions — and, for a
    simulated sensor, the plant's state handed to the sensor's own renderer.

    Attributes:
        t: time of the current values [s].
        qpos, qvel: the whole joint state as Python floats (lists; do not modify).
    """

    t: float
    qpos: list[float]
    qvel: list[float]

    def joint_index(self, arm: str) -> tuple[int, int, int, int]:
        """(qpos shoulder, qpos elbow, dof shoulder, dof elbow) of ``arm``."""
        ...

    @property
    def site_names(self) -> tuple[str, ...]:
        """The named points of the plant whose positions it can give (markers, e.g. ``left/ee``)."""
        ...

    def site_positions(self, names: Sequence[str]) -> NDArray[np.float64]:
        """The world positions [m] of the sites ``names`` now, shape (len(names), 3)."""
        ...

    def render_into(self, source: FrameSource) -> object:
        """The current state handed to a simulated sensor's ``source`` (its render)."""
        ...

    def segment_into(self, source: SegmentSource) -> object:
        """The current state handed to ``source``'s segmentation render (ground-truth visibility)."""
        ...

    @property
    def scene(self) -> str:
        """The scene's name."""
        ...

    @property
    def arms(self) -> tuple[str, ...]:
        """Names of the arms in the run."""
        ...


class SimulatedPlantView(PlantView, Protocol):
    """A simulated plant's view: also its compiled scene, which a simulated camera is built from
    (its camera's pose and intrinsics, its markers' plates) and a hardware plant has not.

    Attributes:
        model: the compiled scene (its description: names, sizes, cameras).
    """

    model: mujoco.MjModel

    def kinematics_copy(self) -> mujoco.MjData:
        """A copy of the current state with positions computed (fixed parts at start-up)."""
        ...


class SimView:
    """A read-only window on a MuJoCo scene (a :class:`SimulatedPlantView`).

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
        site = mujoco.mjtObj.mjOBJ_SITE
        names = (mujoco.mj_id2name(plant.model, site, i) for i in range(plant.model.nsite))
        self._site_ids = {n: i for i, n in enumerate(names) if n}  # an unnamed site has no name to ask by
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

    @property
    def site_names(self) -> tuple[str, ...]:
        """Every named site of the scene."""
        return tuple(self._site_ids)

    def site_positions(self, names: Sequence[str]) -> NDArray[np.float64]:
        """The world positions [m] of the named sites now (the scene's kinematics of its state).

        Raises:
            SceneError: a name that is no site of the scene.
        """
        missing = [n for n in names if n not in self._site_ids]
        if missing:
            raise SceneError(f"the scene has no site {missing[0]!r}")
        mujoco.mj_kinematics(self.model, self._plant.data)
        return np.array(self._plant.data.site_xpos[[self._site_ids[n] for n in names]])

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
