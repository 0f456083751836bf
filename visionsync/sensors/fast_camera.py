"""A loop camera without rendering: marker corners projected analytically, errors drawn from the
camera's measured error model.

:class:`FastCameraSensor` is the ``sensing = "fast"`` twin of
:class:`~visionsync.sensors.camera.CameraSensor`, for sweeps: same public surface, same ticks,
same measurement code after detection. A frame, step by step:

1. read the state through the view (:meth:`~visionsync.sim.view.PlantView.render_into` with an
   analytic "renderer": it receives the live ``MjData`` after ``mj_kinematics`` and returns the
   marker corners and the occluder's pose; nothing is drawn);
2. project each marker's true corners through the true camera (lens included,
   :meth:`~visionsync.geometry.camera.CameraModel.project`) and map them onto the rectified
   canvas of the camera model the pipeline believes (truth or calibration), as the rectifier does;
3. dropout: a corner outside the image (``EDGE_MARGIN_PX``), the face turned away or seen at a
   grazing angle (|cos| of the angle between the face normal and the line of sight below
   ``MIN_COS``), the black square under ``MIN_MARKER_PX`` wide, or a ray from the camera to the
   face centre or to any corner blocked by the occluder plate (geom ``occluder``, a box at its
   current pose: slab test);
4. the very same plane intersection and expected-error model as the rendered pipeline
   (:func:`~visionsync.perception.pose.measure_markers` on the exact corners): the geometry is
   exact, so an ignored lens or a calibration's error comes out as it would from rendered frames;
5. the detector's error, drawn from the camera's measured error model
   (:mod:`visionsync.calibration.error_model`, measured on the loop's own trajectories for this
   camera's setup) in the plane of the marker: e = m(u, v) + e_pose + e_noise at the marker's
   image position (u, v); e_pose from the model's pose mixture, carried from the marker's
   previous frame as a first-order Gauss-Markov step of correlation exp(-(d / ``corr_px``)^2), d
   the marker's image motion since [px] (a still marker keeps its error, as a rendered one does), and
   e_noise from the mixture of the camera's pixel noise, drawn afresh every frame.

Not modelled: exposure blur beyond what the model measured (sub-frame ticks are accepted and
ignored), occlusion by anything but the occluder plate, false or wrong-id detections. The mode is
named by :attr:`FastCameraSensor.sensing` (``"fast"``) and in :meth:`FastCameraSensor.describe`.

Noise draws come from ``component_rng(seed, "camera/<name>")`` (start-up frames:
``"camera/<name>/startup/<k>"``), like the rendered sensor's, so runs are the same bit for bit per seed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import replace as dc_replace
from typing import Any, Literal, cast

import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.calibration.error_model import CameraErrorModel, motion_correlation
from visionsync.config import LoopCameraConfig
from visionsync.delay import component_rng
from visionsync.errors import CalibrationError
from visionsync.geometry.lens import Rectifier
from visionsync.measurements import PointMeasurement
from visionsync.perception.detect import MarkerDetection, diagonal_centre
from visionsync.perception.markers import MIN_MARKER_PX, MarkerLayout
from visionsync.perception.pipeline import FrameObservation
from visionsync.perception.pose import PointMeasurement as MarkerMeasurement
from visionsync.perception.pose import measure_markers
from visionsync.sensors.camera import LoopCamera, check_error_model
from visionsync.sim.view import PlantView, SimulatedPlantView

__all__ = ["MIN_COS", "EDGE_MARGIN_PX", "FastCameraSensor"]

#: Below this |cos| of the viewing angle (face normal vs line of sight) a marker is not detected.
#: ArUco's quad test and bit sampling fail at ~75-80 deg in rendered frames; 0.2 is ~78 deg.
MIN_COS = 0.2
#: A marker with a corner closer than this to the image border is not detected [px].
EDGE_MARGIN_PX = 2.0


@dataclass(frozen=True)
class _State:
    """What a fast frame reads of the state: marker corners and centres, the occluder box."""

    corners: NDArray[np.float64]  # (M, 4, 3) [m]
    centres: NDArray[np.float64]  # (M, 3) [m]
    normals: NDArray[np.float64]  # (M, 3)
    box: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None  # pos, R, half


class _StateReader:
    """A :class:`~visionsync.sim.view.FrameSource` that draws nothing: it reads the markers' corners
    and the occluder's pose from the state the view hands it."""

    def __init__(self, model: mujoco.MjModel, layout: MarkerLayout) -> None:
        self.sites = np.array([mk.site for mk in layout.markers], dtype=int)
        self.local = np.stack([mk.object_corners() for mk in layout.markers])  # (M, 4, 3)
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "occluder")
        self.occluder = int(g)
        self.half = model.geom_size[g].copy() if g >= 0 else None
        if g >= 0 and int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_BOX):
            # A plate of another shape: its bounding box (size[0..2] of a cylinder: r, h).
            s = model.geom_size[g]
            self.half = np.array([s[0], s[0], s[1]])

    def render(self, data: mujoco.MjData) -> _State:
        pos = data.site_xpos[self.sites]
        R = data.site_xmat[self.sites].reshape(-1, 3, 3)
        corners = pos[:, None, :] + np.einsum("mkj,mij->mki", self.local, R)
        box = None
        if self.occluder >= 0 and self.half is not None:
            g = self.occluder
            box = (data.geom_xpos[g].copy(), data.geom_xmat[g].reshape(3, 3).copy(), self.half)
        return _State(corners, pos.copy(), R[:, :, 2].copy(), box)


def _blocked(origin: NDArray[np.float64], targets: NDArray[np.float64],
             box: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
             ) -> NDArray[np.bool_]:
    """Whether each segment origin -> target (targets (N, 3)) passes through the box (slab test)."""
    pos, R, half = box
    o = (origin - pos) @ R  # box frame
    d = (targets - pos) @ R - o  # (N, 3), segment: o + s d, s in [0, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    lo = np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2))
    hi = np.where(np.isnan(t2), np.inf, np.maximum(t1, t2))
    # A zero direction component: inside that slab for every s, or never.
    par = d == 0
    inside = np.abs(o) <= half
    lo = np.where(par, np.where(inside, -np.inf, np.inf), lo)
    hi = np.where(par, np.where(inside, np.inf, -np.inf), hi)
    t_in, t_out = lo.max(axis=1), hi.min(axis=1)
    return (t_in <= t_out) & (t_out > 0.0) & (t_in < 1.0 - 1e-9)


class FastCameraSensor(LoopCamera):
    """One loop camera without rendering (see the module): the
    :class:`~visionsync.sensors.joint.Sensor` protocol and the public surface of
    :class:`~visionsync.sensors.camera.CameraSensor`.

    Args:
        cfg: the camera's ``[[sensors]]`` table (rate, phase, latency, resolution, lens, model,
            pixel noise; ``shadows`` has no effect; the optics and exposure choose the error model).
        view: the run's view of the simulator.
        error_model: the camera's measured error model for its setup (what the detector gets
            wrong: the draws of step 5), with every tracked point and each arm's base.
        seed: the run's seed (``component_rng(seed, "camera/<name>")``).
        scene: the scene's name or path (calibration file); None: the view's scene.
        points: tracked points; None: :func:`~visionsync.sensors.camera.tracked_points`.
        layout: the scene's markers; None: read from the scene.
        index: the camera's index among the run's cameras (first value of every :attr:`log` row).
        sigma_source: what each measurement's ``sigma`` is: ``"measured"`` (the model's expected
            error at its pose) or ``"pipeline"`` (the pipeline's formula).

    Attributes:
        name, period, phase, latency: the Sensor protocol.
        sensing: ``"fast"`` (the rendered sensor is ``"rendered"``): the mode named in results.
        points, truth, model, model_source, layout, log, frame_hook, stats: as
            :class:`~visionsync.sensors.camera.CameraSensor` (``frame_hook`` is called with an
            empty image, shape (0, 0), and the exact detections).
        draws: the error model the errors are drawn from.

    Raises:
        ConfigError: the camera is not in the scene, or a tracked point has no marker.
        CalibrationError: the chosen calibration file is missing, malformed or does not fit; the
            error model is for another setup, lacks a point or the camera's pixel noise.
    """

    sensing: Literal["fast"] = "fast"

    def __init__(
        self,
        cfg: LoopCameraConfig,
        view: SimulatedPlantView,
        error_model: CameraErrorModel,
        *,
        seed: int = 0,
        scene: str | None = None,
        points: Sequence[str] | None = None,
        layout: MarkerLayout | None = None,
        index: int = 0,
        sigma_source: Literal["measured", "pipeline"] = "measured",
    ) -> None:
        model = view.model
        self._setup(cfg, view, seed, scene, points, layout, index,
                    error_model=error_model if sigma_source == "measured" else None)
        check_error_model(error_model, cfg)
        needed = (*self.points, *(f"{a}/base" for a in view.arms))
        missing = [p for p in needed if p not in error_model.points]
        if missing:
            raise CalibrationError(f"{cfg.where}: its error model has no point {missing[0]!r} (points: "
                                   f"{', '.join(error_model.points)}); fast sensing draws every point's "
                                   "error from it")
        self.draws = error_model
        self._rect = None if not np.any(self.model.dist) else Rectifier(self.model)
        self.pinhole = self.model if self._rect is None else self._rect.pinhole
        self._pose_state: dict[str, tuple[float, float, NDArray[np.float64], float]] = {}
        self._reader = _StateReader(model, self.layout)
        self._index = {mk.point: i for i, mk in enumerate(self.layout.markers)}
        self._tracked = np.array([self._index[p] for p in self.points], dtype=int)
        self._all = np.arange(len(self.layout.markers))
        self._image = np.zeros((0, 0), np.uint8)
        self._plane: NDArray[np.float64] = np.ascontiguousarray(self.R_world_task[:, :2])  # (3, 2)
        self.frame_hook: Any = None
        self.dropped: dict[str, int] = {"edge": 0, "angle": 0, "size": 0, "occluded": 0}

    # ----------------------------------------------------------------- the Sensor protocol
    def sample(self, t: float, view: PlantView) -> tuple[PointMeasurement, ...]:
        """Measure one frame at capture time ``t`` [s] (see the module)."""
        t0 = time.perf_counter()
        dets, uv = self._detect(view, self._tracked)
        t1 = time.perf_counter()
        by_point = self._measure(dets, uv, t, self._rng, persist=True)
        meas = self._measurements(t, by_point)
        st = self.stats
        st.frames += 1
        st.render_s += t1 - t0  # reading the state and projecting
        st.pipeline_s += time.perf_counter() - t1
        if self.log is not None:
            self._log_row(t, meas)
        if self.frame_hook is not None:
            self.frame_hook(t, self._image, self.pinhole, dets, meas)
        return meas

    def expose(self, t: float, view: PlantView) -> tuple[()]:
        """A sub-frame tick of the exposure: counted, nothing else (blur is not modelled)."""
        self.stats.subframes += 1
        return ()

    # ----------------------------------------------------------------- start-up and records
    def snapshot(self, view: PlantView, index: int = 0) -> FrameObservation:
        """One frame of the current state with every marker of the layout (bases included), its
        errors drawn from ``component_rng(seed, "camera/<name>/startup/<index>")`` (the pose part
        from its marginal: another pose, another draw; the same call, the same frame); the
        observation's ``image`` is empty, shape (0, 0)."""
        rng = component_rng(self._seed, f"camera/{self.name}/startup/{int(index)}")
        dets, uv = self._detect(view, self._all)
        meas = self._measure(dets, uv, view.t, rng, persist=False)
        return FrameObservation(self._image, self.pinhole, dets, meas)

    def describe(self) -> dict[str, Any]:
        """The mode and its model, for a result's metadata: ``sensing``, ``camera``, the error
        model's setup id and noise levels, ``min_cos``, ``min_marker_px`` and the dropout counts."""
        levels = [lv.pixel_noise for lv in next(iter(self.draws.points.values())).levels]
        return {"sensing": self.sensing, "camera": self.name, "error_model": self.draws.id,
                "error_model_levels": levels, "pixel_noise": self.cfg.pixel_noise, "min_cos": MIN_COS,
                "min_marker_px": MIN_MARKER_PX, "dropped": dict(self.dropped)}

    def close(self) -> None:
        """Nothing to free (no GL context); kept for the sensor surface."""

    def __enter__(self) -> FastCameraSensor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- internals
    def to_canvas(self, uv: NDArray[np.float64]) -> NDArray[np.float64]:
        """Pixels of the (distorted) frame, shape (N, 2), on the pipeline's rectified canvas."""
        if self._rect is None:
            return uv
        K = self.pinhole.K
        return self.model.normalized(uv) * np.diag(K)[:2] + K[:2, 2]

    def _measure(self, dets: list[MarkerDetection], uv: dict[str, NDArray[np.float64]], t: float,
                 rng: np.random.Generator, persist: bool) -> dict[str, MarkerMeasurement]:
        """The exact plane intersection of ``dets``, each point moved by its drawn error."""
        by_point = measure_markers(self.layout, self.pinhole, dets, t, pnp=False)
        names = [p for p in uv if by_point[p].seen]
        if not names:
            return by_point
        e = self.point_errors(names, np.array([uv[p] for p in names]), rng, persist)
        moved = e @ self._plane.T  # (n, 3) [m]
        for k, p in enumerate(names):
            m = by_point[p]
            by_point[p] = dc_replace(m, p_world=m.p_world + moved[k])
        return by_point

    def point_errors(self, points: Sequence[str], uv: NDArray[np.float64], rng: np.random.Generator,
                     persist: bool = True) -> NDArray[np.float64]:
        """Each point's error in the plane (task frame x, y), shape (n, 2) [m], its marker at the
        image positions ``uv`` (n, 2) [px] (see the module, step 5).

        The pose part: unit normals z (2 per point) and y (the tail selector: in the tail when
        Phi(y) < tail_p), each carried from the point's previous frame as rho z + sqrt(1 - rho^2) w,
        rho = exp(-(d / corr_px)^2), so that their marginals stay the measured mixture; then the noise
        part, drawn afresh (its tail when a uniform draw is below its tail_p). ``persist`` False
        (start-up frames) draws the pose part from its marginal and keeps no state. Six numbers per
        point and frame whatever the state: same seed, same draws.
        """
        n = len(points)
        w = rng.standard_normal((n, 5))
        pick = rng.random(n)
        out = np.empty((n, 2))
        noise = self.cfg.pixel_noise
        state = self._pose_state
        for k, p in enumerate(points):
            pm = self.draws.points[p]
            z, y = w[k, :2], float(w[k, 2])
            u, v = float(uv[k, 0]), float(uv[k, 1])
            if persist:
                prev = state.get(p)
                if prev is not None and pm.corr_px > 0.0:
                    rho = motion_correlation(math.hypot(u - prev[0], v - prev[1]), pm.corr_px)
                    c = math.sqrt(1.0 - rho * rho)
                    z = rho * prev[2] + c * z
                    y = rho * prev[3] + c * y
                state[p] = (u, v, z.copy(), y)
            tail = 0.5 * (1.0 + math.erf(y / math.sqrt(2.0))) < pm.tail_p
            s_pose = pm.tail_sigma if tail else pm.core_sigma
            lv = pm.noise(noise)
            s_noise = lv.tail_sigma if pick[k] < lv.tail_p else lv.core_sigma
            bx, by = pm.bias_at(u, v)
            out[k, 0] = bx + s_pose * z[0] + s_noise * w[k, 3]
            out[k, 1] = by + s_pose * z[1] + s_noise * w[k, 4]
        return out

    def _detect(self, view: PlantView, which: NDArray[np.int_]
                ) -> tuple[list[MarkerDetection], dict[str, NDArray[np.float64]]]:
        """The exact detections of the markers ``which`` that pass the dropouts, and the true image
        position of each one's centre (the distorted frame's pixels) [px]."""
        state: _State = view.render_into(self._reader)  # type: ignore[assignment]
        cam = self.truth
        corners = state.corners[which]  # (n, 4, 3)
        n = len(which)
        raw = cam.project(corners.reshape(-1, 3)).reshape(n, 4, 2)
        uv = self.to_canvas(raw.reshape(-1, 2)).reshape(n, 4, 2)
        los = cam.p_world_cam - state.centres[which]
        cos = np.einsum("ij,ij->i", los, state.normals[which]) / np.linalg.norm(los, axis=1)
        blocked = np.zeros(n, dtype=bool)
        if state.box is not None:
            targets = np.concatenate([state.centres[which][:, None, :], corners], axis=1)
            hit = _blocked(cam.p_world_cam, targets.reshape(-1, 3), state.box)
            blocked = cast(NDArray[np.bool_], np.asarray(hit, dtype=bool).reshape(n, 5).any(axis=1))
        canvas = self.pinhole
        out, at = [], {}
        markers = self.layout.markers
        for k, i in enumerate(which):
            c = uv[k]
            if not (np.all(np.isfinite(c)) and canvas.in_image(c, margin=EDGE_MARGIN_PX).all()):
                self.dropped["edge"] += 1
                continue
            if cos[k] < MIN_COS:
                self.dropped["angle"] += 1
                continue
            side = float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
            if side < MIN_MARKER_PX:
                self.dropped["size"] += 1
                continue
            if blocked[k]:
                self.dropped["occluded"] += 1
                continue
            out.append(MarkerDetection(markers[i].marker_id, c, diagonal_centre(c), side))
            at[markers[i].point] = raw[k].mean(axis=0)
        return out, at
