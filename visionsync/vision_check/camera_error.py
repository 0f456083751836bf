"""Measure a scene camera's error where the loop uses it: on an experiment's own trajectories.

:func:`loop_frames` runs the experiment with the arms driven by their true state (``ideal``
feedback, a pass-through estimator, the true bases: the reference loop, which the camera does not
disturb) and
the camera watching: it renders at its own rate and phase, with its exposure's sub-frames, its
resolution, optics and lens, at one level of pixel noise, and measures every tracked point and
each arm's base through the marker pipeline (ground-truth camera model: the detector's own
error), beside MuJoCo's position of each point at the frame's capture time. The same states are
visited at every noise level, so the noise-free frames give the pose part of the error and each
noisy frame, against the noise-free frame of the same pose, the noise part.

:func:`measure_camera_error` fits :class:`~visionsync.calibration.error_model.CameraErrorModel`
from those frames (:func:`~visionsync.calibration.error_model.fit_point`); :func:`error_figure`
draws it against the pose.
"""

from __future__ import annotations

import dataclasses as dc
import datetime as _dt
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from visionsync.calibration.error_model import (
    CameraErrorModel,
    PointErrorModel,
    fit_point,
    scene_digest,
    setup_of,
)
from visionsync.config import (
    EstimatorConfig,
    ExperimentConfig,
    IdealSensorConfig,
    LoopCameraConfig,
    replace_config,
    schedule,
)
from visionsync.delay import DelayLine, DelayModel
from visionsync.environment import versions
from visionsync.errors import ConfigError
from visionsync.measurements import Measurement, PointMeasurement
from visionsync.sim.scene import resolve_scene_path

__all__ = ["LoopFrames", "loop_frames", "measure_camera_error", "camera_of", "error_figure",
           "DEFAULT_NOISE"]

#: Pixel-noise levels measured by default [grey levels]: those of the built-in studies.
DEFAULT_NOISE = (0.0, 2.0, 5.0, 10.0, 20.0, 40.0)


@dataclass
class LoopFrames:
    """What the camera measured on a run's trajectory at one pixel-noise level.

    Attributes:
        t: capture time of each frame, shape (F,) [s].
        points: the points measured (tracked points, then each arm's base).
        measured: per point, the world position measured, shape (F, 3) [m] (NaN: not seen).
        truth: per point, MuJoCo's position at the capture time, shape (F, 3) [m].
        uv: per point, the marker centre's true image position, shape (F, 2) [px].
        sigma: per point, the pipeline's expected error, shape (F,) [m] (NaN: not seen).
        R_world_task: the task frame's axes in the world, shape (3, 3) (its x, y span the plane).
        centre: (c_x, c_y, f) of the camera's image [px].
        status: the reference run's status (``ok`` unless it diverged).
        bases: per arm, (true, believed) base pose (:class:`~visionsync.geometry.base_pose.BasePose`):
            the believed one as the loop's start-up survey measures it with this camera.
    """

    t: NDArray[np.float64]
    points: list[str]
    measured: dict[str, NDArray[np.float64]]
    truth: dict[str, NDArray[np.float64]]
    uv: dict[str, NDArray[np.float64]]
    sigma: dict[str, NDArray[np.float64]]
    R_world_task: NDArray[np.float64]
    centre: tuple[float, float, float]
    status: str = "ok"
    bases: dict[str, tuple[Any, Any]] | None = None

    def plane_error(self, point: str) -> NDArray[np.float64]:
        """The error in the plane (task frame x, y), shape (F, 2) [m]; NaN where not seen."""
        d = self.measured[point] - self.truth[point]
        out: NDArray[np.float64] = (d @ self.R_world_task)[:, :2]
        return out

    def base_frame_error(self, point: str) -> NDArray[np.float64] | None:
        """What the loop's estimator sees of an arm's point: the measurement in the base frame the
        camera measured at start-up less the truth in the true base frame, shape (F, 2) [m] (NaN
        where not seen); None for a point of no arm."""
        arm = point.split("/")[0]
        if self.bases is None or arm not in self.bases or "/" not in point:
            return None
        true, believed = self.bases[arm]
        out: NDArray[np.float64] = (np.array([believed.to_base(p) for p in self.measured[point]])
                                    - np.array([true.to_base(p) for p in self.truth[point]]))
        return out


def camera_of(cfg: ExperimentConfig, camera: str) -> LoopCameraConfig:
    """The config's ``[[sensors]]`` entry of ``camera``, or a default loop camera of that name."""
    return next((s for s in cfg.cameras if s.name == camera), LoopCameraConfig(name=camera))


def _reference(cfg: ExperimentConfig) -> ExperimentConfig:
    """The experiment driven by its true state: one ideal sensor per arm, pass-through estimators,
    the bases where they are (no hand-measured error: on a welded pot it would be a constraint),
    no occluder, the Python loop (the camera is a sensor the compiled loop does not run)."""
    arms = tuple(dc.replace(a, base_error=(0.0, 0.0, 0.0)) for a in cfg.arms)
    return replace_config(cfg, sensors=(IdealSensorConfig(),), estimator=EstimatorConfig(), occluder=None,
                          arms=arms, timing=dc.replace(cfg.timing, hot_path="python"))


def loop_frames(cfg: ExperimentConfig, cam_cfg: LoopCameraConfig, pixel_noise: float,
                sensing: Literal["rendered", "fast"] = "rendered") -> LoopFrames:
    """Render ``cfg``'s trajectory through the camera ``cam_cfg`` at ``pixel_noise`` (see the
    module); ``sensing`` ``"fast"``: the fast camera on the same states instead (its errors drawn
    from the camera's measured error model), to compare the two."""
    from visionsync.experiment.runner import simulate
    from visionsync.experiment.setup import build_experiment
    from visionsync.kinds.camera import camera_sensor_setups
    from visionsync.sensors.camera import CameraSensor, tracked_points

    ref = _reference(cfg)
    cam_cfg = dc.replace(cam_cfg, pixel_noise=float(pixel_noise), model="truth", sensing=sensing)
    exp = build_experiment(ref)
    try:
        plant = exp.scene
        from visionsync.perception.markers import MarkerLayout

        layout = MarkerLayout(plant.model, plant.data)
        points = tracked_points(exp.view, layout) + [f"{a.config.name}/base" for a in exp.arms]
        cam: Any
        if sensing == "fast":
            from visionsync.calibration.error_model import find_error_model
            from visionsync.sensors.fast_camera import FastCameraSensor

            model = find_error_model(plant.path, cam_cfg.name, setup_of(cam_cfg), required=True)
            assert model is not None
            cam = FastCameraSensor(cam_cfg, exp.view, model, scene=cfg.scene, seed=cfg.seed, points=points,
                                   layout=layout)
        else:
            cam = CameraSensor(cam_cfg, exp.view, scene=cfg.scene, seed=cfg.seed, points=points,
                               layout=layout)
        exp.resources.append(cam)
        rows: list[tuple[float, tuple[PointMeasurement, ...], NDArray[np.float64]]] = []
        sites = np.array([layout.by_point[p].point_site for p in points])
        centres = np.array([layout.by_point[p].site for p in points])

        def hook(t: float, image: Any, model: Any, dets: Any, meas: tuple[PointMeasurement, ...]) -> None:
            d = plant.data
            rows.append((t, meas, np.concatenate([d.site_xpos[sites], d.site_xpos[centres]])))

        bases = _believed_bases(exp, cam, cfg.estimator.base_survey)
        cam.frame_hook = hook
        ideal: DelayLine[Measurement] = DelayLine(DelayModel(), lambda m: m.t)
        exp.sensors.extend(camera_sensor_setups(cam_cfg, cam, ideal, ()))
        exp.schedule = schedule(ref, (*ref.sensors, cam_cfg))
        result = simulate(exp)
        return dc.replace(_frames(rows, points, cam, plant, result.status), bases=bases)
    finally:
        exp.close()


def _believed_bases(exp: Any, cam: Any, survey: int) -> dict[str, tuple[Any, Any]]:
    """Per arm, its true base pose and the one this camera measures at start-up (the loop's own
    survey of ``survey`` configurations, :func:`~visionsync.kinds.camera.survey_bases`)."""
    from visionsync.kinds.camera import survey_bases, world_pose
    from visionsync.sensors.startup import startup_observations, vision_base_poses

    q0 = {a.config.name: (float(a.q0[0]), float(a.q0[1])) for a in exp.arms}
    kin = {a.config.name: (a.kinematics.l1, a.kinematics.l2) for a in exp.arms}
    startup = startup_observations([cam], exp.view)
    believed: dict[str, Any] = {}
    for arm in q0:  # an arm whose base this camera does not see has no base frame of its
        try:
            believed |= vision_base_poses([cam], exp.view, [arm], q0, kin, observations=startup)
        except ConfigError:
            continue
    if survey > 1 and believed:
        believed = survey_bases(exp.scene, exp.view, [cam], {a: q0[a] for a in believed}, kin, believed,
                                survey)
    return {a.config.name: (world_pose(exp.scene, a.handle.base_in_task), believed[a.config.name])
            for a in exp.arms if a.config.name in believed}


def _frames(rows: list[tuple[float, tuple[PointMeasurement, ...], NDArray[np.float64]]], points: list[str],
            cam: Any, plant: Any, status: str) -> LoopFrames:
    n, F = len(points), len(rows)
    measured = {p: np.full((F, 3), np.nan) for p in points}
    sigma = {p: np.full(F, np.nan) for p in points}
    truth = {p: np.zeros((F, 3)) for p in points}
    uv = {p: np.zeros((F, 2)) for p in points}
    for i, (_, meas, xyz) in enumerate(rows):
        marker_uv = cam.truth.project(xyz[n:])
        for j, m in enumerate(meas):
            if m.p is not None:
                measured[m.point][i] = m.p
                sigma[m.point][i] = m.sigma
            truth[points[j]][i] = xyz[j]
            uv[points[j]][i] = marker_uv[j]
    K = cam.truth.K
    return LoopFrames(np.array([r[0] for r in rows]), points, measured, truth, uv, sigma,
                      np.asarray(plant.R_world_task, dtype=float),
                      (float(K[0, 2]), float(K[1, 2]), float(math.sqrt(K[0, 0] * K[1, 1]))), status)


def measure_camera_error(cfg: ExperimentConfig, camera: str, noise: Sequence[float] = DEFAULT_NOISE,
                         frames_at: dict[float, LoopFrames] | None = None, command: str = ""
                         ) -> tuple[CameraErrorModel, dict[float, LoopFrames]]:
    """The camera's error model on ``cfg``'s trajectory, from one :func:`loop_frames` per level of
    ``noise`` (0 first; ``frames_at``: levels already rendered); and the frames.

    Raises:
        ConfigError: the levels do not start at 0 or do not ascend; the reference run diverged.
    """
    levels = [float(v) for v in noise]
    if not levels or levels[0] != 0.0 or any(b <= a for a, b in zip(levels, levels[1:])):
        raise ConfigError(f"pixel-noise levels must start at 0 and ascend, got {levels}")
    cam_cfg = camera_of(cfg, camera)
    frames = dict(frames_at or {})
    for lvl in levels:
        if lvl not in frames:
            frames[lvl] = loop_frames(cfg, cam_cfg, lvl)
            if frames[lvl].status != "ok":
                raise ConfigError(f"{cfg.name}: the reference run (true-state feedback) stopped "
                                  f"({frames[lvl].status}): its trajectory cannot be measured")
    f0 = frames[0.0]
    models: dict[str, PointErrorModel] = {}
    for p in f0.points:
        errors = [frames[lvl].plane_error(p) for lvl in levels]
        if int(np.all(np.isfinite(errors[0]), axis=1).sum()) < 10:
            continue  # seen in fewer than 10 noise-free frames: nothing to fit
        models[p] = fit_point(p, f0.centre[2], errors, f0.uv[p], levels, len(f0.t))
    scene_path = resolve_scene_path(cfg.scene)
    provenance = {
        "config": cfg.name, "duration_s": cfg.duration, "rate_hz": cam_cfg.rate, "phase_s": cam_cfg.phase,
        "frames": len(f0.t), "noise_levels": levels, "feedback": "ideal (true state), pass-through",
        "camera_model": "truth", "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command, "versions": versions(),
    }
    model = CameraErrorModel(scene_path.stem, camera, setup_of(cam_cfg), scene_digest(scene_path), models,
                             provenance)
    return model, frames


def error_figure(model: CameraErrorModel, frames: dict[float, LoopFrames]) -> Any:
    """The error against the pose: per point, its noise-free error along the trajectory with the
    bias map m(u, v) over it; the markers' image paths coloured by the error; the correlation
    against image motion with its fit; the RMS against pixel noise beside the pipeline's expected
    error. Returns the matplotlib Figure."""
    from matplotlib.figure import Figure

    from visionsync.calibration.error_model import correlation_by_motion, fit_noise_free

    f0 = frames[0.0]
    names = [p for p in model.points if not p.endswith("/base")]
    fig = Figure(figsize=(11, 2.0 * len(names) + 1.0), constrained_layout=True)
    grid = fig.add_gridspec(len(names), 2, width_ratios=(1.6, 1.0))
    for i, p in enumerate(names):
        ax = fig.add_subplot(grid[i, 0])
        pm = model.points[p]
        e = f0.plane_error(p) * 1e3
        m = np.array([pm.bias_at(u, v) for u, v in f0.uv[p]]) * 1e3
        for k, (axis, colour) in enumerate((("x", "C0"), ("y", "C1"))):
            ax.plot(f0.t, e[:, k], ".", ms=2, color=colour, label=f"error {axis}")
            ax.plot(f0.t, m[:, k], "-", lw=1, color=colour, label=f"bias map {axis}")
        ax.set_ylabel(f"{p} [mm]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(f"{p}: core {1e3 * pm.core_sigma:.3f} mm, tail {100 * pm.tail_p:.1f} % of "
                     f"{1e3 * pm.tail_sigma:.3f} mm, corr. length {pm.corr_px:.2f} px", fontsize=8)
        if i == 0:
            ax.legend(fontsize=6, ncols=4, loc="upper right")
    ax.set_xlabel("t [s] (noise-free frames along the trajectory)", fontsize=8)
    side = grid[:, 1].subgridspec(3, 1)
    a1, a2, a3 = (fig.add_subplot(side[k]) for k in range(3))
    levels = [lv.pixel_noise for lv in next(iter(model.points.values())).levels]
    arm_err = np.concatenate([np.linalg.norm(f0.plane_error(p), axis=1) for p in names if "/" in p]) * 1e3
    vmax = float(np.nanpercentile(arm_err, 99)) if np.isfinite(arm_err).any() else None
    for k, p in enumerate(names):
        pm = model.points[p]
        e0 = f0.plane_error(p)
        seen = np.all(np.isfinite(e0), axis=1)
        _, r0 = fit_noise_free(e0[seen], f0.uv[p][seen], pm.centre)
        d, c, _ = correlation_by_motion(r0, f0.uv[p][seen])
        a1.plot(d, c, "o", ms=3, color=f"C{k}", label=p)
        xs = np.linspace(0.0, 3.0, 61)
        a1.plot(xs, np.exp(-xs / max(pm.corr_px, 1e-9)), "-", lw=0.8, color=f"C{k}")
        a2.plot(levels, [1e3 * lv.rms for lv in pm.levels], "o-", ms=3, color=f"C{k}", label=p)
        pipe = [np.nanmedian(frames[lv].sigma[p]) * 1e3 for lv in levels if lv in frames]
        a2.plot(levels, pipe, "--", lw=0.8, color=f"C{k}")
        err = np.linalg.norm(e0, axis=1) * 1e3
        sc = a3.scatter(f0.uv[p][seen, 0], f0.uv[p][seen, 1], c=err[seen], s=3, cmap="viridis", vmin=0.0,
                        vmax=vmax)
    a1.set_xlabel("image motion between two frames [px]", fontsize=8)
    a1.set_ylabel("correlation of the pose part", fontsize=8)
    a1.legend(fontsize=6)
    a2.set_xlabel("pixel noise [grey levels]", fontsize=8)
    a2.set_ylabel("RMS per axis [mm] (dashed: pipeline's)", fontsize=8)
    a3.set_xlim(0, model.setup["width"])
    a3.set_ylim(model.setup["height"], 0)
    a3.set_aspect("equal")
    a3.set_xlabel("u [px]", fontsize=8)
    a3.set_ylabel("v [px]", fontsize=8)
    fig.colorbar(sc, ax=a3, label="|error| [mm]")
    for a in (a1, a2, a3):
        a.tick_params(labelsize=7)
    fig.suptitle(f"{model.scene} / {model.camera}: measured error on the trajectory of "
                 f"{model.provenance.get('config', '?')} ({len(f0.t)} frames)", fontsize=9)
    return fig
