"""The fast camera's detector model (:mod:`visionsync.sensors.fast_camera`), fitted on rendered frames.

The rendered pipeline (MuJoCo renders through the ArUco detector) and the analytic projection
look at the same poses; what the detector gets wrong — the corners' inward bias, the spread of
the marker centres and its tail — becomes the :class:`~visionsync.sensors.fast_camera.DetectorModel`
of that scene camera. Run ``python -m visionsync.vision_check.detector_fit`` to re-fit the
shipped entries.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from visionsync.config import LoopCameraConfig
from visionsync.geometry.camera import CameraModel
from visionsync.perception.detect import MarkerDetection, diagonal_centre
from visionsync.perception.markers import MIN_MARKER_PX, MarkerLayout
from visionsync.sensors.camera import CameraSensor
from visionsync.sensors.fast_camera import DETECTOR_MODELS, DetectorModel
from visionsync.sim.plant import Plant
from visionsync.sim.view import SimView
from visionsync.vision_check.poses import set_pose, workspace_poses

__all__ = ["DetectionErrors", "detection_errors", "ErrorCorrelation", "error_correlation",
           "fit_correlation_length", "fit_detector_model", "TAIL_SIGMAS"]


class DetectionErrors(NamedTuple):
    """What the rendered detector gets wrong, over many frames (see :func:`detection_errors`).

    Attributes:
        corners: each detected corner minus its analytic projection, shape (N, 2) [px].
        inward: unit vectors from each true corner towards its marker's true image centre, (N, 2).
        centres: each detected marker's mean corner error, shape (N / 4, 2) [px]: the error of
            the centre the pipeline measures a planar marker by (the mean of its corners; their
            inward bias cancels there in pairs).
    """

    corners: NDArray[np.float64]
    inward: NDArray[np.float64]
    centres: NDArray[np.float64]


class _Rendered:
    """The rendered sensor of one scene camera on a plant of every arm, and what it detects."""

    def __init__(self, scene: str, camera: str, pixel_noise: float, seed: int, width: int, height: int
                 ) -> None:
        arms = MarkerLayout(*(lambda p: (p.model, p.data))(Plant(scene, ()))).arms
        self.arms = list(arms)
        self.plant = Plant(scene, tuple(arms))
        self.view = SimView(self.plant)
        cfg = LoopCameraConfig(name=camera, width=width, height=height, pixel_noise=pixel_noise,
                               model="truth")
        self.cam = CameraSensor(cfg, self.view, seed=seed, scene=scene)
        self.tracked = set(self.cam.points)
        self._frames: list[tuple[CameraModel, list[MarkerDetection]]] = []
        self.cam.frame_hook = lambda t, img, model, dets, meas: self._frames.append((model, dets))

    def poses(self, n: int, seed: int) -> list[dict[str, NDArray[np.float64]]]:
        return workspace_poses(self.plant, self.arms, [self.cam.truth], self.cam.layout,
                               np.random.default_rng(seed), n)

    def look(self, pose: dict[str, NDArray[np.float64]]) -> list[tuple[str, NDArray[np.float64],
                                                                        NDArray[np.float64]]]:
        """One frame at ``pose``: (point, true corners (4, 2), detected corners (4, 2)) [px] of
        every tracked point's marker detected at least MIN_MARKER_PX wide (the bases are measured
        at start-up only)."""
        set_pose(self.plant, pose)
        self.view.refresh()
        self.cam.sample(float(len(self._frames)), self.view)
        model, dets = self._frames[-1]
        out = []
        for det in dets:
            mk = self.cam.layout.by_id[det.marker_id]
            if mk.point not in self.tracked:
                continue
            uv = model.project(mk.corners_world(self.plant.data))
            if np.mean(np.linalg.norm(uv - np.roll(uv, -1, axis=0), axis=1)) >= MIN_MARKER_PX:
                out.append((mk.point, uv, np.asarray(det.corners, dtype=float)))
        return out

    def close(self) -> None:
        self.cam.close()


def detection_errors(scene: str, camera: str, poses: int = 120, *, pixel_noise: float = 0.0,
                     seed: int = 1, width: int = 640, height: int = 480) -> DetectionErrors:
    """The rendered sensor's detections against the analytic projection, for every marker of a
    tracked point (:func:`~visionsync.sensors.camera.tracked_points`) it detects over ``poses``
    poses of :func:`~visionsync.vision_check.poses.workspace_poses` (seed ``seed``: half on the
    pot's task path, half random, every marker in view)."""
    errs: list[NDArray[np.float64]] = []
    dirs: list[NDArray[np.float64]] = []
    centres: list[NDArray[np.float64]] = []
    r = _Rendered(scene, camera, pixel_noise, seed, width, height)
    try:
        for pose in r.poses(poses, seed):
            for _, uv, corners in r.look(pose):
                d = diagonal_centre(uv) - uv
                dirs.append(d / np.linalg.norm(d, axis=1, keepdims=True))
                errs.append(corners - uv)
                centres.append((corners - uv).mean(axis=0))
    finally:
        r.close()
    return DetectionErrors(np.concatenate(errs), np.concatenate(dirs), np.array(centres))


class ErrorCorrelation(NamedTuple):
    """The correlation of a marker's centre error between two frames, against how far the
    marker moved in the image between them (see :func:`error_correlation`).

    Attributes:
        displacement_px: mean displacement of each bin [px], shape (B,).
        correlation: correlation coefficient of the two frames' errors (both axes pooled), (B,).
        pairs: pairs of frames in each bin, (B,).
    """

    displacement_px: NDArray[np.float64]
    correlation: NDArray[np.float64]
    pairs: NDArray[np.int_]


def error_correlation(scene: str, camera: str, poses: int = 30, *, steps: int = 12,
                      step_rad: float = 0.002, bin_px: float = 0.25, max_px: float = 2.0,
                      seed: int = 11, width: int = 640, height: int = 480) -> ErrorCorrelation:
    """Centre errors of the rendered detector along short walks: from each of ``poses`` workspace
    poses, ``steps`` frames with every joint moved ``step_rad`` further along a random direction
    (a marker moves ~0.1-0.3 px per step); every pair of frames of one marker on one walk, binned
    by the marker's image displacement between them (``bin_px`` wide, up to ``max_px``)."""
    rng = np.random.default_rng(seed)
    r = _Rendered(scene, camera, 0.0, seed, width, height)
    walks: dict[tuple[int, str], list[tuple[NDArray[np.float64], NDArray[np.float64]]]] = {}
    try:
        for i, pose in enumerate(r.poses(poses, seed)):
            dq = {a: rng.standard_normal(2) for a in r.arms}
            dq = {a: step_rad * v / np.linalg.norm(v) for a, v in dq.items()}
            for k in range(steps):
                for point, uv, corners in r.look({a: pose[a] + k * dq[a] for a in r.arms}):
                    walks.setdefault((i, point), []).append((uv.mean(axis=0), (corners - uv).mean(axis=0)))
    finally:
        r.close()
    n_bins = int(round(max_px / bin_px))
    pairs: list[list[tuple[float, NDArray[np.float64], NDArray[np.float64]]]] = [[] for _ in range(n_bins)]
    for series in walks.values():
        for a in range(len(series)):
            for b in range(a + 1, len(series)):
                d = float(np.linalg.norm(series[b][0] - series[a][0]))
                if d < max_px:
                    pairs[int(d / bin_px)].append((d, series[a][1], series[b][1]))
    disp, corr, count = [], [], []
    for v in pairs:
        if len(v) < 10:
            continue
        x = np.array([p[1] for p in v])
        y = np.array([p[2] for p in v])
        x, y = x - x.mean(axis=0), y - y.mean(axis=0)
        disp.append(float(np.mean([p[0] for p in v])))
        corr.append(float((x * y).sum() / math.sqrt(float((x * x).sum() * (y * y).sum()))))
        count.append(len(v))
    return ErrorCorrelation(np.array(disp), np.array(corr), np.array(count, dtype=int))


def fit_correlation_length(c: ErrorCorrelation) -> float:
    """The length l [px] of exp(-d / l) that fits the binned correlation best (least squares
    weighted by the pairs in each bin)."""
    def cost(log_l: float) -> float:
        return float(np.sum(c.pairs * (c.correlation - np.exp(-c.displacement_px / math.exp(log_l))) ** 2))

    res = minimize_scalar(cost, bounds=(math.log(0.01), math.log(10.0)), method="bounded")
    return float(math.exp(res.x))


#: The tail of the centre errors begins this many core sigmas out, in radius (x sqrt(2)).
TAIL_SIGMAS = 3.0


def fit_detector_model(scene: str, camera: str, poses: int = 120, *, pixel_noise: float = 0.0,
                       seed: int = 1, correlation: bool = True) -> DetectorModel:
    """Fit the detector model on rendered frames (:func:`detection_errors`).

    ``bias_px``: the median inward component of the corner errors. Of the centre errors, their
    median removed: the core ``sigma_px`` = 1.4826 x the median absolute deviation per axis (robust,
    so the tail does not inflate it); the tail = the centres farther than ``TAIL_SIGMAS`` sqrt(2)
    core sigmas (a 2-D Gaussian core puts e^-9 ~ 1e-4 of its mass there), ``tail_p`` their share
    and ``tail_sigma_px`` their RMS per axis; ``corr_px`` from :func:`error_correlation` and
    :func:`fit_correlation_length` (``correlation`` False: 0).
    """
    e = detection_errors(scene, camera, poses, pixel_noise=pixel_noise, seed=seed)
    bias = float(np.median(np.einsum("ij,ij->i", e.corners, e.inward)))
    c = e.centres - np.median(e.centres, axis=0)
    core = float(1.4826 * np.median(np.abs(c)))
    tail = np.linalg.norm(c, axis=1) > TAIL_SIGMAS * math.sqrt(2.0) * core
    tail_sigma = float(np.sqrt(np.mean(c[tail] ** 2))) if tail.any() else 0.0
    corr = fit_correlation_length(error_correlation(scene, camera)) if correlation else 0.0
    return DetectorModel(core, bias, float(tail.mean()), tail_sigma, corr)


def _main(argv: Sequence[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description="Fit the fast camera's detector model on rendered frames "
                                 "(prints the entries of DETECTOR_MODELS and NOISE_GAIN_PX)")
    ap.add_argument("--poses", type=int, default=120)
    ap.add_argument("--noise", type=float, default=8.0, help="pixel noise for NOISE_GAIN_PX [grey levels]")
    args = ap.parse_args(argv)
    for scene, camera in DETECTOR_MODELS:
        d = fit_detector_model(scene, camera, args.poses)
        print(f"    ({scene!r}, {camera!r}): DetectorModel(sigma_px={d.sigma_px:.4f}, "
              f"bias_px={d.bias_px:.4f}, tail_p={d.tail_p:.4f}, tail_sigma_px={d.tail_sigma_px:.4f}, "
              f"corr_px={d.corr_px:.3f}),")
    scene, camera = next(iter(DETECTOR_MODELS))
    s0 = fit_detector_model(scene, camera, args.poses, correlation=False).sigma_px
    sn = fit_detector_model(scene, camera, args.poses, pixel_noise=args.noise, correlation=False).sigma_px
    gain = math.sqrt(max(sn**2 - s0**2, 0.0)) / args.noise
    print(f"{scene}/{camera}: core {sn:.4f} px at pixel_noise {args.noise:g} against {s0:.4f} px: "
          f"NOISE_GAIN_PX = {gain:.5f}")


if __name__ == "__main__":
    _main()
