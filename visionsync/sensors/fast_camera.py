"""A loop camera without rendering: marker corners projected analytically, with a fitted detector.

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
4. the detector model: each corner pulled towards the marker's image centre by ``bias_px`` (ArUco
   corners sit inside the true ones), and the marker as a whole shifted by a centre error drawn
   from a two-part Gaussian mixture: the core, of ``sigma_px`` per axis with

       sigma_px = hypot(sigma_0, NOISE_GAIN_PX * pixel_noise)          (pixel_noise in grey levels),

   and with probability ``tail_p`` the tail, of ``tail_sigma_px`` (markers partly covered or seen
   at a grazing angle: the rendered detector's 1-3 mm frames). A common shift because the
   pipeline measures a planar marker by the mean of its corners, where the rendered corner
   errors largely cancel: the corners scatter by ~0.2 px about their common shift, their mean by
   ~0.02 px. The error belongs to the marker's pose, not to the frame (a still marker keeps it):
   from one frame to the next a marker's draw (its core and whether it is in the tail) is a
   first-order Gauss-Markov step of correlation exp(-d / ``corr_px``), d its image motion since
   its last frame [px]; the pixel-noise part is drawn afresh every frame.
   ``sigma_0``, ``bias_px``, the tail and ``corr_px`` are fitted per scene camera on
   the centres of rendered detections (:mod:`visionsync.vision_check.detector_fit`,
   :data:`DETECTOR_MODELS`),
   ``NOISE_GAIN_PX`` from the same fit with pixel noise on;
5. the very same plane intersection and expected-error model as the rendered pipeline (the
   reported ``sigma`` is the pipeline's, from ``CENTRE_SIGMA_PX``, as in rendered runs)
   (:func:`~visionsync.perception.pose.measure_markers` on synthetic
   :class:`~visionsync.perception.detect.MarkerDetection` s).

Not modelled: exposure blur (sub-frame ticks are accepted and ignored), occlusion by anything but
the occluder plate, false or wrong-id detections. The mode is named by :attr:`FastCameraSensor.sensing`
(``"fast"``) and in the ``sensing`` key of :meth:`FastCameraSensor.describe`.

Noise draws come from ``component_rng(seed, "camera/<name>")`` (start-up frames:
``"camera/<name>/startup"``), like the rendered sensor's, so runs are the same bit for bit per seed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.special import erf as _erf

from visionsync.config import LoopCameraConfig
from visionsync.delay import component_rng
from visionsync.geometry.lens import Rectifier
from visionsync.measurements import PointMeasurement
from visionsync.perception.detect import MarkerDetection, diagonal_centre
from visionsync.perception.markers import MIN_MARKER_PX, MarkerLayout
from visionsync.perception.pipeline import FrameObservation
from visionsync.perception.pose import measure_markers
from visionsync.sensors.camera import LoopCamera
from visionsync.sim.view import PlantView

__all__ = ["DetectorModel", "DETECTOR_MODELS", "DEFAULT_DETECTOR", "NOISE_GAIN_PX", "MIN_COS",
           "EDGE_MARGIN_PX", "FastCameraSensor", "detector_model"]

#: Below this |cos| of the viewing angle (face normal vs line of sight) a marker is not detected.
#: ArUco's quad test and bit sampling fail at ~75-80 deg in rendered frames; 0.2 is ~78 deg.
MIN_COS = 0.2
#: A marker with a corner closer than this to the image border is not detected [px].
EDGE_MARGIN_PX = 2.0


@dataclass(frozen=True)
class DetectorModel:
    """Error of the ArUco detector in one camera, as fitted on rendered frames.

    Attributes:
        sigma_px: 1-sigma of the marker centre's error per axis, the mixture's core, without
            pixel noise [px].
        bias_px: corners' inward shift towards the marker's centre [px] (> 0: inside).
        tail_p: probability that a marker's centre error comes from the tail.
        tail_sigma_px: 1-sigma per axis of the tail [px].
        corr_px: the error's correlation length in the image [px]: a marker's error is a function
            of its pose, so two frames of a marker that moved d pixels between them have errors
            correlated by exp(-d / corr_px) (0: independent frames).
    """

    sigma_px: float
    bias_px: float
    tail_p: float = 0.0
    tail_sigma_px: float = 0.0
    corr_px: float = 0.0


#: Fitted on rendered 640x480 frames, no pixel noise, ground-truth model, 120 poses of
#: :func:`~visionsync.vision_check.poses.workspace_poses` (seed 1) per camera, Mesa llvmpipe,
#: every detected marker of a tracked point (>= MIN_MARKER_PX):
#: bias = median inward component of the corners' errors; of the centre errors (mean corner error
#: of a marker, median removed) the core = 1.4826 x their median absolute deviation
#: per axis, the tail = those beyond 3 core sigmas in radius (3 sqrt(2) sigma), its share and RMS
#: per axis (see :func:`visionsync.vision_check.detector_fit.fit_detector_model`). Re-fit:
#:     .venv/bin/python -m visionsync.vision_check.detector_fit --poses 120
DETECTOR_MODELS: dict[tuple[str, str], DetectorModel] = {
    ("pot_carry_vertical", "side"): DetectorModel(sigma_px=0.0398, bias_px=0.2026, tail_p=0.0773,
                                                  tail_sigma_px=0.2567, corr_px=0.712),
    ("pot_carry_vertical", "side_high"): DetectorModel(sigma_px=0.0609, bias_px=0.2755, tail_p=0.1820,
                                                       tail_sigma_px=0.3624, corr_px=0.097),
}
#: For a scene camera not fitted: the mean of the fitted ones.
DEFAULT_DETECTOR = DetectorModel(
    *(float(np.mean([getattr(d, f) for d in DETECTOR_MODELS.values()]))
      for f in ("sigma_px", "bias_px", "tail_p", "tail_sigma_px", "corr_px"))
)
#: Added centre noise per grey level of pixel noise [px / grey level], in quadrature with the
#: core: fitted on pot_carry_vertical/side with pixel_noise = 8 (same poses: a core of 0.0538 px
#: against 0.0398 px without; the sub-pixel refinement averages the noise over its window).
NOISE_GAIN_PX = 0.00452


def detector_model(scene: str, camera: str) -> DetectorModel:
    """The fitted detector model of a scene camera; :data:`DEFAULT_DETECTOR` when not fitted."""
    return DETECTOR_MODELS.get((Path(scene).stem, camera), DEFAULT_DETECTOR)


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
        cfg: the camera's ``[[cameras]]`` table (rate, phase, latency, resolution, lens, model,
            pixel noise; ``shadows`` and ``exposure`` have no effect).
        view: the run's view of the simulator.
        seed: the run's seed (detector noise: ``component_rng(seed, "camera/<name>")``).
        scene: the scene's name or path (calibration file and fitted detector model); None: the
            view's scene.
        points: tracked points; None: :func:`~visionsync.sensors.camera.tracked_points`.
        layout: the scene's markers; None: read from the scene.
        index: the camera's index among the run's cameras (first value of every :attr:`log` row).
        detector: the corner error model; None: :func:`detector_model` of the scene camera.

    Attributes:
        name, period, phase, latency: the Sensor protocol.
        sensing: ``"fast"`` (the rendered sensor is ``"rendered"``): the mode named in results.
        points, truth, model, model_source, layout, log, frame_hook, stats: as
            :class:`~visionsync.sensors.camera.CameraSensor` (``frame_hook`` is called with an
            empty image, shape (0, 0), and the synthetic detections).
        detector: the :class:`DetectorModel` in use; sigma_px: corner noise with pixel noise [px].

    Raises:
        ConfigError: the camera is not in the scene, or a tracked point has no marker.
        CalibrationError: the chosen calibration file is missing, malformed or does not fit.
    """

    sensing: Literal["fast"] = "fast"

    def __init__(
        self,
        cfg: LoopCameraConfig,
        view: PlantView,
        *,
        seed: int = 0,
        scene: str | None = None,
        points: Sequence[str] | None = None,
        layout: MarkerLayout | None = None,
        index: int = 0,
        detector: DetectorModel | None = None,
    ) -> None:
        model = view.model
        name = cfg.name
        self._setup(cfg, view, seed, scene, points, layout, index)
        scene_name = self.scene_name
        self._rect = None if not np.any(self.model.dist) else Rectifier(self.model)
        self.pinhole = self.model if self._rect is None else self._rect.pinhole
        self.detector = detector if detector is not None else detector_model(scene_name, name)
        self._noise_px = NOISE_GAIN_PX * cfg.pixel_noise
        self.sigma_px = math.hypot(self.detector.sigma_px, self._noise_px)
        self._pose_state: dict[int, tuple[float, float, NDArray[np.float64], float]] = {}
        self._reader = _StateReader(model, self.layout)
        self._index = {mk.point: i for i, mk in enumerate(self.layout.markers)}
        self._tracked = np.array([self._index[p] for p in self.points], dtype=int)
        self._all = np.arange(len(self.layout.markers))
        self._image = np.zeros((0, 0), np.uint8)
        self.frame_hook: Any = None
        self.dropped: dict[str, int] = {"edge": 0, "angle": 0, "size": 0, "occluded": 0}

    # ----------------------------------------------------------------- the Sensor protocol
    def sample(self, t: float, view: PlantView) -> tuple[PointMeasurement, ...]:
        """Measure one frame at capture time ``t`` [s] (see the module)."""
        t0 = time.perf_counter()
        dets = self._detect(view, self._tracked, self._rng)
        t1 = time.perf_counter()
        by_point = measure_markers(self.layout, self.pinhole, dets, t, pnp=False)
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
    def snapshot(self, view: PlantView) -> FrameObservation:
        """One frame of the current state with every marker of the layout (bases included), its
        noise from ``component_rng(seed, "camera/<name>/startup")`` fresh on every call; the
        observation's ``image`` is empty, shape (0, 0)."""
        rng = component_rng(self._seed, f"camera/{self.name}/startup")
        dets = self._detect(view, self._all, rng, persist=False)
        meas = measure_markers(self.layout, self.pinhole, dets, view.t, pnp=False)
        return FrameObservation(self._image, self.pinhole, dets, meas)


    def describe(self) -> dict[str, Any]:
        """The mode and its model, for a result's metadata: ``sensing``, ``camera``,
        ``sigma_px``, ``bias_px``, ``tail_p``, ``tail_sigma_px``, ``corr_px``, ``min_cos``,
        ``min_marker_px`` and the dropout counts."""
        return {"sensing": self.sensing, "camera": self.name, "sigma_px": self.sigma_px,
                "bias_px": self.detector.bias_px, "tail_p": self.detector.tail_p,
                "tail_sigma_px": self.detector.tail_sigma_px, "corr_px": self.detector.corr_px,
                "min_cos": MIN_COS,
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

    def _centre_errors(self, which: NDArray[np.int_], centres: NDArray[np.float64],
                       rng: np.random.Generator, persist: bool) -> NDArray[np.float64]:
        """Each marker's centre error [px], shape (n, 2), its image centre ``centres`` (n, 2) [px]
        (see the module, step 4).

        The pose part: unit normals z (2 per marker) and y (the tail selector: in the tail when
        Phi(y) < tail_p), each carried from the marker's previous frame as rho z + sqrt(1 - rho^2) w,
        rho = exp(-d / corr_px), so that their marginals stay the fitted mixture; then the pixel
        noise's part, drawn afresh. ``persist`` False (start-up frames) draws from the marginal and
        keeps no state. Five normals per marker and frame whatever the state: same seed, same draws.
        """
        det = self.detector
        n = len(which)
        w = rng.standard_normal((n, 5))
        z, y = w[:, :2], w[:, 2]
        if persist:
            state = self._pose_state
            for k, i in enumerate(which):
                prev = state.get(int(i))
                if prev is not None and det.corr_px > 0.0:
                    d = math.hypot(centres[k, 0] - prev[0], centres[k, 1] - prev[1])
                    rho = math.exp(-d / det.corr_px) if math.isfinite(d) else 0.0  # NaN: behind
                    c = math.sqrt(1.0 - rho * rho)
                    z[k] = rho * prev[2] + c * z[k]
                    y[k] = rho * prev[3] + c * y[k]
                state[int(i)] = (float(centres[k, 0]), float(centres[k, 1]), z[k].copy(), float(y[k]))
        tail = 0.5 * (1.0 + _erf(y / math.sqrt(2.0))) < det.tail_p
        sigma_pose = np.where(tail, det.tail_sigma_px, det.sigma_px)
        out: NDArray[np.float64] = sigma_pose[:, None] * z + self._noise_px * w[:, 3:5]
        return out

    def _detect(self, view: PlantView, which: NDArray[np.int_], rng: np.random.Generator,
                persist: bool = True) -> list[MarkerDetection]:
        state: _State = view.render_into(self._reader)  # type: ignore[assignment]
        cam = self.truth
        corners = state.corners[which]  # (n, 4, 3)
        n = len(which)
        det = self.detector
        uv = self.to_canvas(cam.project(corners.reshape(-1, 3))).reshape(n, 4, 2)
        noise = self._centre_errors(which, uv.mean(axis=1), rng, persist)
        los = cam.p_world_cam - state.centres[which]
        cos = np.einsum("ij,ij->i", los, state.normals[which]) / np.linalg.norm(los, axis=1)
        blocked = np.zeros(n, dtype=bool)
        if state.box is not None:
            targets = np.concatenate([state.centres[which][:, None, :], corners], axis=1)
            hit = _blocked(cam.p_world_cam, targets.reshape(-1, 3), state.box)
            blocked = cast(NDArray[np.bool_], np.asarray(hit, dtype=bool).reshape(n, 5).any(axis=1))
        canvas = self.pinhole
        out = []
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
            centre = diagonal_centre(c)
            inward = centre - c
            inward /= np.linalg.norm(inward, axis=1, keepdims=True)
            c = c + det.bias_px * inward + noise[k]
            side = float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
            out.append(MarkerDetection(markers[i].marker_id, c, diagonal_centre(c), side))
        return out
