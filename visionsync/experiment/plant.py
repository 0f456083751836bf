"""The plant seam: what the control tick needs of the physics, and the plants behind it.

A :class:`Plant` is three things (python-control's ``updfcn(t, x, u)`` split at the seam):

* ``advance_to(t)`` — the physics to time ``t`` [s] under the torques last applied (zero-order hold);
* ``apply(taus)`` — the torques of every arm, held from now on;
* ``view`` — the read-only :class:`~visionsync.sim.view.PlantView` the sensors sample (refreshed
  by the plant after every advance), and the channels it records itself (time and state).

:class:`MujocoPlant` steps a MuJoCo scene. :class:`ReplayPlant` plays a recorded run's states back
into the same scene and keeps the torques it is given: fed a recorded run, the controllers and
estimators give the recorded torques bit for bit (the seam holds: nothing of the loop reaches
past it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.errors import ConfigError
from visionsync.measurements import Channel
from visionsync.sim.scene import Scene
from visionsync.sim.view import PlantView, SimView

__all__ = ["Plant", "MujocoPlant", "ReplayPlant", "PotProbe", "state_channels"]

Torques = Sequence[tuple[float, float]]


class Plant(Protocol):
    """What the control tick asks of the physics (see the module)."""

    @property
    def view(self) -> PlantView:
        """The read-only view the sensors sample."""
        ...

    def advance_to(self, t: float) -> None:
        """The physics to time ``t`` [s] (a physics step of the schedule's grid)."""
        ...

    def apply(self, taus: Torques) -> None:
        """Every arm's torques (tau1, tau2) [N m], in the run's arm order, held from now on."""
        ...

    def channels(self) -> tuple[Channel, ...]:
        """What :meth:`record` gives every recorded tick."""
        ...

    def record(self, out: list[float]) -> None:
        """Append the current time and state to ``out``, laid out as :meth:`channels`."""
        ...


def state_channels(model: mujoco.MjModel) -> tuple[Channel, ...]:
    """The time and the whole MuJoCo state (replays, videos): ``t``, ``qpos``, ``qvel``."""
    return (Channel("t", (), "s"), Channel("qpos", (model.nq,), "rad or m"),
            Channel("qvel", (model.nv,), "rad/s or m/s"))


class _ScenePlant:
    """What both plants of a MuJoCo scene share: the scene's read-only view, and the recorded
    state (``t``, ``qpos``, ``qvel``: :func:`state_channels`) read from it."""

    _view: SimView
    _channels: tuple[Channel, ...]

    @property
    def view(self) -> SimView:
        return self._view

    def channels(self) -> tuple[Channel, ...]:
        return self._channels

    def record(self, out: list[float]) -> None:
        v = self._view
        out.append(v.t)
        out.extend(v.qpos)
        out.extend(v.qvel)


class MujocoPlant(_ScenePlant):
    """A MuJoCo scene stepped by ``mj_step``; its arms' actuators take the torques.

    Args:
        scene: the loaded scene (its state is the run's initial state).
        view: the scene's view (refreshed here after every advance).
        arms: the arms' names, in the order of :meth:`apply`'s torques.
    """

    def __init__(self, scene: Scene, view: SimView, arms: Sequence[str]) -> None:
        self.scene = scene
        self._view = view
        self._m, self._d = scene.model, scene.data
        self._dt = float(scene.model.opt.timestep)
        self._acts = tuple(scene.arms[a].actuators for a in arms)
        self._channels = state_channels(scene.model)
        self._n = round(scene.data.time / self._dt)  # physics steps taken, counted as an integer
        # MjData's arrays once: each attribute read of MjData builds a new NumPy view
        self._qpos, self._qvel, self._ctrl = scene.data.qpos, scene.data.qvel, scene.data.ctrl
        view.refresh()

    def advance_to(self, t: float) -> None:
        end = round(t / self._dt)
        if end > self._n:
            mujoco.mj_step(self._m, self._d, end - self._n)
            self._n = end
        v = self._view  # SimView.refresh, unrolled (the 1 kHz path: one call fewer)
        v.t, v.qpos, v.qvel = self._d.time, self._qpos.tolist(), self._qvel.tolist()

    def apply(self, taus: Torques) -> None:
        ctrl = self._ctrl
        for (a1, a2), (tau1, tau2) in zip(self._acts, taus):
            ctrl[a1] = tau1
            ctrl[a2] = tau2


class ReplayPlant(_ScenePlant):
    """A recorded run's states played back into its scene; no physics steps.

    ``advance_to(t)`` sets the scene to the recorded sample at ``t`` (time, ``qpos``, ``qvel``; the
    renderers then see what the run's cameras saw); the torques given to :meth:`apply` are kept
    in :attr:`applied`, one entry per call.

    Args:
        scene: the run's scene, built from the run's config (its initial state is replaced).
        view: the scene's view.
        arrays: the recorded run: ``t`` (N,), ``qpos`` (N, nq), ``qvel`` (N, nv), recorded at every
            physics event the loop stops at (``timing.record_dt = timing.control_dt`` with every
            sensor on the control ticks).

    Raises:
        ConfigError: the arrays do not fit the scene, or a time asked for was not recorded.
    """

    def __init__(self, scene: Scene, view: SimView, arrays: Mapping[str, NDArray[np.float64]]) -> None:
        self.scene = scene
        self._view = view
        self._d = scene.data
        self._t = np.asarray(arrays["t"], dtype=float)
        self._qpos = np.asarray(arrays["qpos"], dtype=float)
        self._qvel = np.asarray(arrays["qvel"], dtype=float)
        m = scene.model
        if self._qpos.shape != (self._t.size, m.nq) or self._qvel.shape != (self._t.size, m.nv):
            raise ConfigError(
                f"replay: qpos {self._qpos.shape} and qvel {self._qvel.shape} do not fit {self._t.size} "
                f"samples of a scene with nq = {m.nq}, nv = {m.nv}"
            )
        self._half = 0.5 * float(m.opt.timestep)
        self._channels = state_channels(m)
        self._k = 0
        self.applied: list[tuple[tuple[float, float], ...]] = []
        self._set(0)

    def _set(self, k: int) -> None:
        d = self._d
        d.time = self._t[k]
        d.qpos[:] = self._qpos[k]
        d.qvel[:] = self._qvel[k]
        self._k = k
        self._view.refresh()

    def advance_to(self, t: float) -> None:
        k = int(np.searchsorted(self._t, t - self._half))
        if k >= self._t.size or not abs(self._t[k] - t) <= self._half:
            near = self._t[min(k, self._t.size - 1)] if self._t.size else math.nan
            raise ConfigError(f"replay: no state recorded at t = {t:.6f} s (nearest {near:.6f} s); "
                              "record at every control tick with every sensor on a control tick")
        self._set(k)

    def apply(self, taus: Torques) -> None:
        self.applied.append(tuple((float(a), float(b)) for a, b in taus))


class PotProbe:
    """What a coupled pot scene measures of the carried object: its centre (task frame) and the
    grasp forces, recorded every recorded tick.

    Args:
        scene: the scene (coupled: a pot welded to the grippers).
        arms: the arms' names, in the run's order.
    """

    def __init__(self, scene: Scene, arms: Sequence[str]) -> None:
        self.scene = scene
        self.arms = tuple(arms)

    def channels(self) -> tuple[Channel, ...]:
        """``object`` (2,) [m]; per arm ``P/grasp_force`` (2,) [N]; two arms: ``internal_force`` [N]."""
        out = [Channel("object", (2,), "m")] + [Channel(f"{P}/grasp_force", (2,), "N") for P in self.arms]
        if len(self.arms) == 2:
            out.append(Channel("internal_force", (), "N"))
        return tuple(out)

    def record(self, out: list[float]) -> None:
        """Append the pot centre (task frame) and the grasp forces of the last step."""
        out.extend(self.sample())

    def sample(self) -> tuple[float, ...]:
        """Pot centre (task frame) and grasp forces of the last step at the current state."""
        scene, names = self.scene, self.arms
        mujoco.mj_kinematics(scene.model, scene.data)
        pot = scene.site_in_task(scene.pot_site)
        forces = scene.grasp_forces()
        out: tuple[float, ...] = (float(pot[0]), float(pot[1]))
        for P in names:
            f = forces.get(P, np.zeros(2))
            out += (float(f[0]), float(f[1]))
        if len(names) == 2:
            grasp = [scene.site_in_task(scene.grasp_sites[P]) for P in names]
            u = grasp[1] - grasp[0]
            n = float(np.linalg.norm(u))
            diff = forces.get(names[1], np.zeros(2)) - forces.get(names[0], np.zeros(2))
            # Tension (> 0) pulls the grasp points apart, compression (< 0) pushes them together.
            out += (0.5 * float(diff @ u) / n if n > 0 else 0.0,)
        return out
