"""The camera's kind: scene cameras in the loop, measuring ``"points"``.

Built from every ``kind = "camera"`` entry at once (they share the start-up):

1. one :class:`~visionsync.sensors.camera.CameraSensor` per entry (``sensing = "fast"``: a
   :class:`~visionsync.sensors.fast_camera.FastCameraSensor`, its errors drawn from the camera's
   measured error model), on its own ticks of the schedule (plus its exposure's sub-frames), its
   measurements late by its latency (fixed + jitter, frame loss) through a delay line to every
   arm's estimator;
2. an ``[occluder]`` as a scene actor, moved every control tick (in place at t = 0 it is in the
   start-up frame);
3. one start-up frame per camera: every marker the loop needs is checked to be seen, and, where
   the estimator asks for measured bases (not ``estimator.base_bias``), the bases are measured
   (base marker and the arm markers at the known start-up joint angles; with
   ``estimator.base_survey`` > 1 a survey of known configurations);
4. the estimators seeded with the start-up frames (:meth:`CameraGroup.seed`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from visionsync.config.kinds import register_sensor_kind
from visionsync.config.sensors import LoopCameraConfig, SensorEntry, subframe_offsets
from visionsync.delay import DelayLine, DelayModel, component_rng
from visionsync.errors import CalibrationError
from visionsync.kinds.base import BuildContext, PointSource, SensorGroup, SensorSetup, stamp
from visionsync.measurements import Measurement, PointMeasurement
from visionsync.schedule import steps_of

if TYPE_CHECKING:
    from visionsync.calibration.error_model import CameraErrorModel
    from visionsync.config import ExperimentConfig
    from visionsync.estimation.base import Estimator
    from visionsync.geometry.base_pose import BasePose
    from visionsync.sim.scene import Scene
    from visionsync.sim.view import SimView

__all__ = ["CAMERA", "CameraKind", "CameraGroup", "camera_error_model", "camera_sensor_setups",
           "survey_bases", "survey_configurations", "world_pose", "task_pose", "STARTUP_FRAMES", "SEED_INDEX",
           "SURVEY_SPAN"]

log = logging.getLogger(__name__)

#: Half the width of a base survey's grid of joint configurations about the start-up pose [rad].
SURVEY_SPAN = 0.3
#: Frames each camera takes of the arms at rest before the run starts, to seed the estimators.
STARTUP_FRAMES = 6
#: The noise streams of the seeding frames (``snapshot(index=...)``), apart from the survey's.
SEED_INDEX = 1000


class CameraKind:
    """``kind = "camera"`` (see the module)."""

    name = "camera"
    order = 2
    config = LoopCameraConfig
    measures = "points"
    #: The C loop does not run cameras (rendering, perception and their estimators are Python's).
    compiled = None

    def ticks(self, entry: SensorEntry, control_dt: float) -> Mapping[str, tuple[float, float]]:
        """Its frames on the schedule, and one tick per earlier sub-frame of its exposure."""
        assert isinstance(entry, LoopCameraConfig)
        out = {entry.key: (entry.period, entry.phase)}
        for k, offset in enumerate(subframe_offsets(entry)):
            out[entry.subframe_key(k)] = (entry.period, entry.phase + entry.period - offset)
        return out

    def delays(self, entry: SensorEntry) -> list[tuple[str, float]]:
        """What delays its first frame: its phase, latency and the median of its jitter [s]."""
        assert isinstance(entry, LoopCameraConfig)
        return [("phase", entry.phase), ("latency", entry.latency), ("jitter", entry.jitter)]

    def check_sampling(self, entry: SensorEntry, duration: float) -> None:
        """It sees more than one frame in the run."""
        from visionsync.errors import ConfigError

        assert isinstance(entry, LoopCameraConfig)
        if entry.period >= duration:
            raise ConfigError(f"{entry.key}.rate = {entry.rate:g} Hz gives a frame every {entry.period:g} s, "
                              f"not shorter than the run ({duration:g} s): the camera would see one frame "
                              "at most; raise the rate")

    def validate(self, entries: Sequence[SensorEntry], cfg: ExperimentConfig) -> None:
        """An exposure's sub-frames on the physics grid."""
        for cam in entries:
            assert isinstance(cam, LoopCameraConfig)
            if cam.exposure > 0:
                steps_of(cam.exposure / (cam.subframes - 1), cfg.timing.physics_dt,
                         f"{cam.key}.exposure / (subframes - 1)")

    def describe(self, entry: SensorEntry, cfg: ExperimentConfig) -> str:
        assert isinstance(entry, LoopCameraConfig)
        noise = f", {entry.pixel_noise:g} grey levels of pixel noise" if entry.pixel_noise else ""
        how = "fast sensing (errors drawn from its measured error model)" if entry.sensing == "fast" else (
            "rendered frames through the marker pipeline")
        return (f"camera {entry.name!r} ({entry.width}x{entry.height} at {entry.rate:g} Hz, "
                f"{1e3 * entry.latency:.3g} ms late{noise}; {how})")

    def build(self, entries: Sequence[SensorEntry], ctx: BuildContext) -> CameraGroup:
        cams = [e for e in entries if isinstance(e, LoopCameraConfig)]
        return CameraGroup(cams, ctx)


class CameraGroup(SensorGroup):
    """The loop's cameras, their start-up frame, and the occluder that crosses their view."""

    def __init__(self, entries: Sequence[LoopCameraConfig], ctx: BuildContext) -> None:
        super().__init__()
        from visionsync.sensors.camera import check_initial_visibility, startup_observations

        self.ctx = ctx
        cfg = ctx.config
        self.cameras = _cameras(cfg, entries, ctx)
        ctx.resources.extend(self.cameras)
        needed = [f"{n}/{p}" for n in ctx.arms
                  for p in (("base", "elbow", "ee") if ctx.measure_bases else ("ee",))]
        if cfg.occluder is not None:  # an occluder that is in place at t = 0 is in the start-up frame
            from visionsync.sim.occluder import Occluder

            occluder = Occluder(ctx.scene, cfg.occluder)
            occluder.update(ctx.scene.data.time)
            ctx.actors.append(occluder.update)
        # One start-up frame per camera serves the visibility check, the bases and the estimators.
        self.startup = startup_observations(self.cameras, ctx.view)
        check_initial_visibility(self.cameras, ctx.view, needed, observations=self.startup)
        everyone = tuple(range(len(ctx.arms)))
        for cam_cfg, cam in zip(entries, self.cameras):
            self.setups.extend(camera_sensor_setups(cam_cfg, cam, _line(cfg, cam_cfg), everyone))
        self.points = tuple(PointSource(c.name, c.error_model is not None) for c in self.cameras)

    def base_poses(self, ctx: BuildContext) -> dict[str, BasePose]:
        """The bases by vision: the start-up frame's, or a survey's (``estimator.base_survey``)."""
        from visionsync.sensors.camera import vision_base_poses

        q0 = {n: (float(ctx.placed[n].q0[0]), float(ctx.placed[n].q0[1])) for n in ctx.arms}
        kin = {n: (ctx.placed[n].kinematics.l1, ctx.placed[n].kinematics.l2) for n in ctx.arms}
        bases = vision_base_poses(self.cameras, ctx.view, list(ctx.arms), q0, kin, observations=self.startup)
        n = ctx.config.estimator.base_survey
        if n > 1:
            bases = survey_bases(ctx.scene, ctx.view, self.cameras, q0, kin, bases, n)
        return bases

    def seed(self, estimators: Sequence[Estimator], correlated: bool) -> None:
        """Feed every estimator the cameras' start-up frames (captured at t = 0 before the run
        starts, as a cell looks at its arms at rest before moving them: the visibility check's
        frame and, for an estimator that knows the common part of a still marker's errors
        (``correlated``) and a camera with an error model, :data:`STARTUP_FRAMES` - 1 more, each
        with its own pixel noise): the loop starts with its points known. Each measurement
        carries its error's parts where the camera has an error model (a still marker's frames
        share the correlated part, which the error states know: only the white part averages; a
        filter that takes every frame's error as white gets the one frame)."""
        t0 = self.ctx.scene.data.time
        view = self.ctx.view
        for cam in self.cameras:
            more = STARTUP_FRAMES - 1 if correlated and cam.error_model else 0
            frames = [self.startup[cam.name]] + [cam.snapshot(view, index=SEED_INDEX + k)
                                                 for k in range(1, 1 + more)]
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
                    for est in estimators:
                        est.update(meas)

    def close(self) -> None:
        for c in self.cameras:
            c.close()


def _cameras(cfg: ExperimentConfig, entries: Sequence[LoopCameraConfig], ctx: BuildContext) -> list[Any]:
    from visionsync.sensors.camera import CameraSensor
    from visionsync.sensors.fast_camera import FastCameraSensor

    out: list[Any] = []
    index = {s.name: i for i, s in enumerate(c for c in cfg.sensors if isinstance(c, LoopCameraConfig))}
    for cam in entries:
        try:
            model, source = camera_error_model(cfg, cam, ctx.scene.path)
            if cam.sensing == "fast":
                assert model is not None
                sensor: Any = FastCameraSensor(cam, ctx.view, model, scene=cfg.scene, seed=cfg.seed,
                                               sigma_source=source)
            else:
                sensor = CameraSensor(cam, ctx.view, scene=cfg.scene, seed=cfg.seed,
                                      error_model=model if source == "measured" else None)
        except BaseException:
            for s in out:
                s.close()
            raise
        sensor.index = index[cam.name]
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
    return DelayLine(model, stamp, rng, restamp)


class _Exposure:
    """A camera's sub-frame tick: renders into the exposure, measures nothing."""

    def __init__(self, camera: Any, k: int) -> None:
        self.camera = camera
        self.name = f"{camera.name}#{k}"
        self.period, self.phase, self.latency = camera.period, camera.phase, 0.0

    def sample(self, t: float, view: Any) -> Sequence[Measurement]:
        out: Sequence[Measurement] = self.camera.expose(t, view)
        return out


def camera_sensor_setups(cam_cfg: LoopCameraConfig, camera: Any, line: DelayLine[Measurement],
                         arms: tuple[int, ...]) -> list[SensorSetup]:
    """A camera on the run's schedule: its frames, through ``line`` to the estimators of ``arms``,
    and one sub-frame tick per earlier render of its exposure (measuring nothing)."""
    out = [SensorSetup(cam_cfg.key, camera, line, arms)]
    for k, _ in enumerate(subframe_offsets(cam_cfg)):
        ideal: DelayLine[Measurement] = DelayLine(DelayModel(), stamp)
        out.append(SensorSetup(cam_cfg.subframe_key(k), _Exposure(camera, k), ideal, ()))
    return out


def world_pose(scene: Scene, base_in_task: tuple[float, float, float]) -> BasePose:
    """A base pose given in the task frame (x0, y0, heading) as a world pose."""
    from visionsync.geometry.base_pose import BasePose

    x0, y0, h = base_in_task
    c, s = math.cos(h), math.sin(h)
    R_task_base = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = scene.R_world_task @ R_task_base
    p = scene.p_world_task + scene.R_world_task @ np.array([x0, y0, 0.0])
    return BasePose(R, p)


def task_pose(scene: Scene, pose: BasePose) -> tuple[float, float, float]:
    """A world base pose as (x0, y0, heading) in the task frame (its z along the task's)."""
    R_task_base = scene.R_world_task.T @ np.asarray(pose.R_world_base)
    o = scene.R_world_task.T @ (np.asarray(pose.p_world_base) - scene.p_world_task)
    return float(o[0]), float(o[1]), math.atan2(R_task_base[1, 0], R_task_base[0, 0])


def survey_configurations(q0: tuple[float, float], n: int) -> list[tuple[float, float]]:
    """The ``n`` joint configurations of a base survey (a square grid, ``SURVEY_SPAN`` each side of
    ``q0`` in q1 and q2; ``q0`` itself for 1) [rad]."""
    k = math.isqrt(n)
    offsets = np.linspace(-SURVEY_SPAN, SURVEY_SPAN, k) if k > 1 else np.zeros(1)
    return [(q0[0] + float(a), q0[1] + float(b)) for a in offsets for b in offsets]


def survey_bases(scene: Scene, view: SimView, cameras: Sequence[Any], q0: dict[str, tuple[float, float]],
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
    import mujoco

    from visionsync.sensors.startup import fit_base_pose

    names = list(q0)
    saved = mujoco.MjData(scene.model)
    mujoco.mj_copyData(saved, scene.model, scene.data)
    grids = [survey_configurations(q0[a], n) for a in names]
    views = []
    try:
        for k, qs in enumerate(zip(*grids)):
            for a, q in zip(names, qs):
                scene.set_joint_state(a, np.array(q), np.zeros(2))
            mujoco.mj_forward(scene.model, scene.data)
            view.refresh()
            seen = []
            for cam in cameras:
                obs = cam.snapshot(view, index=k)
                seen.append({p: (cam.bias_corrected(p, m.p_world),
                                 cam.measured_sigma(p, m.p_world) or float(m.sigma))
                             for p, m in obs.measurements.items() if m.seen})
            views.append((dict(zip(names, qs)), seen))
    finally:
        mujoco.mj_copyData(scene.data, scene.model, saved)
        view.refresh()
    layout = cameras[0].layout
    normal = {a: np.asarray(layout.by_point[f"{a}/base"].plane_normal, dtype=float) for a in names}
    return {a: fit_base_pose(a, kin[a], views, normal[a], initial[a]) for a in names}


CAMERA = register_sensor_kind(CameraKind())
