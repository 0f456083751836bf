"""The camera loop of an experiment: cameras as sensors, base poses by vision, Kalman estimators.

Wired by :func:`~visionsync.experiment.setup.build_experiment` when ``[[sensors]]`` holds a
camera (the modes ``vision``, ``vision_only``, ``fused``):

1. one :class:`~visionsync.sensors.camera.CameraSensor` per camera entry, on its own
   ticks of the schedule (plus its exposure's sub-frames), its measurements late by its latency
   (fixed + jitter, frame loss) through a delay line to every arm's estimator;
2. without ``estimator.base_bias`` (``vision``, ``vision_only``): the bases measured by the cameras
   at start-up (base marker and the arm markers at the known start-up joint angles), each arm's
   path re-planned from that pose; with it (``fused``): the hand-measured pose, whose error the
   filter estimates as a bias;
3. one :class:`~visionsync.estimation.arm.CameraArmEstimator` per arm, its point filters built
   from ``[estimator]`` (``kind = "dynamics"``: one
   :class:`~visionsync.estimation.dynamics.DynamicsKalman` of the arm's joint state instead, its
   nominal model the scene's arm table, :func:`nominal_arm_model`);
4. an ``[occluder]`` as a scene actor, moved every control tick.
"""

from __future__ import annotations

import dataclasses as dc
import logging
import math
from collections.abc import Callable, Sequence
from typing import Any, Literal

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.calibration.error_model import CameraErrorModel
from visionsync.config import ExperimentConfig, LoopCameraConfig, subframe_offsets
from visionsync.delay import DelayLine, DelayModel, component_rng
from visionsync.dynamics.arm import ArmParams
from visionsync.dynamics.transition import NominalModel, nominal_model
from visionsync.errors import CalibrationError, ConfigError
from visionsync.estimation.arm import CameraArmEstimator
from visionsync.estimation.baseline import FiniteDifferenceLowPass
from visionsync.estimation.dynamics import DynamicsKalman
from visionsync.estimation.dynamics_arm import DynamicsArmEstimator
from visionsync.estimation.fused import FusedKalman
from visionsync.estimation.kalman import PointFilter, PointKalman
from visionsync.experiment.parts import ArmSetup, Experiment, SensorSetup
from visionsync.geometry.base_pose import BasePose
from visionsync.measurements import Measurement, PointMeasurement
from visionsync.sim.scene import Scene

__all__ = ["wire_cameras", "camera_sensor_setups", "point_filter_factory", "dynamics_filter",
           "nominal_arm_model", "task_pose", "world_pose"]

log = logging.getLogger(__name__)

RewireArm = Callable[..., ArmSetup]


def _stamp(m: Measurement) -> float:
    return m.t


def point_filter_factory(cfg: ExperimentConfig, sigma_enc: float) -> Callable[[], PointFilter]:
    """The point filter of ``[estimator]`` for the feedback mode (``sigma_enc``: the encoder
    kinematics' 1-σ position noise [m], for ``fused``)."""
    e = cfg.estimator
    sigma, gate, robust = e.constant_sigma, _gate(cfg), e.outliers
    if e.kind == "finite_difference":
        return lambda: FiniteDifferenceLowPass(f_c=e.cutoff_hz, max_coast=e.max_coast)
    if cfg.estimator.base_bias:
        return lambda: FusedKalman(q=e.q, q_bias=e.q_bias, sigma_enc=sigma_enc, sigma=sigma, window=e.window,
                                   max_coast=e.max_coast, gate=gate, robust=robust)
    return lambda: PointKalman(e.model, q=e.q, sigma=sigma, window=e.window, max_coast=e.max_coast,
                               gate=gate, robust=robust)


def _gate(cfg: ExperimentConfig) -> float | None:
    """The chi-square probability of the estimators' gate (None: none, ``gate = 1``)."""
    g = cfg.estimator.gate
    return None if g >= 1.0 else g


def nominal_arm_model(cfg: ExperimentConfig, plant: Scene, arm: str) -> NominalModel:
    """What a dynamics estimator believes of ``arm``: the scene's arm table (the parameters the
    scene was generated from, :data:`~visionsync.sim.scenes.SCENES`) with ``estimator.model_error``
    on every inertial parameter, and the gravity of the arm's plane when ``estimator.gravity``.

    Raises:
        ConfigError: the scene has no arm table (a hand-written MJCF), or none for ``arm``.
    """
    from visionsync.sim.scenes import POT_MASS, SCENE_DIR, SCENES

    name = cfg.scene
    if name not in SCENES and plant.path.resolve().parent == SCENE_DIR.resolve():
        name = plant.path.stem  # a shipped scene given by its path
    table = {a.prefix: a.params for a in SCENES[name].arms} if name in SCENES else {}
    if arm not in table:
        with_tables = ", ".join(sorted(SCENES))
        raise ConfigError(
            f"estimator.kind 'dynamics' needs a nominal dynamics table for arm {arm!r}; scene "
            f"{cfg.scene!r} has none (scenes with one: {with_tables})"
        )
    h = plant.arms[arm]
    gravity = (float(h.gravity_base[0]), float(h.gravity_base[1])) if cfg.estimator.gravity else (0.0, 0.0)
    params = table[arm]
    if name in SCENES and SCENES[name].pot == "coupled":  # the arm holds its share of the pot
        params = carrying(params, POT_MASS / len(SCENES[name].arms))
    return nominal_model(params, gravity, cfg.estimator.model_error)


def carrying(params: ArmParams, mass: float) -> ArmParams:
    """``params`` with a point ``mass`` [kg] held at the end effector: link 2's mass, centre of
    mass and inertia about it (parallel axes)."""
    m2 = params.m2 + mass
    lc2 = (params.m2 * params.lc2 + mass * params.l2) / m2
    I2 = params.I2 + params.m2 * (lc2 - params.lc2) ** 2 + mass * (params.l2 - lc2) ** 2
    return dc.replace(params, m2=m2, lc2=lc2, I2=I2)


def dynamics_filter(cfg: ExperimentConfig, model: NominalModel, q0: tuple[float, float],
                    sigma_enc: float, slots: Sequence[tuple[str, int]] = ()) -> DynamicsKalman:
    """The joint-state filter of ``[estimator]`` for one arm starting at rest at ``q0`` [rad]
    (``sigma_enc``: the encoder angle's 1-σ [rad]); a camera point beyond ``estimator.gate`` is
    weighted down (``estimator.robust``, :class:`~visionsync.estimation.dynamics.DynamicsKalman`);
    with ``estimator.error_states`` the correlated part of each camera point of ``slots``
    ((camera, 0 elbow or 1 end effector)) is a state of the filter."""
    e = cfg.estimator
    return DynamicsKalman(
        model, q_torque=e.q_torque, q0=q0, d0_sigma=e.torque_sigma0, bias=cfg.estimator.base_bias,
        q_bias=e.q_bias, sigma=e.constant_sigma, sigma_enc=sigma_enc, window=e.window,
        max_coast=e.max_coast, encoder_period=e.encoder_period, gate=_gate(cfg), robust=e.outliers,
        error_slots=slots if e.error_states else (),
    )


def world_pose(plant: Scene, base_in_task: tuple[float, float, float]) -> BasePose:
    """A base pose given in the task frame (x0, y0, heading) as a world pose."""
    x0, y0, h = base_in_task
    c, s = math.cos(h), math.sin(h)
    R_task_base = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = plant.R_world_task @ R_task_base
    p = plant.p_world_task + plant.R_world_task @ np.array([x0, y0, 0.0])
    return BasePose(R, p)


def task_pose(plant: Scene, pose: BasePose) -> tuple[float, float, float]:
    """A world base pose as (x0, y0, heading) in the task frame (its z along the task's)."""
    R_task_base = plant.R_world_task.T @ np.asarray(pose.R_world_base)
    o = plant.R_world_task.T @ (np.asarray(pose.p_world_base) - plant.p_world_task)
    return float(o[0]), float(o[1]), math.atan2(R_task_base[1, 0], R_task_base[0, 0])


class _Exposure:
    """A camera's sub-frame tick: renders into the exposure, measures nothing."""

    def __init__(self, camera: Any, k: int) -> None:
        self.camera = camera
        self.name = f"{camera.name}#{k}"
        self.period, self.phase, self.latency = camera.period, camera.phase, 0.0

    def sample(self, t: float, view: Any) -> Sequence[Measurement]:
        out: Sequence[Measurement] = self.camera.expose(t, view)
        return out


def _cameras(exp: Experiment) -> list[Any]:
    from visionsync.sensors.camera import CameraSensor
    from visionsync.sensors.fast_camera import FastCameraSensor

    cfg = exp.config
    out: list[Any] = []
    for i, cam in enumerate(cfg.cameras):
        try:
            model, source = camera_error_model(cfg, cam, exp.scene.path)
            if cam.sensing == "fast":
                assert model is not None
                sensor: Any = FastCameraSensor(cam, exp.view, model, scene=cfg.scene, seed=cfg.seed,
                                               sigma_source=source)
            else:
                sensor = CameraSensor(cam, exp.view, scene=cfg.scene, seed=cfg.seed,
                                      error_model=model if source == "measured" else None)
        except BaseException:
            for s in out:
                s.close()
            raise
        sensor.index = i
        out.append(sensor)
    return out


def camera_error_model(cfg: ExperimentConfig, cam: LoopCameraConfig, scene_path: Any
                       ) -> tuple[CameraErrorModel | None, Literal["measured", "pipeline"]]:
    """A loop camera's measured error model and what its measurements' ``sigma`` is.

    The model is needed by fast sensing (its draws) and by ``estimator.R = "measured"``; with
    ``"auto"`` it is used where the camera has one for its setup and its pixel noise, else the
    pipeline's expected error is, with one line saying why. The ``sigma`` is the model's
    (``"measured"``) for ``R`` ``"auto"`` or ``"measured"`` with a model, else the pipeline's.

    Raises:
        CalibrationError: a model that is needed and missing (how to measure it), malformed,
            stale, or short of the camera's pixel noise.
    """
    R = cfg.estimator.R
    wanted = R in ("auto", "measured")
    needed = cam.sensing == "fast" or R == "measured"
    if not (wanted or needed):
        return None, "pipeline"
    from visionsync.calibration.error_model import describe_setup, find_error_model, setup_of

    try:
        model = find_error_model(scene_path, cam.name, setup_of(cam), required=needed)
    except CalibrationError as exc:
        raise CalibrationError(f"{cam.where}: {exc}") from None
    if model is not None and not needed and cam.pixel_noise > model.max_noise:
        log.warning("%s: its error model reaches %g grey levels of pixel noise, not %g: R is the pipeline's "
                    "expected error", cam.where, model.max_noise, cam.pixel_noise)
        return None, "pipeline"
    if model is None:
        log.info("%s: no measured error model for %s; R is the pipeline's expected error", cam.where,
                 describe_setup(setup_of(cam)))
        return None, "pipeline"
    return model, "measured" if wanted else "pipeline"


def _arrival_stamp(m: Measurement, t: float) -> Measurement:
    return m._replace(t=t)


def _line(cfg: ExperimentConfig, cam: LoopCameraConfig) -> DelayLine[Measurement]:
    """Capture -> arrival of a camera's measurements; ``estimator.compensate_latency = false``
    stamps them at arrival (the estimators then take a late frame for a current one)."""
    model = DelayModel(cam.latency, jitter=cam.jitter, loss=cam.frame_loss)
    rng = component_rng(cfg.seed, f"camera/{cam.name}/line") if model.random else None
    restamp = None if cfg.estimator.compensate_latency else _arrival_stamp
    return DelayLine(model, _stamp, rng, restamp)


def wire_cameras(exp: Experiment, rewire_arm: RewireArm) -> None:
    """Add the cameras, base poses and estimators of a camera mode to ``exp`` (see the module)."""
    from visionsync.sensors.camera import check_initial_visibility, startup_observations, vision_base_poses

    cfg, plant = exp.config, exp.scene
    mode = cfg.feedback.kind
    models = ({a.config.name: nominal_arm_model(cfg, plant, a.config.name) for a in exp.arms}
              if cfg.estimator.kind == "dynamics" else {})  # checked before any camera renders
    cameras = _cameras(exp)
    exp.resources.extend(cameras)
    try:
        names = [a.config.name for a in exp.arms]
        bias = cfg.estimator.base_bias
        points = ("ee",) if bias else ("base", "elbow", "ee")
        needed = [f"{n}/{p}" for n in names for p in points]
        if cfg.occluder is not None:  # an occluder that is in place at t = 0 is in the start-up frame
            from visionsync.sim.occluder import Occluder

            occluder = Occluder(plant, cfg.occluder)
            occluder.update(plant.data.time)
            exp.actors.append(occluder.update)
        # One start-up frame per camera serves the visibility check, the bases and the estimators.
        startup = startup_observations(cameras, exp.view)
        check_initial_visibility(cameras, exp.view, needed, observations=startup)
        if bias:
            bases = {a.config.name: world_pose(plant, a.base_in_task) for a in exp.arms}
        else:
            q0 = {a.config.name: (float(a.q0[0]), float(a.q0[1])) for a in exp.arms}
            kin = {a.config.name: (a.kinematics.l1, a.kinematics.l2) for a in exp.arms}
            bases = vision_base_poses(cameras, exp.view, names, q0, kin, observations=startup)
            if cfg.estimator.base_survey > 1:
                bases = survey_bases(exp, cameras, q0, kin, bases, cfg.estimator.base_survey)
            for i, a in enumerate(exp.arms):  # re-plan each path from the measured base
                believed = task_pose(plant, bases[a.config.name])
                exp.arms[i] = rewire_arm(a.config, cfg, a.handle, believed, q0=a.q0)
                _log_base_error(a, believed)
        res = 2.0 * math.pi / cfg.feedback.counts_per_rev
        for i, a in enumerate(exp.arms):
            name, base = a.config.name, bases[a.config.name]
            if models:
                which = (0, 1) if mode == "vision_only" else (1,)
                slots = [(c.name, w) for c in cameras if c.error_model is not None for w in which]
                joint = dynamics_filter(cfg, models[name], (float(a.q0[0]), float(a.q0[1])),
                                        sigma_enc=res / math.sqrt(12.0), slots=slots)
                joint.nis_arm = i  # its rows of the nis and estimates streams; an estimate every 10 ms
                joint.estimate_every = max(1, round(0.01 / cfg.timing.control_dt))
                seen: tuple[str, ...] = ("elbow", "ee") if mode == "vision_only" else ("ee",)
                a.estimator = DynamicsArmEstimator(name, base, joint, points=seen,
                                                   encoders=mode != "vision_only",
                                                   fallback=cfg.estimator.fallback)
                continue
            reach = a.kinematics.l1 + a.kinematics.l2
            factory = point_filter_factory(cfg, sigma_enc=max(reach * res / math.sqrt(12.0), 1e-7))
            a.estimator = CameraArmEstimator(
                name, base, factory, mode, fallback=cfg.estimator.fallback, kinematics=a.kinematics,
                velocity=cfg.estimator.velocity if mode == "vision" else "filter",
            )
        _seed_with_startup_frames(cameras, exp, startup)
        everyone = tuple(range(len(exp.arms)))
        for cam_cfg, cam in zip(cfg.cameras, cameras):
            exp.sensors.extend(camera_sensor_setups(cam_cfg, cam, _line(cfg, cam_cfg), everyone))
    except BaseException:
        exp.close()
        raise


def camera_sensor_setups(cam_cfg: LoopCameraConfig, camera: Any, line: DelayLine[Measurement],
                         arms: tuple[int, ...]) -> list[SensorSetup]:
    """A camera on the run's schedule: its frames, through ``line`` to the estimators of ``arms``,
    and one sub-frame tick per earlier render of its exposure (measuring nothing)."""
    out = [SensorSetup(cam_cfg.key, camera, line, arms)]
    for k, _ in enumerate(subframe_offsets(cam_cfg)):
        ideal: DelayLine[Measurement] = DelayLine(DelayModel(), _stamp)
        out.append(SensorSetup(cam_cfg.subframe_key(k), _Exposure(camera, k), ideal, ()))
    return out


#: Half the width of a base survey's grid of joint configurations about the start-up pose [rad].
SURVEY_SPAN = 0.3


def survey_configurations(q0: tuple[float, float], n: int) -> list[tuple[float, float]]:
    """The ``n`` joint configurations of a base survey (a square grid, ``SURVEY_SPAN`` each side of
    ``q0`` in q1 and q2; ``q0`` itself for 1) [rad]."""
    k = math.isqrt(n)
    offsets = np.linspace(-SURVEY_SPAN, SURVEY_SPAN, k) if k > 1 else np.zeros(1)
    return [(q0[0] + float(a), q0[1] + float(b)) for a in offsets for b in offsets]


def survey_bases(exp: Experiment, cameras: Sequence[Any], q0: dict[str, tuple[float, float]],
                 kin: dict[str, tuple[float, float]], initial: dict[str, BasePose], n: int
                 ) -> dict[str, BasePose]:
    """The bases from a start-up survey: each arm put at ``n`` known joint configurations about its
    start-up pose (:func:`survey_configurations`), one frame of every camera at each, the base pose
    fitted to every base, elbow and end-effector marker seen
    (:func:`~visionsync.sensors.startup.fit_base_pose`, weighted by each point's expected error:
    the camera's measured one where it has an error model; a base marker, which never moves, less
    the error the model measured it with at that pose,
    :meth:`~visionsync.sensors.camera.LoopCamera.bias_corrected`). The scene's state is restored
    exactly afterwards: the run starts as it would without the survey."""
    from visionsync.sensors.startup import fit_base_pose

    plant, view = exp.scene, exp.view
    names = list(q0)
    saved = mujoco.MjData(plant.model)
    mujoco.mj_copyData(saved, plant.model, plant.data)
    grids = [survey_configurations(q0[a], n) for a in names]
    views = []
    try:
        for k, qs in enumerate(zip(*grids)):
            for a, q in zip(names, qs):
                plant.set_joint_state(a, np.array(q), np.zeros(2))
            mujoco.mj_forward(plant.model, plant.data)
            view.refresh()
            seen = []
            for cam in cameras:
                obs = cam.snapshot(view, index=k)
                seen.append({p: (cam.bias_corrected(p, m.p_world),
                                 cam.measured_sigma(p, m.p_world) or float(m.sigma))
                             for p, m in obs.measurements.items() if m.seen})
            views.append((dict(zip(names, qs)), seen))
    finally:
        mujoco.mj_copyData(plant.data, plant.model, saved)
        view.refresh()
    layout = cameras[0].layout
    normal = {a: np.asarray(layout.by_point[f"{a}/base"].plane_normal, dtype=float) for a in names}
    return {a: fit_base_pose(a, kin[a], views, normal[a], initial[a]) for a in names}


#: Frames each camera takes of the arms at rest before the run starts, to seed the estimators.
STARTUP_FRAMES = 6


def _seed_with_startup_frames(cameras: Sequence[Any], exp: Experiment,
                              startup: dict[str, Any]) -> None:
    """Feed every estimator the cameras' start-up frames (captured at t = 0 before the run starts,
    as a cell looks at its arms at rest before moving them: the visibility check's frame and, for
    a dynamics filter with error states and a camera with an error model, :data:`STARTUP_FRAMES`
    - 1 more, each with its own pixel noise): the loop starts with its points known. Each
    measurement carries its error's parts where the camera has an error model (a still marker's
    frames share the correlated part, which the error states know: only the white part
    averages; a filter that takes every frame's error as white gets the one frame)."""
    t0 = exp.scene.data.time
    view, est = exp.view, exp.config.estimator
    for cam in cameras:
        # More than one frame only where the filter knows their errors' common part (error states).
        more = STARTUP_FRAMES - 1 if est.kind == "dynamics" and est.error_states and cam.error_model else 0
        frames = [startup[cam.name]] + [cam.snapshot(view, index=SEED_INDEX + k) for k in range(1, 1 + more)]
        for obs in frames:
            for point in cam.points:
                m = obs.measurements.get(point)
                if m is None:
                    continue
                if not m.seen:
                    meas = PointMeasurement(t0, cam.name, point, None, math.inf)
                else:
                    err = cam.measured_error(point, m.p_world)
                    sigma = float(m.sigma) if err is None else math.hypot(err.corr_sigma, err.white_sigma)
                    p = (float(m.p_world[0]), float(m.p_world[1]), float(m.p_world[2]))
                    meas = PointMeasurement(t0, cam.name, point, p, sigma, err)
                for a in exp.arms:
                    a.estimator.update(meas)


#: The noise streams of the seeding frames (``snapshot(index=...)``), apart from the survey's.
SEED_INDEX = 1000


def _log_base_error(a: ArmSetup, believed: tuple[float, float, float]) -> None:
    x0, y0, h = a.handle.base_in_task
    err: NDArray[np.float64] = np.array([believed[0] - x0, believed[1] - y0])
    log.info("arm %r: base by vision off by %.3f mm, %.4f deg", a.config.name, 1e3 * float(np.hypot(*err)),
             math.degrees(believed[2] - h))
