"""Build an experiment from its config: scene, sensors, base poses, arms, estimators, link.

Everything that can be checked is checked here, before the first simulation step: the scene and
its named elements, reachability and singularity margins of every trajectory, the initial state.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.config import ArmConfig, EncoderConfig, ExperimentConfig, schedule
from visionsync.config.kinds import SensorKind, estimator_kind, sensor_kinds
from visionsync.config.sensors import SensorEntry
from visionsync.control.adaptation import FixedParameters, GradientAdaptation
from visionsync.control.controller import ArmController
from visionsync.control.coupling import CrossCoupling, NoCoupling
from visionsync.control.link import Link
from visionsync.control.robust import NoRobust, SaturationRobust, SignRobust
from visionsync.control.surface import JointSurface, TaskSurface
from visionsync.delay import DelayModel, component_rng
from visionsync.dynamics.arm import PlanarKinematics
from visionsync.dynamics.regressor import regressor_model
from visionsync.errors import SceneError, TrajectoryError
from visionsync.estimation.base import PassThrough
from visionsync.experiment.parts import ArmSetup, Experiment
from visionsync.gains import mat2
from visionsync.geometry.base_pose import BasePose
from visionsync.kinds.base import ArmFacts, BuildContext, Placed, SensorGroup, SensorSetup, Sources
from visionsync.kinds.camera import task_pose, world_pose
from visionsync.kinds.joint import resolution
from visionsync.sim.scene import ArmHandle, Scene
from visionsync.sim.view import SimView
from visionsync.trajectories import Cubic, GraspPoint, Sinusoid, Trajectory, check_task_trajectory

__all__ = ["ArmSetup", "SensorSetup", "Experiment", "build_experiment", "object_trajectory",
           "hand_measured_base"]

log = logging.getLogger(__name__)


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


def _plan(arm: ArmConfig, cfg: ExperimentConfig, h: ArmHandle, base_in_task: tuple[float, float, float]
          ) -> tuple[PlanarKinematics, Trajectory, float, NDArray[np.float64], JointSurface | TaskSurface]:
    """The arm's path planned from ``base_in_task``, checked (reachable, away from the singular
    configurations): its kinematics, trajectory, elbow sign, start on the path (IK) and surface."""
    c = cfg.controller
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
        return kin, traj, sign, start, TaskSurface(traj, kin.l1, kin.l2, c.singularity_margin)
    p = traj.evaluate(0.0)
    start = np.array(p[:2]) + offset
    return kin, traj, math.copysign(1.0, start[1]), start, JointSurface(traj)


def _check_start(arm: ArmConfig, cfg: ExperimentConfig, q0: NDArray[np.float64]) -> None:
    if cfg.controller.space == "task" and abs(math.sin(q0[1])) < cfg.controller.singularity_margin:
        raise TrajectoryError(
            f"arm {arm.name!r}: initial configuration q = {np.degrees(q0).round(3).tolist()} deg "
            f"is within the singularity margin"
        )


def _start(arm: ArmConfig, cfg: ExperimentConfig, h: ArmHandle
           ) -> tuple[NDArray[np.float64], PlanarKinematics]:
    """Where the task puts the arm at the start: its path's start planned from the true base."""
    kin, _, _, start, _ = _plan(arm, cfg, h, h.base_in_task)
    _check_start(arm, cfg, start)
    return start, kin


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
    kin, traj, sign, start, surface = _plan(arm, cfg, h, base_in_task)
    q0 = start if q0 is None else q0
    _check_start(arm, cfg, q0)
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

    In order, once each: the scene, with the arms at rest on their paths' start as the task
    defines it (planned from the true bases) → the sensors, by kind (:mod:`visionsync.kinds`) →
    the base poses each arm believes: measured by the sensors that can where the estimator asks
    for them (the cameras' start-up frames; ``estimator.base_bias``: no), else hand-measured (the
    truth plus ``base_error``) → the arms, each controller planning its path from the base it
    believes → the estimators, by kind, told what the sensors measure → the link.

    Raises:
        SceneError, TrajectoryError, ConfigError: with a one-line message.
    """
    names = tuple(a.name for a in cfg.arms)
    scene = Scene(cfg.scene, names, timestep=cfg.timing.physics_dt)
    estimator = estimator_kind(cfg.estimator.kind)
    estimator.prepare(cfg, scene)  # what it needs of the scene, before any sensor is built
    placed = _place(cfg, scene)
    view = SimView(scene)
    ctx = BuildContext(cfg, scene, view, names, placed, estimator.measures_bases(cfg))
    groups: list[SensorGroup] = []
    try:
        for kind, entries in _by_kind(cfg):
            groups.append(kind.build(entries, ctx))
        bases, in_task, by_sensors = _believed_bases(ctx, groups)
        arms = [_arm(a, cfg, scene.arms[a.name], in_task[a.name], q0=placed[a.name].q0) for a in cfg.arms]
        if by_sensors:
            for a in arms:
                _log_base_error(a, a.base_in_task)
        sources = _sources(cfg, groups)
        for i, a in enumerate(arms):
            facts = ArmFacts(a.config.name, i, a.kinematics, a.q0, bases[a.config.name], a.handle)
            a.estimator = estimator.build(ctx, facts, sources)
        for g in groups:
            g.seed([a.estimator for a in arms], estimator.correlated_errors(cfg))
    except BaseException:
        for g in groups:
            g.close()
        raise
    sensors = [s for g in groups for s in g.setups]
    exp = Experiment(cfg, scene, arms, _link(cfg, names), object_trajectory(cfg), view, schedule(cfg),
                     sensors)
    exp.resources.extend(ctx.resources)
    exp.actors.extend(ctx.actors)
    return exp


def _place(cfg: ExperimentConfig, scene: Scene) -> dict[str, Placed]:
    """Every arm at rest on its path's start as the task defines it (its path planned from the
    true base), the pot at the path's start; the scene's state forwarded."""
    placed = {}
    for arm_cfg in cfg.arms:
        h = scene.arms[arm_cfg.name]
        q0, kin = _start(arm_cfg, cfg, h)
        scene.set_joint_state(arm_cfg.name, q0, np.asarray(arm_cfg.q_dot0, dtype=float))
        placed[arm_cfg.name] = Placed(q0, kin)
    path = object_trajectory(cfg)
    if scene.coupled:
        if path is None:
            raise SceneError(f"scene {scene.path.name!r} holds a pot: the config needs an [object] table")
        _place_pot(scene, path)
    mujoco.mj_forward(scene.model, scene.data)
    return placed


def _by_kind(cfg: ExperimentConfig) -> list[tuple[SensorKind, list[SensorEntry]]]:
    """The ``[[sensors]]`` entries by kind: the joint sensors' first (their measurements reach the
    estimators first at a common tick), then the points', each kind's in the list's order."""
    kinds = sensor_kinds()
    out = [(k, [s for s in cfg.sensors if s.kind == k.name]) for k in kinds.values()]
    out = [(k, e) for k, e in out if e]
    return sorted(out, key=lambda ke: ke[0].measures != "joint")


def _believed_bases(ctx: BuildContext, groups: Sequence[SensorGroup]
                    ) -> tuple[dict[str, BasePose], dict[str, tuple[float, float, float]], bool]:
    """The base pose each arm believes, in the world and in the task frame (x0, y0, heading), and
    whether sensors measured it: the first that a group of sensors measures where the estimator
    asks for measured bases, else the hand-measured one."""
    scene = ctx.scene
    if ctx.measure_bases:
        for g in groups:
            measured = g.base_poses(ctx)
            if measured is not None:
                return measured, {n: task_pose(scene, p) for n, p in measured.items()}, True
    in_task = {a.name: hand_measured_base(scene.arms[a.name], a) for a in ctx.config.arms}
    return {n: world_pose(scene, b) for n, b in in_task.items()}, in_task, False


def _sources(cfg: ExperimentConfig, groups: Sequence[SensorGroup]) -> Sources:
    """What the estimators are told of the sensors."""
    res = next((g.resolution for g in groups if g.resolution is not None),
               resolution(EncoderConfig().counts_per_rev))
    return Sources("joint" in cfg.measures, res, tuple(p for g in groups for p in g.points))


def _link(cfg: ExperimentConfig, names: tuple[str, ...]) -> Link:
    lk = cfg.link
    link_model = DelayModel(lk.delay, lk.jitter, lk.jitter_sigma, lk.loss, lk.burst_loss, lk.p_good_bad,
                            lk.p_bad_good)
    rngs = {n: component_rng(cfg.seed, f"link/{n}") for n in names} if link_model.random else None
    return Link(names, link_model, rngs, lk.missing)


def _log_base_error(a: ArmSetup, believed: tuple[float, float, float]) -> None:
    x0, y0, h = a.handle.base_in_task
    err: NDArray[np.float64] = np.array([believed[0] - x0, believed[1] - y0])
    log.info("arm %r: base by vision off by %.3f mm, %.4f deg", a.config.name, 1e3 * float(np.hypot(*err)),
             math.degrees(believed[2] - h))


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
