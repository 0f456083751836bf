"""The MuJoCo scene: an MJCF loaded by name, with every state read through element names.

Addresses are resolved once from names when the scene is built; the hot path then indexes plain
arrays. A controller never sees this object: the loop sees the physics through the ``Plant`` seam
(:mod:`visionsync.experiment.plant`, whose :class:`~visionsync.experiment.plant.MujocoPlant` steps
a scene), and sensors through its read-only view (:class:`~visionsync.sim.view.PlantView`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.dynamics.arm import ArmParams
from visionsync.errors import SceneError
from visionsync.paths import available_scenes, resolve_scene_path

__all__ = ["ArmHandle", "Scene", "available_scenes", "resolve_scene_path"]

_TOL = 1e-9

log = logging.getLogger(__name__)


def _route_mujoco_warnings() -> None:
    """Send MuJoCo's warnings to logging instead of MUJOCO_LOG.TXT in the working directory."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(lambda msg: log.warning("mujoco: %s", msg))


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str, kind: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        names = [mujoco.mj_id2name(model, obj, k) for k in range(_count(model, obj))]
        listed = ", ".join(n for n in names if n) or "none"
        raise SceneError(f"scene has no {kind} named {name!r}; available {kind}s: {listed}")
    return i


def _count(model: mujoco.MjModel, obj: mujoco.mjtObj) -> int:
    return {
        mujoco.mjtObj.mjOBJ_BODY: model.nbody,
        mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
        mujoco.mjtObj.mjOBJ_SITE: model.nsite,
        mujoco.mjtObj.mjOBJ_ACTUATOR: model.nu,
        mujoco.mjtObj.mjOBJ_EQUALITY: model.neq,
        mujoco.mjtObj.mjOBJ_CAMERA: model.ncam,
    }[obj]


@dataclass(frozen=True)
class ArmHandle:
    """Resolved addresses and true physical parameters of one arm of a scene.

    Attributes:
        prefix: arm name (element prefix without the slash), e.g. ``"left"``.
        qpos: qpos addresses of (shoulder, elbow).
        dof: dof addresses of (shoulder, elbow).
        actuators: actuator ids of (shoulder, elbow).
        sites: site ids of ``base``, ``elbow`` and ``ee``.
        params: true parameters read from the model's inertials.
        p_world_base: base origin O_i in the world, shape (3,), [m].
        R_world_base: base orientation, shape (3, 3).
        gravity_base: in-plane gravity in the base frame, shape (2,), [m/s^2].
        base_in_task: (x0, y0, heading) of O_i in the task frame O_0, [m, m, rad].
    """

    prefix: str
    qpos: tuple[int, int]
    dof: tuple[int, int]
    actuators: tuple[int, int]
    sites: dict[str, int]
    params: ArmParams
    p_world_base: NDArray[np.float64]
    R_world_base: NDArray[np.float64]
    gravity_base: NDArray[np.float64]
    base_in_task: tuple[float, float, float]

    def to_task(self, p_base: NDArray[np.float64]) -> NDArray[np.float64]:
        """Map a base-frame planar point, shape (..., 2), to the task frame."""
        x0, y0, h = self.base_in_task
        c, s = math.cos(h), math.sin(h)
        p = np.asarray(p_base, dtype=float)
        return np.stack([x0 + c * p[..., 0] - s * p[..., 1], y0 + s * p[..., 0] + c * p[..., 1]], -1)

    def from_task(self, p_task: NDArray[np.float64]) -> NDArray[np.float64]:
        """Map a task-frame planar point, shape (..., 2), to this arm's base frame."""
        x0, y0, h = self.base_in_task
        c, s = math.cos(h), math.sin(h)
        p = np.asarray(p_task, dtype=float)
        dx, dy = p[..., 0] - x0, p[..., 1] - y0
        return np.stack([c * dx + s * dy, -s * dx + c * dy], -1)


class Scene:
    """A MuJoCo scene with named arms.

    Args:
        scene: scene name (a file of ``scenes/``) or path to an MJCF file.
        arms: prefixes of the arms to control; each must follow the naming contract of
            :mod:`visionsync.sim.scenes`.
        timestep: physics step [s]; ``None`` keeps the scene's own.
    """

    def __init__(self, scene: str | Path, arms: tuple[str, ...], timestep: float | None = None):
        self.path = resolve_scene_path(scene)
        try:
            self.model = mujoco.MjModel.from_xml_path(str(self.path))
        except ValueError as exc:  # mujoco reports XML and compile errors as ValueError
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
            raise SceneError(f"scene {str(self.path)!r} does not compile: {first}") from exc
        if timestep is not None:
            self.model.opt.timestep = timestep
        # A diverging run must show up as non-finite state, not as MuJoCo silently resetting it.
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        _route_mujoco_warnings()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        m = self.model
        self.task_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "task")
        if self.task_site >= 0:
            self.R_world_task = self.data.site_xmat[self.task_site].reshape(3, 3).copy()
            self.p_world_task = self.data.site_xpos[self.task_site].copy()
        else:
            # No task frame in the scene: the world origin, with the axes of the first arm's base.
            base = _id(m, mujoco.mjtObj.mjOBJ_SITE, f"{arms[0]}/base", "site") if arms else -1
            self.R_world_task = (
                self.data.site_xmat[base].reshape(3, 3).copy() if base >= 0 else np.eye(3)
            )
            self.p_world_task = np.zeros(3)
            log.info("scene %s has no 'task' site: task frame = world origin, axes of %s/base",
                     self.path.name, arms[0] if arms else "world")
        self.arms: dict[str, ArmHandle] = {p: self._resolve_arm(p) for p in arms}
        self.pot_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "pot")
        self.pot_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pot")
        self.pot_mocap = int(m.body_mocapid[self.pot_body]) if self.pot_body >= 0 else -1
        self.grasp_sites = {p: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"pot/grasp_{p}") for p in arms}
        self.grasp_eqs = {p: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"grasp_{p}") for p in arms}
        self.coupled = self.pot_body >= 0 and all(e >= 0 for e in self.grasp_eqs.values())

    # ----------------------------------------------------------------- resolution
    def _resolve_arm(self, prefix: str) -> ArmHandle:
        m, d = self.model, self.data
        P = f"{prefix}/"
        joints = [_id(m, mujoco.mjtObj.mjOBJ_JOINT, P + n, "joint") for n in ("shoulder", "elbow")]
        acts = [_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, P + n, "actuator") for n in ("shoulder", "elbow")]
        sites = {n: _id(m, mujoco.mjtObj.mjOBJ_SITE, P + n, "site") for n in ("base", "elbow", "ee")}
        links = [_id(m, mujoco.mjtObj.mjOBJ_BODY, P + n, "body") for n in ("link1", "link2")]
        for j in joints:
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise SceneError(
                    f"joint {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)!r} must be a hinge"
                )
            if not np.allclose(np.abs(m.jnt_axis[j]), [0, 0, 1], atol=_TOL):
                raise SceneError(f"arm {prefix!r}: hinge axes must be the z axis of their link bodies")
        for a, j in zip(acts, joints):
            if m.actuator_trnid[a, 0] != j:
                raise SceneError(f"arm {prefix!r}: actuator {a} does not drive joint {j}")
        params = self._read_params(prefix, links, sites["ee"])
        R = d.site_xmat[sites["base"]].reshape(3, 3).copy()
        p = d.site_xpos[sites["base"]].copy()
        g_base = R.T @ m.opt.gravity
        R_task_base = self.R_world_task.T @ R
        if not np.allclose(R_task_base[2], [0, 0, 1], atol=1e-9):
            raise SceneError(f"arm {prefix!r} does not move in the plane of the 'task' site")
        o = self.R_world_task.T @ (p - self.p_world_task)
        heading = math.atan2(R_task_base[1, 0], R_task_base[0, 0])
        return ArmHandle(
            prefix=prefix,
            qpos=(int(m.jnt_qposadr[joints[0]]), int(m.jnt_qposadr[joints[1]])),
            dof=(int(m.jnt_dofadr[joints[0]]), int(m.jnt_dofadr[joints[1]])),
            actuators=(acts[0], acts[1]),
            sites=sites,
            params=params,
            p_world_base=p,
            R_world_base=R,
            gravity_base=g_base[:2].copy(),
            base_in_task=(float(o[0]), float(o[1]), heading),
        )

    def _read_params(self, prefix: str, links: list[int], ee_site: int) -> ArmParams:
        m = self.model
        values = {}
        for k, b in enumerate(links, start=1):
            ipos = m.body_ipos[b]
            if abs(ipos[1]) > _TOL:
                raise SceneError(f"arm {prefix!r}: centre of mass of link{k} must lie on the link x axis")
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, m.body_iquat[b])
            inertia = R.reshape(3, 3) @ np.diag(m.body_inertia[b]) @ R.reshape(3, 3).T
            values[f"m{k}"] = float(m.body_mass[b])
            values[f"lc{k}"] = float(ipos[0])
            values[f"I{k}"] = float(inertia[2, 2])
        pos2 = m.body_pos[links[1]]
        pos_ee = m.site_pos[ee_site]
        if abs(pos2[1]) > _TOL or abs(pos_ee[1]) > _TOL or m.site_bodyid[ee_site] != links[1]:
            raise SceneError(f"arm {prefix!r}: link2 and the ee site must lie on the link x axes")
        try:
            return ArmParams(l1=float(pos2[0]), l2=float(pos_ee[0]), **values)
        except ValueError as exc:
            raise SceneError(f"arm {prefix!r}: {exc}") from exc

    # ----------------------------------------------------------------- state access
    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        """Physics step [s]."""
        return float(self.model.opt.timestep)

    def joint_state(self, prefix: str) -> tuple[float, float, float, float]:
        """(q1, q2, q1_dot, q2_dot) of an arm [rad, rad/s]."""
        h = self.arms[prefix]
        qpos, qvel = self.data.qpos, self.data.qvel
        return qpos[h.qpos[0]], qpos[h.qpos[1]], qvel[h.dof[0]], qvel[h.dof[1]]

    def set_joint_state(self, prefix: str, q: NDArray[np.float64], q_dot: NDArray[np.float64]) -> None:
        """Set an arm's joint angles and rates."""
        h = self.arms[prefix]
        self.data.qpos[list(h.qpos)] = q
        self.data.qvel[list(h.dof)] = q_dot

    def set_torque(self, prefix: str, tau1: float, tau2: float) -> None:
        """Motor torques of an arm [N m] (held until the next call: zero-order hold)."""
        h = self.arms[prefix]
        ctrl = self.data.ctrl
        ctrl[h.actuators[0]] = tau1
        ctrl[h.actuators[1]] = tau2

    def forward(self) -> None:
        """Recompute positions and forces of the current state (mj_forward)."""
        mujoco.mj_forward(self.model, self.data)

    def step(self, n: int = 1) -> None:
        """Advance the physics ``n`` steps."""
        mujoco.mj_step(self.model, self.data, n)

    def site_in_task(self, site: int) -> NDArray[np.float64]:
        """Position of a site in the task frame, shape (2,), [m] (current kinematics)."""
        p = self.R_world_task.T @ (self.data.site_xpos[site] - self.p_world_task)
        return p[:2]

    def world_to_task(self, p_world: NDArray[np.float64]) -> NDArray[np.float64]:
        """World point(s), shape (..., 3), to task-frame planar coordinates, shape (..., 2)."""
        return ((np.asarray(p_world) - self.p_world_task) @ self.R_world_task)[..., :2]

    def task_to_world(self, p_task: NDArray[np.float64], offset: float = 0.0) -> NDArray[np.float64]:
        """Task-frame planar point(s), shape (..., 2), to world points, shape (..., 3)."""
        p = np.asarray(p_task, dtype=float)
        p3 = np.concatenate([p, np.full(p.shape[:-1] + (1,), offset)], axis=-1)
        return self.p_world_task + p3 @ self.R_world_task.T

    # ----------------------------------------------------------------- the pot
    @property
    def has_pot(self) -> bool:
        """Whether the scene has a pot body."""
        return self.pot_body >= 0

    def place_lumped_pot(self, left: str, right: str) -> None:
        """Lumped variant: put the (visual, mocap) pot midway between the two end effectors."""
        if self.pot_mocap < 0:
            return
        d = self.data
        a = d.site_xpos[self.arms[left].sites["ee"]]
        b = d.site_xpos[self.arms[right].sites["ee"]]
        d.mocap_pos[self.pot_mocap] = 0.5 * (a + b)
        u = self.R_world_task.T @ (b - a)
        yaw = math.atan2(u[1], u[0])
        q_task = np.zeros(4)
        mujoco.mju_mat2Quat(q_task, self.R_world_task.flatten())
        q_yaw = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        out = np.zeros(4)
        mujoco.mju_mulQuat(out, q_task, q_yaw)
        d.mocap_quat[self.pot_mocap] = out

    def grasp_forces(self) -> dict[str, NDArray[np.float64]]:
        """Coupled variant: force of each grasp on the pot in the task frame, shape (2,), [N].

        Read from the connect constraints' forces of the last step (mjData.efc_force).
        """
        d = self.data
        out = {}
        eq_rows = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        for prefix, eq in self.grasp_eqs.items():
            if eq < 0:
                continue
            rows = np.flatnonzero(eq_rows & (d.efc_id == eq))
            f_world = d.efc_force[rows] if rows.size == 3 else np.zeros(3)
            out[prefix] = (self.R_world_task.T @ f_world)[:2]
        return out
