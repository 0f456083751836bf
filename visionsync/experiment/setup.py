"""Build an experiment from its config: plant, trajectories, sensors, estimators, controllers, link.

Everything that can be checked is checked here, before the first simulation step: the scene and
its named elements, reachability and singularity margins of every trajectory, the initial state.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.config import ArmConfig, EncoderConfig, ExperimentConfig, schedule
from visionsync.control.adaptation import FixedParameters, GradientAdaptation
from visionsync.control.controller import ArmController
from visionsync.control.coupling import CrossCoupling, NoCoupling
from visionsync.control.link import Link
from visionsync.control.robust import NoRobust, SaturationRobust, SignRobust
from visionsync.control.surface import JointSurface, TaskSurface
from visionsync.delay import DelayLine, DelayModel, component_rng
from visionsync.dynamics.arm import PlanarKinematics
from visionsync.dynamics.regressor import regressor_model
from visionsync.errors import SceneError, TrajectoryError
from visionsync.estimation.base import PassThrough
from visionsync.experiment.camera_loop import wire_cameras
from visionsync.experiment.parts import ArmSetup, Experiment, SensorSetup
from visionsync.gains import mat2
from visionsync.measurements import Measurement
from visionsync.sensors.joint import EncoderSensor, IdealSensor, Sensor
from visionsync.sim.scene import ArmHandle, Scene
from visionsync.sim.view import SimView
from visionsync.trajectories import Cubic, GraspPoint, Sinusoid, Trajectory, check_task_trajectory

__all__ = ["ArmSetup", "SensorSetup", "Experiment", "build_experiment", "object_trajectory"]


def object_trajectory(cfg: ExperimentConfig) -> Trajectory | None:
    """The carried object's path in the task frame (eq. 5.1), if the config has one."""
    if cfg.object is None:
        return None
    o = cfg.object
    return Cubic((o.start[0], o.start[1]), (o.end[0], o.end[1]), o.t_f)


def _trajectory(
    arm: ArmConfig, cfg: ExperimentConfig, base_in_task: tuple[float, float, float]
) -> Trajectory:
    """The arm's desired trajectory; a grasp path is placed from the *believed* base pose."""
    tr = arm.trajectory
    joint = cfg.controller.space == "joint"
    if tr.kind == "sinusoid":
        scale = math.pi / 180.0 if joint else 1.0
        offset = tr.offset or (0.0, 0.0)
        return Sinusoid(
            (tr.amplitude[0] * scale, tr.amplitude[1] * scale),
            tr.omega,
            tr.phase,
            (offset[0] * scale, offset[1] * scale),
        )
    if tr.kind == "cubic":
        if joint:
            s = math.pi / 180.0
            return Cubic((tr.start[0] * s, tr.start[1] * s), (tr.end[0] * s, tr.end[1] * s), tr.t_f)
        return Cubic((tr.start[0], tr.start[1]), (tr.end[0], tr.end[1]), tr.t_f)
    path = object_trajectory(cfg)
    assert path is not None  # checked by the config
    x0, y0, heading = base_in_task
    return GraspPoint(path, (tr.grasp[0], tr.grasp[1]), (x0, y0), heading)


def hand_measured_base(handle: ArmHandle, arm: ArmConfig) -> tuple[float, float, float]:
    """The base pose in the task frame as measured by hand: the truth plus ``arm.base_error``
    (x [m], y [m], heading [deg])."""
    if not any(arm.base_error):
        return handle.base_in_task
    x0, y0, h = handle.base_in_task
    dx, dy, dh = arm.base_error
    return (x0 + dx, y0 + dy, h + math.radians(dh))


def _arm(
    arm: ArmConfig,
    cfg: ExperimentConfig,
    h: ArmHandle,
    base_in_task: tuple[float, float, float],
    q0: NDArray[np.float64] | None = None,
) -> ArmSetup:
    """One arm wired on the believed base pose; ``q0`` None: start on the trajectory (IK)."""
    c = cfg.controller
    lam, k_d = mat2(c.lam, "controller.lambda"), mat2(c.k_d, "controller.k_d")
    kin = PlanarKinematics(h.params.l1, h.params.l2)
    traj = _trajectory(arm, cfg, base_in_task)
    offset = np.radians(arm.q0_offset_deg)
    if c.space == "task":
        sign = check_task_trajectory(
            traj,
            kin,
            arm=arm.name,
            elbow=arm.elbow,
            duration=cfg.duration,
            min_abs_sin_q2=c.singularity_margin,
        )
        p = traj.evaluate(0.0)
        start = kin.ik(np.array(p[:2]), sign) + offset
        surface: JointSurface | TaskSurface = TaskSurface(traj, kin.l1, kin.l2, c.singularity_margin)
    else:
        p = traj.evaluate(0.0)
        start = np.array(p[:2]) + offset
        sign = math.copysign(1.0, start[1])
        surface = JointSurface(traj)
    q0 = start if q0 is None else q0
    if c.space == "task" and abs(math.sin(q0[1])) < c.singularity_margin:
        raise TrajectoryError(
            f"arm {arm.name!r}: initial configuration q = {np.degrees(q0).round(3).tolist()} deg "
            f"is within the singularity margin"
        )
    model = regressor_model(c.model, h.gravity_base)
    ad = c.adaptation
    if ad.law == "gradient":
        adaptation: FixedParameters | GradientAdaptation = GradientAdaptation(
            ad.gamma, ad.theta_hat0, ad.dead_zone, ad.theta_min or None, ad.theta_max or None
        )
    else:
        adaptation = FixedParameters(ad.theta_hat0)
    r = c.robust
    robust = (
        NoRobust()
        if r.kind == "none"
        else SignRobust((r.k[0], r.k[1]))
        if r.kind == "sign"
        else SaturationRobust((r.k[0], r.k[1]), (r.phi[0], r.phi[1]))
    )
    coupling = (
        CrossCoupling(c.coupling.k_eps, c.coupling.beta, c.coupling.antiwindup, c.coupling.leak,
                      c.coupling.eps_int_max) if c.coupling.kind == "cross" else NoCoupling()
    )
    controller = ArmController(
        arm.name, surface, lam, k_d, model, adaptation, robust, coupling, heading=base_in_task[2]
    )
    return ArmSetup(
        arm, h, kin, traj, sign, q0, np.asarray(arm.q_dot0, dtype=float), PassThrough(), controller, model,
        base_in_task,
    )


def build_experiment(cfg: ExperimentConfig) -> Experiment:
    """Load the scene, check every trajectory and wire sensors, estimators and controllers; no
    step is taken.

    The arms start at rest on their paths' start as the task defines it; each controller plans
    its path from the base pose it believes: the hand-measured one (the truth plus
    ``base_error``) for joint feedback and ``fused``, the one the cameras measure at start-up for
    ``vision`` and ``vision_only``.

    Raises:
        SceneError, TrajectoryError, ConfigError: with a one-line message.
    """
    plant = Scene(cfg.scene, tuple(a.name for a in cfg.arms), timestep=cfg.timing.physics_dt)
    arms: list[ArmSetup] = []
    for arm_cfg in cfg.arms:
        h = plant.arms[arm_cfg.name]
        believed = hand_measured_base(h, arm_cfg)
        # The arm is placed on its path's start as the task defines it (the true base); its
        # controller plans from the base it believes.
        q0 = None if believed == h.base_in_task else _arm(arm_cfg, cfg, h, h.base_in_task).q0
        arms.append(_arm(arm_cfg, cfg, h, believed, q0=q0))
    for a in arms:
        plant.set_joint_state(a.config.name, a.q0, a.q_dot0)
    path = object_trajectory(cfg)
    if plant.coupled:
        if path is None:
            raise SceneError(f"scene {plant.path.name!r} holds a pot: the config needs an [object] table")
        _place_pot(plant, path)
    mujoco.mj_forward(plant.model, plant.data)
    names = tuple(a.config.name for a in arms)
    lk = cfg.link
    link_model = DelayModel(lk.delay, lk.jitter, lk.jitter_sigma, lk.loss, lk.burst_loss, lk.p_good_bad,
                            lk.p_bad_good)
    rngs = {n: component_rng(cfg.seed, f"link/{n}") for n in names} if link_model.random else None
    link = Link(names, link_model, rngs, lk.missing)
    view = SimView(plant)
    sched = schedule(cfg)
    sensors = _joint_sensors(cfg, view, names)
    exp = Experiment(cfg, plant, arms, link, path, view, sched, sensors)
    if cfg.has_cameras:
        wire_cameras(exp, _arm)
    return exp


def _stamp(m: Measurement) -> float:
    return m.t


def _joint_sensors(cfg: ExperimentConfig, view: SimView, names: tuple[str, ...]) -> list[SensorSetup]:
    """One joint sensor per arm (none without a joint sensor in ``[[sensors]]``), sampling on its
    ticks of the schedule."""
    js = cfg.joint_sensor
    if js is None:
        return []
    period = js.period or cfg.timing.control_dt
    out = []
    for i, name in enumerate(names):
        sname = f"{js.kind}/{name}"
        sensor: Sensor = (
            EncoderSensor(sname, name, view, js.counts_per_rev, js.velocity_cutoff_hz, period,
                          js.phase, js.latency)
            if isinstance(js, EncoderConfig)
            else IdealSensor(sname, name, view, period, js.phase, js.latency)
        )
        out.append(SensorSetup(js.key, sensor, DelayLine(DelayModel(js.latency), _stamp), (i,)))
    return out


def _place_pot(plant: Scene, path: Trajectory) -> None:
    """Coupled scenes: put the pot's planar joints so that its centre is at the path's start."""
    m, d = plant.model, plant.data
    mujoco.mj_kinematics(m, d)
    current = plant.site_in_task(plant.pot_site)
    start = np.array(path.evaluate(0.0)[:2])
    for axis, name in enumerate(("pot_x", "pot_y")):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0:
            raise SceneError("coupled pot scene needs slide joints 'pot_x' and 'pot_y'")
        d.qpos[m.jnt_qposadr[j]] += start[axis] - current[axis]
