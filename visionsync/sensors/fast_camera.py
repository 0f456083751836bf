"""A loop camera without rendering: marker corners projected analytically, with a fitted detector.

:class:`FastCameraSensor` is the ``sensing = "fast"`` twin of
:class:`~visionsync.sensors.camera.CameraSensor`, for sweeps: same public surface, same ticks,
same measurement code after detection. A frame, step by step:

1. read the state through the view (:meth:`~visionsync.sim.view.SimView.render_into` with an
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
   corners sit inside the true ones) plus Gaussian noise of ``sigma_px`` per axis, with

       sigma_px = hypot(sigma_0, NOISE_GAIN_PX * pixel_noise)          (pixel_noise in grey levels)

   ``sigma_0`` and ``bias_px`` fitted per scene camera on rendered frames (:func:`fit_detector_model`,
   :data:`DETECTOR_MODELS`), ``NOISE_GAIN_PX`` from the same fit with pixel noise on;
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

from visionsync.config import LoopCameraConfig
from visionsync.delay import component_rng
from visionsync.geometry.camera import CameraModel
from visionsync.geometry.lens import Rectifier
from visionsync.measurements import PointMeasurement
from visionsync.perception.detect import MarkerDetection, diagonal_centre
from visionsync.perception.markers import MIN_MARKER_PX, MarkerLayout
from visionsync.perception.pipeline import FrameObservation
from visionsync.perception.pose import measure_markers
from visionsync.sensors.camera import LoopCamera
from visionsync.sim.view import SimView

__all__ = ["DetectorModel", "DETECTOR_MODELS", "DEFAULT_DETECTOR", "NOISE_GAIN_PX", "MIN_COS",
           "EDGE_MARGIN_PX", "FastCameraSensor", "detector_model", "fit_detector_model",
           "corner_errors"]

#: Below this |cos| of the viewing angle (face normal vs line of sight) a marker is not detected.
#: ArUco's quad test and bit sampling fail at ~75-80 deg in rendered frames; 0.2 is ~78 deg.
MIN_COS = 0.2
#: A marker with a corner closer than this to the image border is not detected [px].
EDGE_MARGIN_PX = 2.0


@dataclass(frozen=True)
class DetectorModel:
    """Corner error of the ArUco detector in one camera, as fitted on rendered frames.

    Attributes:
        sigma_px: 1-sigma corner noise per axis without pixel noise [px].
        bias_px: corners' inward shift towards the marker's centre [px] (> 0: inside).
    """

    sigma_px: float
    bias_px: float


#: Fitted on rendered 640x480 frames, no pixel noise, ground-truth model, 60 workspace poses
#: (random arm poses, seed 1) per camera, Mesa llvmpipe: corners of every detected marker
#: (>= MIN_MARKER_PX) against the analytic projection; bias = median inward component, sigma =
#: 2 x robust sigma of the markers' mean corner error (see :func:`fit_detector_model`). Re-fit:
#:     .venv/bin/python -m visionsync.sensors.fast_camera --poses 60
DETECTOR_MODELS: dict[tuple[str, str], DetectorModel] = {
    ("pot_carry_vertical", "side"): DetectorModel(sigma_px=0.0404, bias_px=0.2221),
    ("pot_carry_vertical", "side_high"): DetectorModel(sigma_px=0.1600, bias_px=0.3376),
}
#: For a scene camera not fitted: the mean of the fitted ones.
DEFAULT_DETECTOR = DetectorModel(
    sigma_px=float(np.mean([d.sigma_px for d in DETECTOR_MODELS.values()])),
    bias_px=float(np.mean([d.bias_px for d in DETECTOR_MODELS.values()])),
)
#: Added corner noise per grey level of pixel noise [px / grey level], in quadrature with
#: sigma_px: fitted on pot_carry_vertical/side with pixel_noise = 8 (same poses: 0.0845 px against
#: 0.0404 px without; the sub-pixel refinement averages the noise over its window).
NOISE_GAIN_PX = 0.0093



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
        view: SimView,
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
        self.sigma_px = math.hypot(self.detector.sigma_px, NOISE_GAIN_PX * cfg.pixel_noise)
        self._reader = _StateReader(model, self.layout)
        self._index = {mk.point: i for i, mk in enumerate(self.layout.markers)}
        self._tracked = np.array([self._index[p] for p in self.points], dtype=int)
        self._all = np.arange(len(self.layout.markers))
        self._image = np.zeros((0, 0), np.uint8)
        self.frame_hook: Any = None
        self.dropped: dict[str, int] = {"edge": 0, "angle": 0, "size": 0, "occluded": 0}

    # ----------------------------------------------------------------- the Sensor protocol
    def sample(self, t: float, view: SimView) -> tuple[PointMeasurement, ...]:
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

    def expose(self, t: float, view: SimView) -> tuple[()]:
        """A sub-frame tick of the exposure: counted, nothing else (blur is not modelled)."""
        self.stats.subframes += 1
        return ()

    # ----------------------------------------------------------------- start-up and records
    def snapshot(self, view: SimView) -> FrameObservation:
        """One frame of the current state with every marker of the layout (bases included), its
        noise from ``component_rng(seed, "camera/<name>/startup")`` fresh on every call; the
        observation's ``image`` is empty, shape (0, 0)."""
        rng = component_rng(self._seed, f"camera/{self.name}/startup")
        dets = self._detect(view, self._all, rng)
        meas = measure_markers(self.layout, self.pinhole, dets, view.t, pnp=False)
        return FrameObservation(self._image, self.pinhole, dets, meas)


    def describe(self) -> dict[str, Any]:
        """The mode and its model, for a result's metadata: ``sensing``, ``camera``,
        ``sigma_px``, ``bias_px``, ``min_cos``, ``min_marker_px`` and the dropout counts."""
        return {"sensing": self.sensing, "camera": self.name, "sigma_px": self.sigma_px,
                "bias_px": self.detector.bias_px, "min_cos": MIN_COS,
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

    def _detect(self, view: SimView, which: NDArray[np.int_], rng: np.random.Generator
                ) -> list[MarkerDetection]:
        state: _State = view.render_into(self._reader)  # type: ignore[assignment]
        cam = self.truth
        corners = state.corners[which]  # (n, 4, 3)
        n = len(which)
        noise = rng.standard_normal((n, 4, 2))
        uv = self.to_canvas(cam.project(corners.reshape(-1, 3))).reshape(n, 4, 2)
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
            c = c + self.detector.bias_px * inward + self.sigma_px * noise[k]
            side = float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
            out.append(MarkerDetection(markers[i].marker_id, c, diagonal_centre(c), side))
        return out




# --------------------------------------------------------------------- fitting on rendered frames
def corner_errors(scene: str, camera: str, poses: int = 60, *, pixel_noise: float = 0.0,
                  seed: int = 1, width: int = 640, height: int = 480
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Detected minus analytic corners of every marker the rendered sensor detects over ``poses``
    random arm poses with every marker in view (seed ``seed``; the pot between the grippers).

    Returns:
        (errors, inward): both shape (N, 2) [px] and unit: each corner's error and the unit vector
        from the true corner towards the true image centre of its marker.
    """
    from visionsync.sensors.camera import CameraSensor
    from visionsync.sim.plant import Plant

    arms = MarkerLayout(*(lambda p: (p.model, p.data))(Plant(scene, ()))).arms
    plant = Plant(scene, tuple(arms))
    view = SimView(plant)
    cfg = LoopCameraConfig(name=camera, width=width, height=height, pixel_noise=pixel_noise,
                           model="truth")
    errs: list[NDArray[np.float64]] = []
    dirs: list[NDArray[np.float64]] = []
    with CameraSensor(cfg, view, seed=seed, scene=scene) as cam:
        layout = cam.layout
        frames: list[tuple[CameraModel, list[MarkerDetection]]] = []
        cam.frame_hook = lambda t, img, model, dets, meas: frames.append((model, dets))
        rng = np.random.default_rng(seed)
        k = tries = 0
        while k < poses and tries < 200 * poses:  # random arm poses with every marker in view
            tries += 1
            for arm in arms:
                q = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-2.6, 2.6)])
                plant.set_joint_state(arm, q, np.zeros(2))
            plant.forward()
            if plant.has_pot and plant.pot_mocap >= 0 and len(arms) >= 2:
                plant.place_lumped_pot(arms[0], arms[1])
                plant.forward()
            uv = cam.truth.project(np.vstack([mk.corners_world(plant.data) for mk in layout.markers]))
            if not cam.truth.in_image(uv, margin=10).all():
                continue
            k += 1
            view.refresh()
            cam.sample(float(k), view)
            model, dets = frames[-1]
            for det in dets:
                mk = layout.by_id[det.marker_id]
                uv = model.project(mk.corners_world(plant.data))
                if np.mean(np.linalg.norm(uv - np.roll(uv, -1, axis=0), axis=1)) < MIN_MARKER_PX:
                    continue
                d = diagonal_centre(uv) - uv
                dirs.append(d / np.linalg.norm(d, axis=1, keepdims=True))
                errs.append(det.corners - uv)
    return np.concatenate(errs), np.concatenate(dirs)


def fit_detector_model(scene: str, camera: str, poses: int = 60, *, pixel_noise: float = 0.0,
                       seed: int = 1) -> tuple[float, float]:
    """Fit the corner model on rendered frames: (sigma_px, bias_px) [px].

    ``bias_px`` is the median inward component of the corner errors (:func:`corner_errors`);
    ``sigma_px`` twice the robust 1-sigma per axis (1.4826 x the median absolute deviation) of
    each marker's mean corner error after removing that bias: the plane intersection uses the
    mean of the four corners, whose errors are partly correlated in rendered frames, so the
    model's independent corners are scaled to give the centre error that is measured (a corner
    sigma would overstate it). Robust on purpose: the rendered detector's rare outliers (partly
    covered markers, 1-3 mm in the world) would otherwise inflate the Gaussian core.
    """
    e, u = corner_errors(scene, camera, poses, pixel_noise=pixel_noise, seed=seed)
    bias = float(np.median(np.einsum("ij,ij->i", e, u)))
    c = (e - bias * u).reshape(-1, 4, 2).mean(axis=1)
    return float(2.0 * 1.4826 * np.median(np.abs(c - np.median(c, axis=0)))), bias


def _main(argv: Sequence[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description="Fit the fast camera's detector model on rendered frames")
    ap.add_argument("--poses", type=int, default=60)
    ap.add_argument("--noise", type=float, default=8.0, help="pixel noise for NOISE_GAIN_PX [grey levels]")
    args = ap.parse_args(argv)
    for scene, camera in DETECTOR_MODELS:
        s, b = fit_detector_model(scene, camera, args.poses)
        print(f"{scene}/{camera}: sigma_px = {s:.4f}, bias_px = {b:.4f}")
    scene, camera = next(iter(DETECTOR_MODELS))
    s0, _ = fit_detector_model(scene, camera, args.poses)
    sn, _ = fit_detector_model(scene, camera, args.poses, pixel_noise=args.noise)
    gain = math.sqrt(max(sn**2 - s0**2, 0.0)) / args.noise
    print(f"{scene}/{camera}: sigma_px = {sn:.4f} at pixel_noise {args.noise:g}: NOISE_GAIN_PX = {gain:.5f}")


if __name__ == "__main__":
    _main()
