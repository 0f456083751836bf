"""A camera in the control loop: offscreen render -> pixel noise -> ArUco pipeline -> world points.

One :class:`CameraSensor` per ``[[cameras]]`` table (:class:`~visionsync.config.LoopCameraConfig`).
It renders only at its own ticks (``period``, ``phase`` on the run's schedule) and returns one
:class:`~visionsync.measurements.PointMeasurement` per tracked point, stamped with the capture
time; the runner posts them into the camera's delay line (``latency`` + jitter + frame loss).

A frame, step by step:

1. render the scene through the camera's lens (:func:`~visionsync.sensors.camera_setup.camera_renderer`:
   a plain renderer, or a distorting one for a non-ideal lens);
2. convert to grey (what the ArUco detector reads) and, with an exposure, average the sub-frames
   rendered at the ``sensors[NAME]#k`` ticks before the frame (:meth:`CameraSensor.expose`) with
   the frame's own render: motion blur;
3. add Gaussian noise of ``pixel_noise`` grey levels to every pixel (one draw per pixel of the grey
   image: sensor read noise as the detector sees it), round and saturate to uint8;
4. the marker pipeline (:class:`~visionsync.perception.pipeline.MarkerPipeline`): rectify with the
   camera model (ground truth or calibration file, :func:`~visionsync.sensors.camera_setup.camera_setup`),
   detect, intersect each marker's centre ray with its plane; the expected-error model of
   :func:`~visionsync.perception.pose.measure_markers` gives each point's ``sigma``.

Capture time: the frame's tick. With an exposure the frame integrates over
[t - exposure, t], so what it shows is, to first order, the scene at t - exposure / 2: the
measurement is stamped with the end of the exposure and lags the truth by half the exposure
(``tests/test_camera_sensor.py`` checks this against velocity x exposure / 2).

Noise draws come from ``component_rng(seed, "camera/<name>")``: each frame draws one seed from it
for OpenCV's ``randn`` (5x faster than NumPy's normal generator at 640x480, ~0.7 vs ~3.4 ms), so
a run is the same bit for bit for the same seed and adding a sensor changes no other's draws.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from visionsync.calibration.error_model import CameraErrorModel, setup_id
from visionsync.config import LoopCameraConfig
from visionsync.delay import component_rng
from visionsync.errors import CalibrationError, ConfigError, RenderError
from visionsync.geometry.camera import CameraModel, camera_names
from visionsync.measurements import Channel, PointError, PointMeasurement
from visionsync.perception.detect import ArucoMarkerDetector, MarkerDetection
from visionsync.perception.markers import MarkerLayout
from visionsync.perception.pipeline import FrameObservation, MarkerPipeline
from visionsync.perception.pose import PointMeasurement as MarkerMeasurement
from visionsync.rendering.render import FrameRenderer, RenderSettings, check_offscreen_size
from visionsync.sensors.camera_setup import camera_renderer, camera_setup
from visionsync.sensors.startup import check_initial_visibility, startup_observations, vision_base_poses
from visionsync.sim.markers import ARUCO_GROUP
from visionsync.sim.view import PlantView, SimulatedPlantView

__all__ = [
    "CameraSensor",
    "FrameHook",
    "FrameStats",
    "tracked_points",
    "check_initial_visibility",
    "startup_observations",
    "vision_base_poses",
]

log = logging.getLogger(__name__)

#: Called once per frame with (t_capture [s], rectified grey image (H', W') uint8, the camera
#: model of that image, the ArUco detections in it, the frame's measurements).
FrameHook = Callable[[float, NDArray[np.uint8], CameraModel, list[MarkerDetection],
                      tuple[PointMeasurement, ...]], None]

_NAN4 = (math.nan, math.nan, math.nan, math.nan)
#: How far [px] a marker may be from the one pose an error model measured it at to count as there.
STILL_PX = 0.5


def tracked_points(view: PlantView, layout: MarkerLayout) -> list[str]:
    """The points a loop camera tracks by default: each arm's ``ee`` and ``elbow``, and the
    ``pot`` when the scene has a pot marker (each arm's ``base`` is measured once, at start-up)."""
    points = [f"{arm}/{n}" for arm in view.arms for n in ("ee", "elbow")]
    if "pot" in layout.by_point:
        points.append("pot")
    return points


@dataclass
class FrameStats:
    """Per-frame cost of a camera, summed over the run.

    Attributes:
        frames: frames measured (:meth:`CameraSensor.sample`).
        subframes: extra exposure renders (:meth:`CameraSensor.expose`).
        render_s: time in rendering, sub-frames included [s].
        image_s: grey conversion, exposure average and pixel noise [s].
        pipeline_s: rectify + detect + plane intersection [s].
    """

    frames: int = 0
    subframes: int = 0
    render_s: float = 0.0
    image_s: float = 0.0
    pipeline_s: float = 0.0

    def per_frame_ms(self) -> dict[str, float]:
        """Mean cost per frame [ms]: ``render`` (sub-frames included), ``image``, ``pipeline``,
        ``total``; NaN before the first frame."""
        n = self.frames
        if n == 0:
            return dict.fromkeys(("render", "image", "pipeline", "total"), math.nan)
        r, i, p = (1e3 * v / n for v in (self.render_s, self.image_s, self.pipeline_s))
        return {"render": r, "image": i, "pipeline": p, "total": r + i + p}


@dataclass
class _Exposure:
    acc: NDArray[np.float32] | None = None
    n: int = 0
    short: int = 0  # frames that got fewer sub-frames than configured (the first frame)



def frame_channels(points: Sequence[str]) -> list[tuple[str, tuple[int, ...], str]]:
    """Layout of a camera's frame-log row: ``camera`` (its index), ``t`` [s]; per point
    ``<point>/p`` (3,) [m] (NaN when not seen) and ``<point>/sigma`` [m]; ``n_seen``."""
    out: list[tuple[str, tuple[int, ...], str]] = [("camera", (), "index"), ("t", (), "s")]
    for p in points:
        out += [(f"{p}/p", (3,), "m"), (f"{p}/sigma", (), "m")]
    out.append(("n_seen", (), ""))
    return out


def point_measurements(sensor: str, points: Sequence[str], t: float,
                       by_point: dict[str, MarkerMeasurement],
                       error_of: Callable[[str, NDArray[np.float64]], PointError | None] | None = None
                       ) -> tuple[PointMeasurement, ...]:
    """The loop's measurements of one frame, one per tracked point (``p`` None when not seen);
    each one's ``sigma`` the pipeline's expected error, or, where ``error_of(point, p_world)``
    gives the measured error's parts, their total (and the parts as ``error``)."""
    out = []
    for p in points:
        m = by_point[p]
        if m.seen:
            x, y, z = m.p_world.tolist()
            err = error_of(p, m.p_world) if error_of is not None else None
            sigma = float(m.sigma) if err is None else math.hypot(err.corr_sigma, err.white_sigma)
            out.append(PointMeasurement(t, sensor, p, (x, y, z), sigma, err))
        else:
            out.append(PointMeasurement(t, sensor, p, None, math.inf))
    return tuple(out)


def log_frame(row: list[float], index: int, t: float, meas: tuple[PointMeasurement, ...]) -> None:
    """Append one frame-log row (:func:`frame_channels`) to ``row``."""
    row.append(float(index))
    row.append(t)
    seen = 0
    for m in meas:
        if m.p is None:
            row.extend(_NAN4)
        else:
            row.extend(m.p)
            row.append(m.sigma)
            seen += 1
    row.append(float(seen))



def task_axes(model: Any, data: Any, arms: Sequence[str]) -> NDArray[np.float64]:
    """The task frame's axes in the world, shape (3, 3) (site ``task``; without one, the first arm's
    base, as :class:`~visionsync.sim.scene.Plant` has it): its x, y span the plane of the arms'
    markers, the axes of a camera's error model."""
    import mujoco

    for site in ("task", *(f"{a}/base" for a in arms[:1])):
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if i >= 0:
            return np.asarray(data.site_xmat[i], dtype=np.float64).reshape(3, 3).copy()
    return np.eye(3)


def check_error_model(model: CameraErrorModel, cfg: LoopCameraConfig) -> None:
    """CalibrationError unless ``model`` was measured with this camera's setup up to its pixel noise."""
    from visionsync.calibration.error_model import describe_setup, setup_of

    want = setup_of(cfg)
    if model.camera != cfg.name or model.id != setup_id(want):
        raise CalibrationError(f"{cfg.where}: the error model of camera {model.camera!r} "
                               f"({describe_setup(model.setup)}) is not this camera's "
                               f"({describe_setup(want)})")
    if cfg.pixel_noise > model.max_noise:
        raise CalibrationError(
            f"{cfg.where}: pixel_noise = {cfg.pixel_noise:g} is beyond its error model's levels (up to "
            f"{model.max_noise:g} grey levels); measure the level with `visionsync camera-error "
            f"--camera {cfg.name} --pixel-noise ...,{cfg.pixel_noise:g} --force`")


class LoopCamera:
    """What every loop camera shares, rendered or analytic: the Sensor protocol's attributes, the
    scene's markers, the camera models (truth, and the one the pipeline measures with), the
    tracked points, and the frame log.

    Raises:
        ConfigError: the camera is not in the scene (the message lists its cameras), or a tracked
            point has no marker.
        CalibrationError: the chosen calibration file is missing, malformed, or does not fit.
    """

    #: How the frames are made (named in every result: ``info["sensors"][name]["sensing"]``).
    sensing = "rendered"
    #: The camera's measured error model (None: none); with it, every measurement's ``sigma`` is
    #: the model's expected error of its point at its pose and the camera's pixel noise.
    error_model: CameraErrorModel | None = None

    def _setup(self, cfg: LoopCameraConfig, view: SimulatedPlantView, seed: int, scene: str | None,
               points: Sequence[str] | None, layout: MarkerLayout | None, index: int,
               check_size: Callable[[], None] | None = None,
               error_model: CameraErrorModel | None = None) -> Any:
        """Set the shared attributes; returns the scene's initial kinematics (``MjData`` copy)."""
        model = view.model
        name = cfg.name
        where = cfg.where
        available = camera_names(model)
        if name not in available:
            raise ConfigError(f"{where}: scene {scene or view.scene!r} has no camera {name!r}; its cameras: "
                              f"{', '.join(available) or 'none'}")
        if check_size is not None:
            check_size()
        self.cfg = cfg
        self.name = name
        self.index = int(index)
        self.period = cfg.period
        self.phase = cfg.phase
        self.latency = cfg.latency
        data0 = view.kinematics_copy()
        self.layout = layout if layout is not None else MarkerLayout(model, data0)
        ideal = CameraModel.from_mujoco(model, data0, name, cfg.width, cfg.height)
        self.truth = replace(ideal, dist=np.asarray(cfg.distortion, dtype=float))
        self.scene_name = Path(scene).stem if scene else view.scene
        try:
            setup = camera_setup(cfg, self.truth, self.scene_name)
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None
        self.model_source = setup.chosen
        self.model = setup.models[setup.chosen]
        self.calibration_file = setup.calibration_file if setup.chosen == "calibrated" else None
        self.points = list(points) if points is not None else tracked_points(view, self.layout)
        missing = [p for p in self.points if p not in self.layout.by_point]
        if missing:
            raise ConfigError(f"{where}: no marker for tracked point {missing[0]!r}; markers: "
                              f"{', '.join(self.layout.points)}")
        self.layout.check_pixel_size(self.truth, data0)
        self.R_world_task = task_axes(model, data0, view.arms)
        if error_model is not None:
            check_error_model(error_model, cfg)
        self.error_model = error_model
        self._rng = component_rng(seed, f"camera/{name}")
        self._seed = seed
        self.log: list[float] | None = None
        self.stats = FrameStats()
        return data0

    def frame_channels(self) -> list[tuple[str, tuple[int, ...], str]]:
        """Layout of a :attr:`log` row (:func:`frame_channels`)."""
        return frame_channels(self.points)

    def log_channels(self) -> tuple[Channel, ...]:
        """The ``frames`` stream: one row per frame, laid out as :meth:`frame_channels`."""
        return tuple(Channel(n, tuple(sh), u, "frames") for n, sh, u in self.frame_channels())

    def attach_log(self, buffers: Mapping[str, list[float]]) -> None:
        """Log every frame into ``buffers["frames"]``."""
        self.log = buffers["frames"]

    def _measurements(self, t: float, by_point: dict[str, MarkerMeasurement]
                      ) -> tuple[PointMeasurement, ...]:
        error_of = self.measured_error if self.error_model is not None else None
        return point_measurements(self.name, self.points, t, by_point, error_of)

    def bias_corrected(self, point: str, p_world: NDArray[np.float64]) -> NDArray[np.float64]:
        """``p_world`` less the measured error of a still marker: where the camera's error model
        (the one it reports with, or draws from) measured ``point`` at one pose only (a base, which
        never moves: its error there is its bias c0, the same in every noise-free frame) and the
        marker is at that pose (within :data:`STILL_PX`), that error is taken off; anything else is
        returned as it is (a moving marker's errors average over a survey instead)."""
        model = self.error_model or getattr(self, "draws", None)
        if model is None or point not in model.points:
            return p_world
        pm = model.points[point]
        u0, u1, v0, v1 = pm.span
        if u1 - u0 > STILL_PX or v1 - v0 > STILL_PX:
            return p_world
        u, v = self.marker_pixel(point, p_world)
        if abs(u - 0.5 * (u0 + u1)) > STILL_PX or abs(v - 0.5 * (v0 + v1)) > STILL_PX:
            return p_world
        bx, by = pm.bias_at(float(u), float(v))
        out: NDArray[np.float64] = p_world - self.R_world_task[:, :2] @ np.array([bx, by])
        return out

    def measured_error(self, point: str, p_world: NDArray[np.float64]) -> PointError | None:
        """The error model's parts of the error of ``point`` measured at ``p_world`` [m], at the
        pixel the pipeline's camera model puts its marker and the camera's pixel noise: the
        correlated part (bias map and the pose part's core) and the white part (the noise part's
        core, and its tail: share and 1-sigma, for the estimators' robust update). None without a
        model of that point."""
        model = self.error_model
        if model is None or point not in model.points:
            return None
        pm = model.points[point]
        u, v = self.marker_pixel(point, p_world)
        mx, my = pm.bias_at(u, v)
        corr = math.sqrt(0.5 * (mx * mx + my * my) + pm.core_sigma**2)
        lv = pm.noise(self.cfg.pixel_noise)
        return PointError(u, v, corr, lv.core_sigma, pm.corr_px, lv.tail_p, lv.tail_sigma)

    def measured_sigma(self, point: str, p_world: NDArray[np.float64]) -> float | None:
        """The total of :meth:`measured_error` [m]; None without a model of that point."""
        err = self.measured_error(point, p_world)
        return None if err is None else math.hypot(err.corr_sigma, err.white_sigma)

    def marker_pixel(self, point: str, p_world: NDArray[np.float64]) -> tuple[float, float]:
        """Where the pipeline's camera model sees the centre of ``point``'s marker, the point
        measured at ``p_world`` [m] (the marker's face is ``height`` from its point along the
        face's normal): the image position an error model is a map of [px]."""
        mk = self.layout.by_point[point]
        centre = p_world + mk.height * np.asarray(mk.plane_normal, dtype=float)
        u, v = self.model.project(centre[None])[0]
        return float(u), float(v)

    def _log_row(self, t: float, meas: tuple[PointMeasurement, ...]) -> None:
        assert self.log is not None
        log_frame(self.log, self.index, t, meas)


class CameraSensor(LoopCamera):
    """One loop camera: the :class:`~visionsync.sensors.joint.Sensor` protocol over a rendered
    camera and the marker pipeline.

    Args:
        cfg: the camera's ``[[cameras]]`` table (rate, phase, latency, resolution, shadows, lens,
            model, pixel noise, exposure).
        view: the run's view of the simulator (its current state is what the scene description
            is read from: camera poses, marker planes).
        seed: the run's seed (pixel noise: ``component_rng(seed, "camera/<name>")``).
        scene: the scene's name or path, for the default calibration file
            ``calibration/<scene>_<camera>.yaml``; None: the view's scene.
        points: tracked points it reports every frame; None: :func:`tracked_points`.
        layout: the scene's markers (shared between cameras); None: read from the scene.
        index: the camera's index among the run's cameras (first value of every :attr:`log` row,
            so that several cameras can share one ``frames`` stream).
        error_model: the camera's measured error model: every measurement's ``sigma`` is then its
            expected error (:meth:`LoopCamera.measured_sigma`) instead of the pipeline's.

    Attributes:
        name, period, phase, latency: the Sensor protocol (``period`` = 1 / rate [s]).
        points: tracked point names, in the order of every frame's measurements.
        truth: ground-truth camera model (MuJoCo's camera with the configured lens).
        model: the camera model the pipeline measures with (truth, calibration or pinhole).
        model_source: ``"truth"``, ``"calibrated"`` or ``"pinhole"``.
        layout: the scene's markers.
        log: when set to a list, every frame appends one row laid out by :meth:`frame_channels`.
        frame_hook: when set, called with every frame (:data:`FrameHook`), e.g. for a video.
        stats: per-frame costs (:class:`FrameStats`).

    Raises:
        ConfigError: the camera is not in the scene (the message lists the scene's cameras), or a
            tracked point has no marker.
        RenderError: the resolution exceeds the scene's offscreen buffer, or no GL backend.
        CalibrationError: the chosen calibration file is missing, malformed, or for another
            camera or image size (the message names the file, its size and the camera's).
    """

    def __init__(
        self,
        cfg: LoopCameraConfig,
        view: SimulatedPlantView,
        *,
        seed: int = 0,
        scene: str | None = None,
        points: Sequence[str] | None = None,
        layout: MarkerLayout | None = None,
        index: int = 0,
        error_model: CameraErrorModel | None = None,
    ) -> None:
        model = view.model
        where = cfg.where

        def check_size() -> None:
            try:
                check_offscreen_size(model, cfg.width, cfg.height)
            except RenderError as exc:
                raise RenderError(f"{where}: {exc}") from None

        self._setup(cfg, view, seed, scene, points, layout, index, check_size, error_model)
        self._scene_model = model
        self._detector = ArucoMarkerDetector(self.layout.dictionary, set(self.layout.by_id))
        self.pipeline = MarkerPipeline(self.layout, self.model, self._detector, pnp=False)
        self._zero, self._sigma = np.zeros(1), np.full(1, float(cfg.pixel_noise))  # randn's mean, std
        self._noise = np.empty((cfg.height, cfg.width), np.float32) if cfg.pixel_noise > 0 else None
        self._exposure = _Exposure()
        self.frame_hook: FrameHook | None = None
        self._markers_only: FrameRenderer | None = None
        self.renderer: FrameRenderer | None = None
        self.renderer = camera_renderer(
            model, cfg, RenderSettings(width=cfg.width, height=cfg.height, shadows=cfg.shadows))

    # ----------------------------------------------------------------- the Sensor protocol
    def sample(self, t: float, view: PlantView) -> tuple[PointMeasurement, ...]:
        """Capture, measure and report one frame at capture time ``t`` [s] (see the module)."""
        obs = self._observe(t, view, self._rng, self._exposure)
        meas = self._measurements(t, obs.measurements)
        if self.log is not None:
            self._log_row(t, meas)
        if self.frame_hook is not None:
            self.frame_hook(t, obs.image, obs.camera, obs.detections, meas)
        return meas

    def expose(self, t: float, view: PlantView) -> tuple[()]:
        """Render and accumulate one sub-frame of the coming frame's exposure (returns ``()``)."""
        t0 = time.perf_counter()
        grey = self._grey(view)
        t1 = time.perf_counter()
        ex = self._exposure
        if ex.acc is None:
            ex.acc = np.zeros(grey.shape, np.float32)
        cv2.accumulate(grey, ex.acc)
        ex.n += 1
        st = self.stats
        st.subframes += 1
        st.render_s += t1 - t0
        st.image_s += time.perf_counter() - t1
        return ()

    # ----------------------------------------------------------------- start-up and records
    def snapshot(self, view: PlantView, index: int = 0) -> FrameObservation:
        """One frame of the current state through the lens, the pixel noise and the pipeline,
        with every marker of the layout (bases included): what the cell sees at start-up.

        Its noise comes from its own stream, ``component_rng(seed, "camera/<name>/startup/<index>")``,
        fresh on every call: the loop's frames do not depend on it, two calls give the same
        frame, and the ``index``-th frame of a start-up survey its own noise.
        """
        rng = component_rng(self._seed, f"camera/{self.name}/startup/{int(index)}")
        return self._observe(view.t, view, rng, None)


    def close(self) -> None:
        """Free the GL contexts; the sensor cannot render afterwards."""
        for r in (self.renderer, self._markers_only):
            if r is not None:
                r.close()
        self.renderer = self._markers_only = None

    def __enter__(self) -> CameraSensor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def visibility(self, view: PlantView, points: Sequence[str] | None = None) -> dict[str, float]:
        """Ground truth, from segmentation: the fraction of each marker plate's footprint in this
        camera that shows the plate itself (1: fully seen; 0: hidden, e.g. by the occluder; NaN:
        outside the image).

        The footprint is the plate's pixels in a segmentation render of the markers alone (geom
        group :data:`~visionsync.sim.markers.ARUCO_GROUP`), so a plate hidden by a nearer plate
        counts in both. Two segmentation renders: for tests and records, not for the loop.

        Args:
            points: the markers' points; None: :attr:`points`.
        """
        if self._markers_only is None:
            cfg = self.cfg
            self._live()
            self._markers_only = camera_renderer(self._scene_model, cfg, RenderSettings(
                width=cfg.width, height=cfg.height, geom_groups=(ARUCO_GROUP,)))
        seen = cast(NDArray[np.int32], view.segment_into(self._live()))
        alone = cast(NDArray[np.int32], view.segment_into(self._markers_only))
        n = self._scene_model.ngeom
        full = np.bincount(seen[seen >= 0].ravel(), minlength=n)
        foot = np.bincount(alone[alone >= 0].ravel(), minlength=n)
        out = {}
        for p in (self.points if points is None else points):
            g = self.layout.by_point[p].geom
            out[p] = float(full[g] / foot[g]) if foot[g] else math.nan
        return out

    # ----------------------------------------------------------------- internals
    def _live(self) -> FrameRenderer:
        if self.renderer is None:
            raise RenderError(f"camera {self.name!r} is closed")
        return self.renderer

    def _grey(self, view: PlantView) -> NDArray[np.uint8]:
        frame = cast(NDArray[np.uint8], view.render_into(self._live()))
        return cast(NDArray[np.uint8], cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY))

    def _observe(self, t: float, view: PlantView, rng: np.random.Generator,
                 exposure: _Exposure | None) -> FrameObservation:
        t0 = time.perf_counter()
        grey = self._grey(view)
        t1 = time.perf_counter()
        if exposure is not None and exposure.acc is not None and exposure.n > 0:
            cv2.accumulate(grey, exposure.acc)
            n = exposure.n + 1
            if n < self.cfg.subframes:
                exposure.short += 1
                if exposure.short == 1:
                    log.debug("camera %r: frame at t = %.4f s averages %d of %d sub-frames (the "
                              "schedule had no earlier sub-frame ticks)", self.name, t, n,
                              self.cfg.subframes)
            image: NDArray[Any] = exposure.acc * np.float32(1.0 / n)
            exposure.acc[...] = 0.0
            exposure.n = 0
        else:
            if exposure is not None and self.cfg.exposure > 0:
                exposure.short += 1
            image = grey
        if self._noise is not None:
            # One seed per frame from the sensor's generator; OpenCV's randn fills the frame.
            cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
            cv2.randn(self._noise, self._zero, self._sigma)
            frame = cast(NDArray[np.uint8], cv2.add(image.astype(np.float32, copy=False), self._noise,
                                                    dtype=cv2.CV_8U))
        elif image.dtype != np.uint8:
            frame = cast(NDArray[np.uint8], cv2.convertScaleAbs(image))  # >= 0: rounds, saturates
        else:
            frame = image
        t2 = time.perf_counter()
        obs = self.pipeline.observe(frame, t)
        st = self.stats
        if exposure is not None:
            st.frames += 1
            st.render_s += t1 - t0
            st.image_s += t2 - t1
            st.pipeline_s += time.perf_counter() - t2
        return obs


