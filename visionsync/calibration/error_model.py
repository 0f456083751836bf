"""A scene camera's measured error: what its marker pipeline gets wrong on the poses and motions
of a loop, stored next to its calibration and read by the loop.

``visionsync camera-error`` (:mod:`visionsync.vision_check.camera_error`) renders the trajectory
of an experiment through the camera, as the loop would (its resolution, optics, lens, exposure and
sub-frames), at several levels of pixel noise, and compares every tracked point's world position
with MuJoCo's. The error e of a point, in the plane its marker moves in (the task frame's x, y;
shape (2,), [m]), is modelled as three parts:

    e = m(u, v) + e_pose + e_noise

* ``m(u, v)``: the bias, a linear map of where the marker is in the image,
  m = c0 + c_u (u - u0) / f + c_v (v - v0) / f about the marker's mean image position (u0, v0)
  (least squares on the noise-free frames), held at its value on the edge of the image region
  measured (a map is not extrapolated); a slope only along an image axis the marker's path spans
  :data:`MIN_SLOPE_SPAN_PX` or more on (a slope over a few pixels is the pose part's realisation
  there, not a map: held at the edge, it would bias every frame off that strip);
* ``e_pose``: what the noise-free render still gets wrong, a function of the pose: a two-part
  Gaussian mixture per axis (``core_sigma``, a Gaussian's sigma from the RMS of the residuals
  inside :data:`TAIL_RADIUS`, so that the mixture's second moment is the one measured; with
  probability ``tail_p`` the ``tail_sigma`` tail),
  correlated between two successive frames of the point by rho = exp(-(d / ``corr_px``)^2), d the
  marker's image motion between them [px] (the same pose gives the same error; the detector's error
  is a function of where the marker's edges fall on the pixel grid, so it decorrelates over a
  fraction of a pixel: measured on the loop's frames, the correlation of successive frames falls
  as a Gaussian of the motion, not an exponential);
* ``e_noise``: what the pixel noise adds, the difference of each noisy frame's error and the
  noise-free frame's error at the same pose: a white mixture per noise level (``levels``),
  interpolated linearly between the measured levels.

Its second moment per axis, sigma^2 = |m|^2 / 2 + v_pose + v_noise (each v = (1 - p) s^2 + p t^2),
is the point's expected error at that pose and noise level (:meth:`PointErrorModel.sigma`): the
loop's measured R (``estimator.R = "measured"``) and the fast sensing mode's draws
(:mod:`visionsync.sensors.fast_camera`) come from it.

A file holds one :class:`CameraErrorModel` per camera *setup* (:func:`setup_of`: image size,
optics, lens, exposure): ``calibration/<scene>_<camera>.error.json``, versioned
(:data:`FORMAT`, :data:`VERSION`), with the SHA-256 of the scene it was measured on
(:func:`scene_digest`; a changed scene makes it stale) and the provenance of each entry.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from visionsync import paths as _paths
from visionsync.errors import CalibrationError
from visionsync.inputs import read_text

__all__ = [
    "FORMAT",
    "VERSION",
    "TAIL_RADIUS",
    "MIN_SLOPE_SPAN_PX",
    "NoiseLevel",
    "PointErrorModel",
    "CameraErrorModel",
    "ErrorModelFile",
    "setup_of",
    "setup_id",
    "scene_digest",
    "error_model_path",
    "read_error_models",
    "find_error_model",
    "motion_correlation",
]

#: The file's format name and version (a reader refuses any other).
FORMAT = "visionsync-camera-error"
VERSION = 1
#: A residual is in the tail beyond this Mahalanobis radius of the core: sqrt(chi2.ppf(0.999, 2)),
#: where a 2-D Gaussian core puts 0.1 % of its mass.
TAIL_RADIUS = 3.7169221888498383
#: The truncated second moment of a 2-D Gaussian inside :data:`TAIL_RADIUS` per sigma^2 of an
#: axis: 1 - (R^2 / 2) e^(-R^2 / 2) / (1 - e^(-R^2 / 2)) (the core's RMS is divided by its root).
_OUT = math.exp(-(TAIL_RADIUS**2) / 2)  # a 2-D Gaussian's mass beyond the radius
CORE_TRUNCATION = 1.0 - (TAIL_RADIUS**2 / 2) * _OUT / (1.0 - _OUT)
#: A bias slope along an image axis needs the marker's path to span this much of it [px]: the
#: pose part decorrelates over a fraction of a pixel, so a few pixels hold its realisation there,
#: and a slope fitted to it and held at the strip's edge would bias every frame off the strip.
MIN_SLOPE_SPAN_PX = 20.0
#: The keys of a camera setup (:func:`setup_of`).
SETUP_KEYS = ("width", "height", "multisample", "blur", "distortion", "exposure", "subframes")


def setup_of(cam: Any) -> dict[str, Any]:
    """What of a camera's config the detector's error depends on: image size, optics (multisample,
    blur), lens (distortion), exposure and sub-frames. Not the pipeline's camera model (the
    error of a calibration or an ignored lens is geometry, which the fast mode computes), nor the
    rate, latency or pixel noise (the model is over the image motion, and per noise level)."""
    exposure = float(cam.exposure) if hasattr(cam, "exposure") else 0.0
    return {"width": int(cam.width), "height": int(cam.height), "multisample": int(cam.multisample),
            "blur": float(cam.blur), "distortion": [float(v) for v in cam.distortion],
            "exposure": exposure, "subframes": int(getattr(cam, "subframes", 0)) if exposure > 0 else 0}


def setup_id(setup: Mapping[str, Any]) -> str:
    """A short, stable name of a setup: 8 hex digits of the SHA-256 of its canonical JSON."""
    text = json.dumps({k: setup[k] for k in SETUP_KEYS}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def describe_setup(setup: Mapping[str, Any]) -> str:
    """The setup in words (for messages)."""
    lens = "no lens distortion" if not any(setup["distortion"]) else f"lens {setup['distortion']}"
    exposure = (f"exposure {setup['exposure']:g} s in {setup['subframes']} sub-frames" if setup["exposure"]
                else "no exposure blur")
    return (f"{setup['width']}x{setup['height']}, multisample {setup['multisample']}, "
            f"blur {setup['blur']:g} px, {lens}, {exposure}")


_FILE_ATTR = re.compile(rb'\bfile\s*=\s*"([^"]+)"')


def scene_digest(path: Path | str) -> str:
    """SHA-256 of a scene: its MJCF text and, in order, every file it names (``file="..."``,
    textures and meshes, relative to the MJCF's folder). A changed marker texture changes it."""
    p = Path(path)
    h = hashlib.sha256()
    data = p.read_bytes()
    h.update(data)
    for name in _FILE_ATTR.findall(data):
        ref = p.parent / name.decode()
        h.update(name)
        h.update(ref.read_bytes() if ref.is_file() else b"<missing>")
    return h.hexdigest()


def error_model_path(scene: str, camera: str) -> Path:
    """``calibration/<scene>_<camera>.error.json`` (the scene by its stem)."""
    return _paths.calibration_file(f"{Path(scene).stem}_{camera}.error.json")


# ---------------------------------------------------------------------------- the model
@dataclass(frozen=True)
class NoiseLevel:
    """What one level of pixel noise adds to a point's error (white between frames).

    Attributes:
        pixel_noise: the level [grey levels].
        core_sigma: 1-sigma per axis of the mixture's core [m].
        tail_p: probability of the tail.
        tail_sigma: 1-sigma per axis of the tail [m].
        rms: the measured total error at this level, RMS per axis [m] (all three parts).
        detection_rate: frames in which the point was measured, of those rendered.
        lag1_correlation: correlation of the noise part between successive frames (0: white).
    """

    pixel_noise: float
    core_sigma: float
    tail_p: float
    tail_sigma: float
    rms: float
    detection_rate: float
    lag1_correlation: float = 0.0

    @property
    def variance(self) -> float:
        """Second moment per axis [m^2]."""
        return (1.0 - self.tail_p) * self.core_sigma**2 + self.tail_p * self.tail_sigma**2


@dataclass(frozen=True)
class PointErrorModel:
    """One tracked point's measured error (see the module).

    Attributes:
        point: the point (``left/ee``).
        frames: noise-free frames it was measured in.
        bias: the bias map's coefficients, shape (3, 2) [m]: rows c0, c_u, c_v.
        core_sigma, tail_p, tail_sigma: the pose part's mixture, per axis [m].
        corr_px: the pose part's correlation length in image motion [px]: successive frames of the
            point d pixels apart correlate by exp(-(d / corr_px)^2).
        levels: the noise part per level, ascending, the first at 0 grey levels.
        centre: (u0, v0, f) of the map: the marker's mean image position and the focal length [px].
        span: (u_min, u_max, v_min, v_max) of the image region it was measured in [px].
    """

    point: str
    frames: int
    bias: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    core_sigma: float
    tail_p: float
    tail_sigma: float
    corr_px: float
    levels: tuple[NoiseLevel, ...]
    centre: tuple[float, float, float]
    span: tuple[float, float, float, float]

    @property
    def pose_variance(self) -> float:
        """The pose part's second moment per axis [m^2]."""
        return (1.0 - self.tail_p) * self.core_sigma**2 + self.tail_p * self.tail_sigma**2

    @property
    def max_noise(self) -> float:
        """The highest pixel noise measured [grey levels]."""
        return self.levels[-1].pixel_noise

    def bias_at(self, u: float, v: float) -> tuple[float, float]:
        """m(u, v) [m] at the marker's image position (u, v) [px] (held on the edge of the span)."""
        cx, cy, f = self.centre
        u0, u1, v0, v1 = self.span
        a, b = (min(max(u, u0), u1) - cx) / f, (min(max(v, v0), v1) - cy) / f
        (c0x, c0y), (cux, cuy), (cvx, cvy) = self.bias
        return c0x + a * cux + b * cvx, c0y + a * cuy + b * cvy

    def noise(self, pixel_noise: float) -> NoiseLevel:
        """The noise part at ``pixel_noise`` [grey levels], linear between the measured levels.

        Raises:
            ValueError: beyond the highest level measured.
        """
        levels = self.levels
        if not 0.0 <= pixel_noise <= levels[-1].pixel_noise + 1e-12:
            raise ValueError(f"pixel noise {pixel_noise:g} is outside the levels measured, "
                             f"{', '.join(f'{lv.pixel_noise:g}' for lv in levels)}")
        hi = next(i for i, lv in enumerate(levels) if lv.pixel_noise >= pixel_noise - 1e-12)
        if hi == 0 or levels[hi].pixel_noise == pixel_noise:
            return levels[hi]
        a, b = levels[hi - 1], levels[hi]
        w = (pixel_noise - a.pixel_noise) / (b.pixel_noise - a.pixel_noise)

        def mix(x: float, y: float) -> float:
            return (1.0 - w) * x + w * y

        # Variances and probabilities interpolate linearly; a sigma is the root of its variance.
        return NoiseLevel(pixel_noise, math.sqrt(mix(a.core_sigma**2, b.core_sigma**2)),
                          mix(a.tail_p, b.tail_p), math.sqrt(mix(a.tail_sigma**2, b.tail_sigma**2)),
                          math.sqrt(mix(a.rms**2, b.rms**2)), mix(a.detection_rate, b.detection_rate),
                          mix(a.lag1_correlation, b.lag1_correlation))

    def sigma(self, u: float, v: float, pixel_noise: float, tails: bool = True) -> float:
        """The expected error per axis at image position (u, v) [px] and ``pixel_noise``:
        sqrt(|m(u, v)|^2 / 2 + v_pose + v_noise) [m]; ``tails`` False: of the mixtures' cores
        alone (what a robust filter takes as R, its gate weighing the tail down)."""
        mx, my = self.bias_at(u, v)
        lv = self.noise(pixel_noise)
        parts = (self.pose_variance + lv.variance if tails else self.core_sigma**2 + lv.core_sigma**2)
        return math.sqrt(0.5 * (mx * mx + my * my) + parts)


@dataclass(frozen=True)
class CameraErrorModel:
    """The measured error of one scene camera in one setup (see the module).

    Attributes:
        scene: the scene's name (its file's stem).
        camera: the camera.
        setup: :func:`setup_of` of the camera it was measured with.
        scene_sha256: :func:`scene_digest` of the scene it was measured on.
        points: per tracked point (and each arm's base), its model.
        provenance: how it was measured (trajectory, frames, command, versions, date).
    """

    scene: str
    camera: str
    setup: dict[str, Any]
    scene_sha256: str
    points: dict[str, PointErrorModel]
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def id(self) -> str:
        """:func:`setup_id` of its setup."""
        return setup_id(self.setup)

    @property
    def max_noise(self) -> float:
        """The highest pixel noise every point was measured at [grey levels]."""
        return min(p.max_noise for p in self.points.values())

    def point(self, name: str) -> PointErrorModel:
        """The model of point ``name``; KeyError naming the points it has."""
        try:
            return self.points[name]
        except KeyError:
            raise KeyError(f"no error model for point {name!r}; points: {', '.join(self.points)}") from None

    def to_dict(self) -> dict[str, Any]:
        """The JSON form of one entry."""
        return {"setup": dict(self.setup), "setup_id": self.id, "scene_sha256": self.scene_sha256,
                "points": {n: _point_dict(p) for n, p in self.points.items()},
                "provenance": self.provenance}


def _point_dict(p: PointErrorModel) -> dict[str, Any]:
    return {"frames": p.frames, "bias": [list(r) for r in p.bias], "core_sigma": p.core_sigma,
            "tail_p": p.tail_p, "tail_sigma": p.tail_sigma, "corr_px": p.corr_px,
            "centre": list(p.centre), "span": list(p.span),
            "levels": [{"pixel_noise": lv.pixel_noise, "core_sigma": lv.core_sigma, "tail_p": lv.tail_p,
                        "tail_sigma": lv.tail_sigma, "rms": lv.rms, "detection_rate": lv.detection_rate,
                        "lag1_correlation": lv.lag1_correlation} for lv in p.levels]}


# ---------------------------------------------------------------------------- the file
@dataclass(frozen=True)
class ErrorModelFile:
    """A file of a scene camera's error models, one per setup."""

    path: Path
    scene: str
    camera: str
    entries: tuple[CameraErrorModel, ...]

    def to_json(self) -> str:
        """The file's text."""
        doc = {"format": FORMAT, "version": VERSION, "scene": self.scene, "camera": self.camera,
               "entries": [e.to_dict() for e in self.entries]}
        return json.dumps(doc, indent=1, allow_nan=False) + "\n"

    def with_entry(self, entry: CameraErrorModel) -> ErrorModelFile:
        """This file with ``entry`` added, or replacing the entry of the same setup."""
        kept = tuple(e for e in self.entries if e.id != entry.id)
        return ErrorModelFile(self.path, self.scene, self.camera, (*kept, entry))

    def entry(self, setup: Mapping[str, Any]) -> CameraErrorModel | None:
        """The entry measured with ``setup``; None when there is none."""
        want = setup_id(setup)
        return next((e for e in self.entries if e.id == want), None)


class _Bad(Exception):
    """What is wrong with a file (its text names the key)."""


def _num(obj: Mapping[str, Any], key: str, where: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _Bad(f"{where}.{key} must be a finite number, got {v!r}")
    if not lo <= v <= hi:
        raise _Bad(f"{where}.{key} = {v!r} is outside {lo:g}..{hi:g}")
    return float(v)


def _vec(obj: Mapping[str, Any], key: str, where: str, n: int) -> list[float]:
    v = obj.get(key)
    if not isinstance(v, list) or len(v) != n:
        raise _Bad(f"{where}.{key} must be a list of {n} numbers, got {v!r}"[:200])
    return [_num({key: x}, key, where) for x in v]


def _parse_point(name: str, d: Any, where: str) -> PointErrorModel:
    if not isinstance(d, dict):
        raise _Bad(f"{where} must be a table")
    bias = d.get("bias")
    if not isinstance(bias, list) or len(bias) != 3:
        raise _Bad(f"{where}.bias must be 3 rows of 2 numbers (c0, c_u, c_v), got {bias!r}"[:200])
    rows = tuple(tuple(_vec({"bias": r}, "bias", where, 2)) for r in bias)
    centre = _vec(d, "centre", where, 3)
    if centre[2] <= 0:
        raise _Bad(f"{where}.centre's focal length must be > 0, got {centre[2]!r}")
    span = _vec(d, "span", where, 4)
    if not (span[0] <= span[1] and span[2] <= span[3]):
        raise _Bad(f"{where}.span must be u_min <= u_max, v_min <= v_max, got {span}")
    raw_levels = d.get("levels")
    if not isinstance(raw_levels, list) or not raw_levels:
        raise _Bad(f"{where}.levels must be a non-empty list")
    levels = []
    for i, lv in enumerate(raw_levels):
        w = f"{where}.levels[{i}]"
        if not isinstance(lv, dict):
            raise _Bad(f"{w} must be a table")
        levels.append(NoiseLevel(
            _num(lv, "pixel_noise", w, 0.0, 255.0), _num(lv, "core_sigma", w, 0.0, 1.0),
            _num(lv, "tail_p", w, 0.0, 1.0), _num(lv, "tail_sigma", w, 0.0, 1.0),
            _num(lv, "rms", w, 0.0, 1.0),
            _num(lv, "detection_rate", w, 0.0, 1.0), _num(lv, "lag1_correlation", w, -1.0, 1.0)))
    noise = [lv.pixel_noise for lv in levels]
    if noise[0] != 0.0 or any(b <= a for a, b in zip(noise, noise[1:])):
        raise _Bad(f"{where}.levels must start at pixel_noise 0 and ascend, got {noise}")
    frames = d.get("frames")
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
        raise _Bad(f"{where}.frames must be a positive integer, got {frames!r}")
    return PointErrorModel(name, frames, rows, _num(d, "core_sigma", where, 0.0, 1.0),  # type: ignore[arg-type]
                           _num(d, "tail_p", where, 0.0, 1.0), _num(d, "tail_sigma", where, 0.0, 1.0),
                           _num(d, "corr_px", where, 0.0, 1e6), tuple(levels),
                           (centre[0], centre[1], centre[2]), (span[0], span[1], span[2], span[3]))


def _parse_entry(d: Any, where: str, scene: str, camera: str) -> CameraErrorModel:
    if not isinstance(d, dict):
        raise _Bad(f"{where} must be a table")
    setup = d.get("setup")
    if not isinstance(setup, dict) or set(setup) != set(SETUP_KEYS):
        raise _Bad(f"{where}.setup must have the keys {', '.join(SETUP_KEYS)}, got "
                   f"{sorted(setup) if isinstance(setup, dict) else setup!r}")
    for k in SETUP_KEYS:
        if k == "distortion":
            _vec(setup, k, f"{where}.setup", 5)
        else:
            _num(setup, k, f"{where}.setup", 0.0)
    digest = d.get("scene_sha256")
    if not isinstance(digest, str) or not re.fullmatch(r"[0-9a-f]{64}", digest):
        raise _Bad(f"{where}.scene_sha256 must be 64 hex digits, got {digest!r}")
    points = d.get("points")
    if not isinstance(points, dict) or not points:
        raise _Bad(f"{where}.points must be a non-empty table")
    parsed = {n: _parse_point(n, p, f"{where}.points[{n}]") for n, p in points.items()}
    prov = d.get("provenance", {})
    return CameraErrorModel(scene, camera, dict(setup), digest, parsed,
                            prov if isinstance(prov, dict) else {})


def read_error_models(path: Path | str, scene: str | None = None, camera: str | None = None
                      ) -> ErrorModelFile:
    """Read and check an error-model file; with ``scene`` and ``camera``, that it is theirs.

    Raises:
        CalibrationError: one line naming the file and what is wrong (not JSON, another format
            or version, another scene or camera, a missing or malformed key, a non-finite value).
    """
    p = Path(path)
    text = read_text(p, "camera error model", CalibrationError)
    try:
        doc = json.loads(text, parse_constant=float)
    except ValueError as exc:
        raise CalibrationError(f"camera error model {str(p)!r} is not JSON: {exc}") from None
    try:
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise _Bad(f"it is not a {FORMAT!r} file")
        if doc.get("version") != VERSION:
            raise _Bad(f"its version {doc.get('version')!r} is not {VERSION} (re-measure with "
                       "`visionsync camera-error`)")
        f_scene, f_camera = doc.get("scene"), doc.get("camera")
        if not isinstance(f_scene, str) or not isinstance(f_camera, str):
            raise _Bad("scene and camera must be names")
        if scene is not None and f_scene != Path(scene).stem:
            raise _Bad(f"it is for scene {f_scene!r}, not {Path(scene).stem!r}")
        if camera is not None and f_camera != camera:
            raise _Bad(f"it is for camera {f_camera!r}, not {camera!r}")
        entries = doc.get("entries")
        if not isinstance(entries, list):
            raise _Bad("entries must be a list")
        parsed = tuple(_parse_entry(e, f"entries[{i}]", f_scene, f_camera) for i, e in enumerate(entries))
    except _Bad as exc:
        raise CalibrationError(f"camera error model {str(p)!r}: {exc}") from None
    return ErrorModelFile(p, f_scene, f_camera, parsed)


def find_error_model(scene_path: Path | str, camera: str, setup: Mapping[str, Any],
                     path: Path | str | None = None, required: bool = False) -> CameraErrorModel | None:
    """The measured error model of a scene camera in ``setup``, checked against the scene.

    Args:
        scene_path: the scene's MJCF (its stem names the file, its digest is checked).
        camera: the camera.
        setup: :func:`setup_of` of the camera.
        path: the file (None: :func:`error_model_path`).
        required: raise when there is no such file or entry (else None).

    Raises:
        CalibrationError: the file is malformed, for another scene or camera, or stale against the
            scene (its SHA-256 differs); with ``required``, also when there is none for this setup
            (the message says how to measure it).
    """
    p = Path(path) if path is not None else error_model_path(str(scene_path), camera)
    stem = Path(scene_path).stem
    how = (f"measure it with `visionsync camera-error --scene {stem} --camera {camera}` and the camera's "
           "options")
    if not p.is_file():
        if required:
            raise CalibrationError(f"no camera error model {str(p)!r} for camera {camera!r} of scene "
                                   f"{stem!r}; {how}")
        return None
    models = read_error_models(p, stem, camera)
    entry = models.entry(setup)
    if entry is None:
        if required:
            have = "; ".join(describe_setup(e.setup) for e in models.entries) or "none"
            raise CalibrationError(f"camera error model {str(p)!r} has no entry for {describe_setup(setup)} "
                                   f"(it has: {have}); {how}")
        return None
    digest = scene_digest(scene_path)
    if entry.scene_sha256 != digest:
        raise CalibrationError(f"camera error model {str(p)!r} is stale: measured on scene {stem!r} with "
                               f"SHA-256 {entry.scene_sha256[:12]}..., the scene is now {digest[:12]}...; "
                               "re-measure with `visionsync camera-error --force`")
    return entry


def fit_noise_free(e: NDArray[np.float64], uv: NDArray[np.float64], centre: tuple[float, float, float]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The bias map's coefficients (3, 2) [m] of the noise-free errors ``e`` (n, 2) [m] at the image
    positions ``uv`` (n, 2) [px] about ``centre`` (u0, v0, f), by least squares with the tail left
    out of a second pass, and the residuals (n, 2). A slope along an image axis that ``uv`` spans
    less than :data:`MIN_SLOPE_SPAN_PX` of is 0 (not identified there)."""
    cx, cy, f = centre
    X = np.column_stack([np.ones(len(e)), (uv[:, 0] - cx) / f, (uv[:, 1] - cy) / f])
    spans = np.ptp(uv, axis=0) if len(uv) else np.zeros(2)
    used = np.array([True, spans[0] >= MIN_SLOPE_SPAN_PX, spans[1] >= MIN_SLOPE_SPAN_PX])
    keep = np.ones(len(e), dtype=bool)
    coef = np.zeros((3, 2))
    for _ in range(2):
        sol, *_ = np.linalg.lstsq(X[keep][:, used], e[keep], rcond=None)
        coef[used] = sol
        r = e - X @ coef
        s = robust_sigma(r[keep])
        keep = np.linalg.norm(r, axis=1) <= TAIL_RADIUS * s if s > 0 else keep
        if keep.sum() < 3:
            keep[:] = True
    return coef, e - X @ coef


def robust_sigma(r: NDArray[np.float64]) -> float:
    """1-sigma per axis of the core of residuals ``r`` (n, 2): 1.4826 x the median absolute value,
    both axes pooled (the tail does not inflate it)."""
    return float(1.4826 * np.median(np.abs(r))) if r.size else 0.0


def mixture(r: NDArray[np.float64]) -> tuple[float, float, float]:
    """(core_sigma, tail_p, tail_sigma) of residuals ``r`` (n, 2) [m]: the tail the residuals beyond
    :data:`TAIL_RADIUS` times :func:`robust_sigma` (its share and RMS per axis), the core the RMS
    per axis of the others over :data:`CORE_TRUNCATION` (a Gaussian's sigma; the median alone
    would take a bounded error, as the pixel grid's, for 1.28x its RMS), so that the mixture's
    second moment (1 - p) s^2 + p t^2 is the residuals' own (to the truncation's 0.7 %)."""
    s = robust_sigma(r)
    if not len(r) or s <= 0.0:
        return s, 0.0, 0.0
    tail = np.linalg.norm(r, axis=1) > TAIL_RADIUS * s
    core = float(np.sqrt(np.mean(r[~tail] ** 2) / CORE_TRUNCATION))
    t = float(np.sqrt(np.mean(r[tail] ** 2))) if tail.any() else 0.0
    return core, float(tail.mean()), t


def correlation_by_motion(r: NDArray[np.float64], uv: NDArray[np.float64], bin_px: float = 0.05,
                          max_px: float = 1.5
                          ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int_]]:
    """Correlation of a point's residuals ``r`` (n, 2) between successive frames (in their order),
    by the marker's image motion between them (``uv`` (n, 2) [px]), binned ``bin_px`` wide up to
    ``max_px``: (mean motion [px], correlation coefficient sum(r_k r_k+1) / sqrt(sum r_k^2
    sum r_k+1^2) within the bin, both axes pooled, pairs) per bin with 5 pairs or more."""
    if len(r) < 2:
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=int)
    d = np.linalg.norm(uv[1:] - uv[:-1], axis=1)
    xy, xx, yy = (r[1:] * r[:-1]).sum(axis=1), (r[:-1] ** 2).sum(axis=1), (r[1:] ** 2).sum(axis=1)
    ok = d < max_px
    b = (d[ok] / bin_px).astype(int)
    size = int(round(max_px / bin_px))
    n = np.bincount(b, minlength=size)
    sums = [np.bincount(b, weights=w[ok], minlength=size) for w in (d, xy, xx, yy)]
    keep = (n >= 5) & (sums[2] > 0) & (sums[3] > 0)
    corr = sums[1][keep] / np.sqrt(sums[2][keep] * sums[3][keep])
    return sums[0][keep] / n[keep], corr, n[keep]


def fit_correlation_length(d: NDArray[np.float64], corr: NDArray[np.float64], pairs: NDArray[np.int_]
                           ) -> float:
    """The length l [px] of exp(-(d / l)^2) that fits the binned correlation best (least squares
    weighted by the pairs per bin, l in 0.01..100 px); 0 without bins."""
    if not len(d):
        return 0.0
    grid = np.exp(np.linspace(math.log(0.01), math.log(100.0), 801))
    cost = [float(np.sum(pairs * (corr - np.exp(-((d / ell) ** 2))) ** 2)) for ell in grid]
    return float(grid[int(np.argmin(cost))])


def motion_correlation(d: float, corr_px: float) -> float:
    """rho = exp(-(d / corr_px)^2) of two successive frames ``d`` [px] apart (0 for ``corr_px`` 0)."""
    return math.exp(-((d / corr_px) ** 2)) if corr_px > 0.0 and math.isfinite(d) else 0.0


def fit_point(name: str, f: float, errors: Sequence[NDArray[np.float64]],
              uv: NDArray[np.float64], noise: Sequence[float], rendered: int) -> PointErrorModel:
    """A point's model from its errors at each noise level (see the module).

    Args:
        name: the point.
        f: the camera's focal length [px].
        errors: per level in ``noise`` (the first 0), the error in each frame, shape (n, 2) [m],
            NaN where the point was not measured; the same n frames (poses) at every level.
        uv: the marker's true image position in each frame, shape (n, 2) [px].
        noise: the pixel-noise levels [grey levels], ascending, from 0.
        rendered: frames rendered per level (for the detection rate).
    """
    e0 = errors[0]
    seen0 = np.all(np.isfinite(e0), axis=1)
    at = uv[seen0]
    centre = (float(at[:, 0].mean()), float(at[:, 1].mean()), float(f))
    span = (float(at[:, 0].min()), float(at[:, 0].max()), float(at[:, 1].min()), float(at[:, 1].max()))
    coef, r0 = fit_noise_free(e0[seen0], at, centre)
    core, tail_p, tail = mixture(r0)
    d, corr, pairs = correlation_by_motion(r0, uv[seen0])
    levels = []
    for lvl, e in zip(noise, errors):
        seen = np.all(np.isfinite(e), axis=1)
        rms = float(np.sqrt(np.mean(e[seen] ** 2))) if seen.any() else 0.0
        rate = float(seen.sum()) / max(rendered, 1)
        if lvl == 0.0:
            levels.append(NoiseLevel(0.0, 0.0, 0.0, 0.0, rms, rate, 0.0))
            continue
        both = seen & seen0
        w = e[both] - e0[both]
        s, p, t = mixture(w)
        lag1 = float(np.sum(w[1:] * w[:-1]) / np.sum(w * w)) if len(w) > 2 and np.sum(w * w) > 0 else 0.0
        levels.append(NoiseLevel(float(lvl), s, p, t, rms, rate, max(-1.0, min(1.0, lag1))))
    rows = tuple((float(a), float(b)) for a, b in coef)
    return PointErrorModel(name, int(seen0.sum()), rows, core, tail_p, tail,  # type: ignore[arg-type]
                           fit_correlation_length(d, corr, pairs), tuple(levels), centre, span)
